"""benchmarks/report_in_browser.py: a report opened in headless Chromium fails, naming each image,
when one does not load (bytes that are no image, a figure file that was missing), and passes when
all load. Marker ``browser`` (deselected by default; ``make test-browser`` installs Chromium and runs
these). Without Chromium they skip, except on CI (CI set), where they fail."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "report_in_browser.py"
sys.path.insert(0, str(ROOT / "tests" / "analysis"))


def _on_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false")


@pytest.fixture(scope="module")
def chromium() -> str:
    """$CHROMIUM, else chromium or chromium-browser on PATH; missing, a skip (a failure on CI)."""
    found = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    if not found:
        why = "no chromium ($CHROMIUM, chromium or chromium-browser on PATH): `make test-browser` installs it (apt, as root)"
        if _on_ci():
            pytest.fail(f"{why}; CI={os.environ['CI']} requires it")
        pytest.skip(why)
    return found


def _report(folder: Path, figures: dict[str, bytes | None]) -> Path:
    """A tiny report (tests/analysis/test_report.py's results) with the given figure files: bytes
    written under figures/, None left missing."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from test_report import _results

    from comfort_irl.analysis.report import write_report

    (folder / "figures").mkdir(parents=True)
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([0, 1], [0, 1])
    fig.savefig(folder / "figures" / "good.png")
    plt.close(fig)
    rel = {}
    for name, data in figures.items():
        rel[name] = f"figures/{name}.png"
        if data is not None:
            (folder / rel[name]).write_bytes(data)
    rel["fig7_seed0"] = "figures/good.png"
    return write_report(folder, _results(), rel)["report_html"]


def _run(report: Path, *args: str, chromium: str | None) -> subprocess.CompletedProcess:
    env = {**os.environ, **({"CHROMIUM": chromium} if chromium else {})}
    return subprocess.run([sys.executable, str(SCRIPT), "--report", str(report), *args], capture_output=True, text=True,
                          env=env, timeout=300)


@pytest.mark.browser
def test_a_report_whose_images_all_load_passes_and_its_first_screen_is_shot(tmp_path, chromium):
    from PIL import Image

    report = _report(tmp_path / "good", {})
    before = sorted(p.name for p in report.parent.iterdir())
    out = _run(report, "--screenshot", str(tmp_path / "shot.png"), chromium=chromium)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["images_found"] == res["images_loaded"] == 1 and res["failed"] == []
    assert res["screenshot"] == str(tmp_path / "shot.png")
    with Image.open(tmp_path / "shot.png") as im:
        assert im.size == (1280, 900)
        lo, hi = im.convert("L").getextrema()
        assert hi - lo > 128  # dark text on the white page: not a blank screen
    assert sorted(p.name for p in report.parent.iterdir()) == before  # nothing written beside the report


@pytest.mark.browser
def test_a_planted_broken_image_fails_naming_it(tmp_path, chromium):
    """Fig. 8's file holds bytes that are no PNG (the page embeds them; the browser cannot decode
    them) and the overlay's file is missing (the renderer writes a placeholder): both named."""
    report = _report(tmp_path / "bad", {"fig8_gradients": b"not a png at all", "trajectories_overlay": None})
    out = _run(report, chromium=chromium)
    assert out.returncode == 1
    res = json.loads(out.stdout)
    assert res["images_found"] == 3 and res["images_loaded"] == 1 and len(res["failed"]) == 2
    failed = [ln for ln in out.stderr.splitlines() if ln.startswith("FAILED image: ")]
    assert len(failed) == 2
    assert failed[0].startswith("FAILED image: Fig. 8") and "[data:image/png;base64," in failed[0]
    assert failed[1] == "FAILED image: figure missing: figures/trajectories_overlay.png"


def test_without_chromium_it_says_so_and_exits_2(tmp_path):
    report = tmp_path / "report.html"
    report.write_text("<html><body></body></html>")
    out = _run(report, chromium=str(tmp_path / "no-such-chromium"))
    assert out.returncode == 2 and "no-such-chromium" in out.stderr and out.stdout == ""
    out = _run(tmp_path / "absent.html", chromium=None)
    assert out.returncode == 2 and "absent.html: no such file" in out.stderr
