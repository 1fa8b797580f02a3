"""CI's entry point fails a step that cannot run however it is started: .ci/run sets CI itself,
so .ci/skip.sh's ci_skip fails there even when the runner exports no CI (or CI=false)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _prelude() -> str:
    """.ci/run up to (and with) its sourcing of .ci/skip.sh: what every step runs under."""
    text = (ROOT / ".ci" / "run").read_text()
    line = "\n. .ci/skip.sh\n"
    return text[: text.index(line) + len(line)]


def test_a_step_that_cannot_run_fails_under_ci_run_even_without_ci(tmp_path):
    (tmp_path / ".ci").mkdir()
    (tmp_path / ".ci" / "skip.sh").write_text((ROOT / ".ci" / "skip.sh").read_text())
    script = tmp_path / ".ci" / "probe"
    script.write_text(_prelude() + '\n(ci_skip torcs "no torcs here")\necho "not reached"\n')
    for ci in (None, "", "0", "false"):
        env = {k: v for k, v in os.environ.items() if k != "CI"}
        if ci is not None:
            env["CI"] = ci
        out = subprocess.run(["bash", str(script)], capture_output=True, text=True, env=env, timeout=30)
        assert out.returncode == 1, (ci, out.stdout, out.stderr)
        assert "FAILED: torcs step: no torcs here" in out.stderr and "SKIPPED" not in out.stdout + out.stderr
        assert "not reached" not in out.stdout


def test_the_make_targets_alone_still_skip_with_the_reason(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    out = subprocess.run(["bash", "-c", f'. {ROOT / ".ci" / "skip.sh"}; ci_skip torcs "no torcs here"'],
                         capture_output=True, text=True, env=env, timeout=30)
    assert out.returncode == 0 and out.stdout.strip() == "SKIPPED: torcs step: no torcs here"


def test_the_browser_step_without_chromium_or_apt_skips_alone_and_fails_under_ci(tmp_path):
    """.ci/browser.sh (make test-browser, CI's browser step) where neither chromium nor apt-get can
    be found: SKIPPED with the reason when run alone, FAILED under CI (.ci/skip.sh's ci_skip)."""
    import shutil

    bin_dir = tmp_path / "bin"  # a PATH with only what the script needs before it looks for chromium
    bin_dir.mkdir()
    for tool in ("bash", "dirname", "id", "tr"):
        (bin_dir / tool).symlink_to(shutil.which(tool))
    for ci, rc, stream, line in ((None, 0, "stdout", "SKIPPED: browser step: no chromium on PATH and no apt-get"),
                                 ("true", 1, "stderr", "FAILED: browser step: no chromium on PATH and no apt-get")):
        env = {"PATH": str(bin_dir), "HOME": str(tmp_path), **({"CI": ci} if ci else {})}
        out = subprocess.run([str(bin_dir / "bash"), str(ROOT / ".ci" / "browser.sh")], capture_output=True, text=True,
                             env=env, timeout=30)
        assert out.returncode == rc, (ci, out.stdout, out.stderr)
        assert getattr(out, stream).startswith(line), (ci, out.stdout, out.stderr)


def test_ci_runs_the_browser_step():
    text = (ROOT / ".ci" / "run").read_text()
    assert 'echo "== step: the report in headless Chromium (make test-browser) =="\nmake test-browser\n' in text


def test_the_torcs_step_that_cannot_get_torcs_skips_alone_and_fails_under_ci(tmp_path):
    """.ci/torcs.sh (make test-torcs, CI's TORCS step) on a PATH without apt-get and no TORCS
    sources: SKIPPED with the reason when run alone, FAILED under CI, whether or not torcs-bin is
    installed (without it the script stops at apt-get, with it at `apt-get source`)."""
    import shutil

    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in ("bash", "dirname", "id", "tr", "ls", "head", "tail", "mkdir"):
        (bin_dir / tool).symlink_to(shutil.which(tool))
    for ci, rc, stream, line in ((None, 0, "stdout", "SKIPPED: torcs step: "), ("true", 1, "stderr", "FAILED: torcs step: ")):
        env = {"PATH": str(bin_dir), "HOME": str(tmp_path), "TORCS_CI_DIR": str(tmp_path / "work"), **({"CI": ci} if ci else {})}
        out = subprocess.run([str(bin_dir / "bash"), str(ROOT / ".ci" / "torcs.sh")], capture_output=True, text=True,
                             env=env, timeout=30)
        assert out.returncode == rc, (ci, out.stdout, out.stderr)
        assert getattr(out, stream).startswith(line) and "apt-get" in getattr(out, stream), (ci, out.stdout, out.stderr)
