"""Re-judging shaped-stage policies in a real TORCS 1.3.7 (marker ``torcs``): ``torcs compare
--shaped`` drives each reported policy as the stage judged it (no noise, its training seed) in
both simulators, its built-in side the stage's own verdict bit for bit; ``judge --simulator
torcs`` starts its own race, drives the same course and leaves no TORCS process behind."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "pipeline"))
from handmade import lane_keeper_policy  # noqa: E402

from comfort_irl.cli import main
from comfort_irl.pipeline.config import load_pipeline_config, save_run_config
from comfort_irl.pipeline.shaped import judge

pytestmark = pytest.mark.torcs

PORT = 3640


def _shaped_run(tmp_path: Path) -> tuple[Path, dict]:
    run = tmp_path / "run"
    cfg = load_pipeline_config("quick")
    save_run_config(run, cfg)
    policy = lane_keeper_policy()
    metrics, _ = judge(policy, cfg.env, 100, cfg.comfort.threshold_g, cfg.comfort.measure, {"id": "seed100", "seed": 100})
    policy.save(run / "shaped" / "policy_seed100", extra_meta={"reward": "learned", "evaluation": metrics})
    return run, metrics


def test_compare_shaped_judges_the_stage_policies_in_both(torcs_install, tmp_path, capsys):
    run, metrics = _shaped_run(tmp_path)
    assert main(["torcs", "compare", "--run", str(run), "--dir", str(torcs_install.root), "--no-drive", "--shaped",
                 "--port", str(PORT)]) == 0
    sh = json.loads((run / "torcs" / "compare.json").read_text())["shaped"]
    (row,) = sh["policies"]
    assert row["policy"] == "policy_seed100" and row["seed"] == 100
    # the built-in side is the stage's deterministic course run again: the same verdict and a_y
    assert row["builtin"]["comfortable"] == metrics["comfortable"] == row["reported"]["comfortable"]
    assert row["builtin"]["max_lat_acc_g"] == metrics["max_lat_acc_g"]
    # the lane keeper holds the road centre in both (reads angle and trackPos only)
    assert row["torcs"]["success"] and row["torcs"]["distance_m"] >= 600.0
    assert row["rms_lateral_diff_m"] < 0.1  # tol: the experts' drive measured 0.013 m for this keeper
    assert sh["summary"]["n"] == 1 and sh["summary"]["torcs"]["finished"] == 1
    assert sh["summary"]["verdicts_differ"] == int(row["builtin"]["comfortable"] != row["torcs"]["comfortable"])
    out = json.loads(capsys.readouterr().out.split("\n", 1)[-1])
    assert out["shaped"]["n"] == 1


def test_judge_starts_its_own_torcs_race(torcs_install, tmp_path, capsys):
    run, _ = _shaped_run(tmp_path)
    out = tmp_path / "judged"
    assert main(["judge", "--policy", str(run / "shaped" / "policy_seed100"), "--simulator", f"torcs:{PORT + 1}",
                 "--torcs-dir", str(torcs_install.root), "--seeds", "100", "--out", str(out)]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["simulator"] == f"torcs:{PORT + 1}" and res["dynamics"] == "torcs"  # the run's set-up
    assert res["finished"] == 1 and res["runs"][0]["distance_m"] >= 600.0
    assert json.loads((out / "judge.json").read_text())["env"]["simulator"] == f"scr://127.0.0.1:{PORT + 1}"
    assert (out / "torcs" / "torcs.log").exists()
    left = subprocess.run(["pgrep", "-f", str(out / "torcs")], capture_output=True, text=True).stdout
    assert left == ""
