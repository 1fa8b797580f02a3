"""Open a run's report.html in headless Chromium and check that every image on it loads.

    python benchmarks/report_in_browser.py --report RUN/report.html [--screenshot OUT.png]

Drives Debian's ``chromium`` binary directly (no Playwright: its browser download needs the
internet): a copy of the report, with a ``<base>`` pointing at the report's folder (so relative
paths resolve as in the original) and a small script that records, once the page has loaded,
every ``<img>`` whose naturalWidth is 0 (a missing file or bytes that are no image) and every
placeholder the renderer wrote for a figure file it did not find (``figure-missing``), is loaded
with ``--dump-dom``; ``--screenshot`` takes the first screen at 1280 × 900. The copy lives in a
temporary folder: the run directory is not written to.

Prints JSON: the report, images found and loaded, the failures, the screenshot's path. Exits 1
with one line on stderr naming each image that failed (``FAILED image: ...``), 2 when Chromium
cannot be run ($CHROMIUM, else chromium or chromium-browser on PATH; ``make test-browser``
installs it).
"""

from __future__ import annotations

import argparse
import html
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

MARK = "report-in-browser-check"
# Runs on load: the page's images and the renderer's missing-figure placeholders, as JSON in a <pre>.
CHECK_JS = """<script>
window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.images);
  function name(el) {
    var src = el.getAttribute("src") || "";
    if (src.indexOf("data:") === 0) src = src.slice(0, src.indexOf(",") + 1) + "... (" + src.length + " characters)";
    return {alt: el.getAttribute("alt") || "", src: src};
  }
  var failed = imgs.filter(function (i) { return !i.complete || i.naturalWidth === 0; }).map(name);
  var missing = Array.prototype.slice.call(document.querySelectorAll(".figure-missing"))
    .map(function (p) { return {alt: p.textContent.trim(), src: ""}; });
  var out = document.createElement("pre");
  out.id = "%s";
  out.textContent = JSON.stringify({found: imgs.length + missing.length, loaded: imgs.length - failed.length,
                                    failed: failed.concat(missing)});
  document.body.appendChild(out);
});
</script>""" % MARK


def find_chromium() -> str | None:
    """$CHROMIUM if set, else the first of chromium, chromium-browser on PATH."""
    if os.environ.get("CHROMIUM"):
        return os.environ["CHROMIUM"]
    return next((p for p in map(shutil.which, ("chromium", "chromium-browser")) if p), None)


def instrumented_copy(report: Path, folder: Path) -> Path:
    """``report`` with a <base> at its own folder and CHECK_JS before </body>, written into ``folder``."""
    text = report.read_text(encoding="utf-8")
    base = f"<base href='{html.escape(report.resolve().parent.as_uri())}/'>"
    text = re.sub(r"<head[^>]*>", lambda m: m.group(0) + base, text, count=1) if re.search(r"<head[^>]*>", text) else base + text
    text = text.replace("</body>", CHECK_JS + "</body>") if "</body>" in text else text + CHECK_JS
    out = folder / "report.html"
    out.write_text(text, encoding="utf-8")
    return out


def _chromium(chromium: str, profile: Path, *args: str, timeout: float) -> subprocess.CompletedProcess:
    # --no-sandbox: Chromium refuses to start as root with its sandbox (CI containers run as root)
    cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--hide-scrollbars",
           "--allow-file-access-from-files", f"--user-data-dir={profile}", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def check_report(report: Path, screenshot: Path | None = None, *, chromium: str, budget_ms: int = 5000,
                 timeout: float = 120.0) -> dict:
    """Load ``report`` in headless Chromium; returns {"report", "images_found", "images_loaded",
    "failed": [{"alt", "src"}], "screenshot"}. RuntimeError when Chromium gives no result."""
    with tempfile.TemporaryDirectory(prefix="report-in-browser-") as tmp:
        tmp = Path(tmp)
        page = instrumented_copy(report, tmp)
        res = _chromium(chromium, tmp / "profile", f"--virtual-time-budget={budget_ms}", "--dump-dom", page.as_uri(),
                        timeout=timeout)
        m = re.search(rf'<pre id="{MARK}">(.*?)</pre>', res.stdout, re.S)
        if not m:
            tail = (res.stderr or "").strip().splitlines()[-3:]
            raise RuntimeError(f"chromium (exit {res.returncode}) gave no check result for {report}: {' | '.join(tail)}")
        found = json.loads(html.unescape(m.group(1)))
        shot = None
        if screenshot is not None:
            screenshot = Path(screenshot).resolve()
            screenshot.parent.mkdir(parents=True, exist_ok=True)
            res = _chromium(chromium, tmp / "profile", "--window-size=1280,900", f"--virtual-time-budget={budget_ms}",
                            f"--screenshot={screenshot}", page.as_uri(), timeout=timeout)
            if not screenshot.is_file() or screenshot.stat().st_size == 0:
                raise RuntimeError(f"chromium (exit {res.returncode}) wrote no screenshot to {screenshot}")
            shot = str(screenshot)
    return {"report": str(report), "images_found": found["found"], "images_loaded": found["loaded"],
            "failed": found["failed"], "screenshot": shot}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--report", required=True, type=Path, help="the report.html to open")
    ap.add_argument("--screenshot", type=Path, help="write the first screen (1280 x 900) here as PNG")
    ap.add_argument("--budget-ms", type=int, default=5000, help="Chromium's virtual time budget for the page to load")
    args = ap.parse_args(argv)
    if not args.report.is_file():
        print(f"report_in_browser: {args.report}: no such file", file=sys.stderr)
        return 2
    chromium = find_chromium()
    if chromium is None:
        print("report_in_browser: no chromium ($CHROMIUM, chromium or chromium-browser on PATH); "
              "`apt-get install chromium`, or `make test-browser` as root", file=sys.stderr)
        return 2
    try:
        result = check_report(args.report, args.screenshot, chromium=chromium, budget_ms=args.budget_ms)
    except (OSError, RuntimeError, subprocess.TimeoutExpired) as exc:
        print(f"report_in_browser: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2))
    for f in result["failed"]:
        print(f"FAILED image: {f['alt'] or '(no alt)'}" + (f" [{f['src']}]" if f["src"] else ""), file=sys.stderr)
    return 1 if result["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
