"""The README's main job for real: ``comfort-irl reproduce --profile quick``, killed once after
its first stage and run again. Slow (minutes): CI runs it in its own step."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from comfort_irl.analysis.report import validate_results
from comfort_irl.jobs.manifest import Manifest

pytestmark = pytest.mark.slow

CLI = [sys.executable, "-m", "comfort_irl.cli"]


def _entry(run: Path, name: str):
    try:
        return Manifest.open(run).entry(name)
    except Exception:  # the file may be mid-rename while we poll
        return None


def test_quick_reproduce_survives_a_kill_and_reports(tmp_path):
    run = tmp_path / "quick"
    # a run directory relative to the working directory, as `make quick` gives it
    proc = subprocess.Popen(CLI + ["reproduce", "--profile", "quick", "--out", "quick", "--no-progress"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path)
    deadline = time.time() + 1200
    while True:
        e = _entry(run, "generate")
        if e and e.get("status") in ("running", "complete"):
            break
        assert proc.poll() is None, "reproduce ended before reaching the generate stage"
        assert time.time() < deadline
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    experts_done = Manifest.open(run).entry("train-experts")
    assert experts_done["status"] == "complete"

    t0 = time.time()
    out = subprocess.run(CLI + ["reproduce", "--profile", "quick", "--out", "quick", "--no-progress"],
                         capture_output=True, text=True, timeout=1800, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "[train-experts] complete with the same configuration: skipped" in out.stdout
    m = Manifest.open(run)
    assert m.entry("train-experts")["finished"] == experts_done["finished"]  # not redone
    for name in ("generate", "irl", "train-shaped", "controls", "analyse"):
        assert m.entry(name)["status"] == "complete"
    res = json.loads((run / "results.json").read_text())
    validate_results(res)
    assert res["profile"] == "quick"
    assert {c["reward"] for c in res["controls"]["conditions"]} == {"learned", "kai", "survival", "permuted"}
    assert (run / "report.html").stat().st_size > 10_000  # figures embedded
    print(f"resumed quick reproduce finished in {time.time() - t0:.0f} s")
