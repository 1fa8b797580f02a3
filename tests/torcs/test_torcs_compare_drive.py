"""``comfort-irl torcs compare`` in a real TORCS 1.3.7 (marker ``torcs``): one hand-made expert
(the linearised lane keeper written as a DDPG actor) driven at both noise levels; compare.json
has one row per (expert, noise) and its built-in side is a direct built-in rollout with the same
seed; the figure is written, TORCS's output stays under RUN/torcs/ and no TORCS process is left."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "pipeline"))
from handmade import write_handmade_experts  # noqa: E402

from comfort_irl.agents.policy import Policy
from comfort_irl.cli import main
from comfort_irl.pipeline.config import load_pipeline_config, save_run_config
from comfort_irl.experiments.torcs_compare import NOISE, trajectory_metrics
from comfort_irl.rollout import rollout_course

pytestmark = pytest.mark.torcs

PORT = 3620


def test_compare_drives_both_simulators(torcs_install, tmp_path, capsys):
    run = tmp_path / "run"
    cfg = load_pipeline_config("quick")
    save_run_config(run, cfg)
    stem = write_handmade_experts(run, 2)[0]
    assert main(["torcs", "compare", "--run", str(run), "--dir", str(torcs_install.root), "--experts", "1",
                 "--port", str(PORT), "--seed", "7"]) == 0
    c = json.loads((run / "torcs" / "compare.json").read_text())
    rows = c["drive"]["trajectories"]
    assert [(r["expert"], r["class"], r["seed"]) for r in rows] == [("expert_00", "expert", 7), ("expert_00", "baseline", 7)]
    policy = Policy.load(stem)
    for r in rows:
        direct = rollout_course(policy, dataclasses.replace(cfg.env, simulator="builtin"), seed=7, steer_noise=NOISE[r["class"]])[0]
        assert r["builtin"] == trajectory_metrics(direct)
    # the hand-made expert reads angle and trackPos only (not z, whose start value differs between the
    # simulators), so it holds the road centre in both: 0.013 m and 0.070 m RMS apart when measured
    expert, baseline = rows
    assert expert["torcs"]["finished"] and expert["torcs"]["distance_m"] >= 600.0
    assert expert["rms_lateral_diff_m"] < 0.05 and baseline["rms_lateral_diff_m"] < 0.2
    assert c["drive"]["summary"]["expert"]["finished"] == {"builtin": 1, "torcs": 1}
    assert (run / "figures" / "torcs_vs_builtin.png").stat().st_size > 0
    assert (run / "torcs" / "race" / "torcs.log").exists()
    left = subprocess.run(["pgrep", "-f", str(run / "torcs")], capture_output=True, text=True).stdout
    assert left == ""
    out = json.loads(capsys.readouterr().out.split("\n", 2)[-1])
    assert out["drive"]["expert"]["n"] == 1 and out["torcs_run"] is None
