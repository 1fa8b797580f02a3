"""Helpers shared by the pipeline tests."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "controls_grid.py"


@pytest.fixture(scope="session")
def run_controls_grid():
    """``run_controls_grid(run, out, rewards=..., trainers=..., bounds=...)``: benchmarks/controls_grid.py
    on a finished run, seed 5, both stops from one whole-budget training of 600 env steps; its JSON."""
    def run(run_dir: Path, out: Path, *, rewards: str, trainers: str, bounds: str) -> dict:
        proc = subprocess.run(
            [sys.executable, str(SCRIPT), "--run", str(run_dir), "--rewards", rewards, "--trainers", trainers,
             "--seeds", "5", "--patience", "-1", "--bounds", bounds, "--workers", "1", "--out", str(out),
             "--set", "total_env_steps=600", "--set", "warmup_steps=200", "--set", "eval_interval=300",
             "--set", "checkpoint_interval=100"], capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
        return json.loads(proc.stdout)

    return run
