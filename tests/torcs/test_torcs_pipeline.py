"""``--simulator torcs``: a stage command starts its own TORCS races, trains in them and stops them
(marker ``torcs``). One expert attempt of the quick profile (seed 1, which passes at 20,000 env
steps in TORCS: about 20 s)."""

from __future__ import annotations

import json
import subprocess

import pytest

from comfort_irl.cli import main

pytestmark = pytest.mark.torcs


def _torcs_processes(run) -> list[str]:
    out = subprocess.run(["pgrep", "-af", "torcs-bin"], capture_output=True, text=True).stdout
    return [line for line in out.splitlines() if str(run) in line]


def test_train_experts_in_torcs_started_by_the_command(torcs_install, tmp_path, capsys):
    run = tmp_path / "run"
    argv = ["train-experts", "--profile", "quick", "--simulator", "torcs:3470", "--torcs-dir", str(torcs_install.root),
            "--set", "experts.k=1", "--set", "experts.max_attempts=1", "--set", "experts.first_seed=1",
            "--set", "experts.noisy_runs=0",  # the plumbing, not the acceptance: 4 training cars and one evaluation car
            "--no-progress", "--out", str(run)]
    assert main(argv) == 0
    assert not _torcs_processes(run)  # stopped with the command
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["env"]["simulator"] == "scr://127.0.0.1:3470"  # what the stages drove, kept for a resume
    # five single-car races (4 training envs + the evaluations' car), their output under RUN/torcs
    assert sorted(p.name for p in (run / "torcs").iterdir()) == [f"car{i}" for i in range(5)]
    assert all((run / "torcs" / f"car{i}" / "torcs.log").stat().st_size > 0 for i in range(5))
    att = json.loads((run / "experts" / "attempts.json").read_text())["attempts"]
    assert [a["status"] for a in att] == ["passed"]
    m = att[0]["metrics"]
    # TORCS's control period averages 0.021 s: the course takes ~1291 steps there, 1362 built-in
    assert 1280 <= m["num_steps"] <= 1300 and m["distance_m"] >= 600.0 and m["max_abs_lat_acc_g"] < 0.3
    assert (run / "experts" / "expert_00.safetensors").is_file()
    capsys.readouterr()
    assert main(argv) == 0  # the same command again: the stage is complete, nothing retrained
    out = capsys.readouterr().out
    assert json.loads(out[out.index("\n{") + 1:])["train-experts"]["skipped"] is True
    assert not _torcs_processes(run)
