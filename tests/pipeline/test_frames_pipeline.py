"""The whole pipeline on a K-frame state (``env.frames = 2``, frame differences) with held baseline
noise: every stage takes the state from ``[env]``: the datasets keep 31-sensor frames, LogReg-IRL,
the permutation control's model and the policies read 2·31 values, and the report names them."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from comfort_irl.pipeline.config import load_pipeline_config, save_run_config
from comfort_irl.pipeline.stages import pipeline_stages
from comfort_irl.jobs.manifest import run_stages

sys.path.insert(0, str(Path(__file__).parent))
from handmade import with_handmade_experts  # noqa: E402

OVERRIDES = [
    "env.frames=2", "env.frame_encoding=delta",
    "generate.baseline_noise=0.05", "generate.baseline_noise_process=hold", "generate.baseline_noise_time_s=0.5",
    "experts.k=2", "generate.episodes_per_model=1", "irl.max_epochs=3",
    "shaped.seeds=[5]", "shaped.workers=1", "shaped.ddpg.total_env_steps=600", "shaped.ddpg.warmup_steps=200",
    "shaped.ddpg.eval_interval=300", "shaped.ddpg.checkpoint_interval=100",
    "controls.seeds=[5]", "controls.workers=1", 'controls.rewards=["learned", "kai", "permuted"]', 'controls.trainers=["plain"]',
]


@pytest.fixture(scope="module")
def frames_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("frames_run")
    cfg = load_pipeline_config("quick", overrides=OVERRIDES)
    save_run_config(run, cfg)
    stages = with_handmade_experts(pipeline_stages(cfg, progress=False), frames=2, frame_encoding="delta")
    run_stages(run, stages, log=lambda s: None)
    return run, cfg


def test_every_stage_reads_the_k_frame_state(frames_run):
    from comfort_irl.agents.policy import Policy
    from comfort_irl.data.loader import load_irl_arrays, read_trajectories
    from comfort_irl.irl import RewardModel

    run, cfg = frames_run
    assert cfg.shaped.trainer == "plain"
    base = read_trajectories(run, "baseline")
    assert base[0].observations.shape[1] == 31  # the datasets keep 31-sensor frames
    steer = base[0].actions[:, 0] - base[0].actions_policy[:, 0]
    assert np.unique(np.round(steer[:25], 6)).size == 1  # the held noise: one draw for the first 0.5 s
    assert RewardModel.load(run / "irl" / "reward_model").obs_dim == 62
    assert RewardModel.load(run / "controls" / "permuted" / "reward_model").obs_dim == 62
    policy = Policy.load(run / "shaped" / "policy_seed005")
    assert policy.normalizer.dim == 62
    np.testing.assert_array_equal(policy.normalizer.offset[:31], 0.0)  # a difference block has no offset
    a = load_irl_arrays(run, 2, "delta")
    np.testing.assert_array_equal(a.expert_s[:, 31:], load_irl_arrays(run).expert_s)
    res = json.loads((run / "results.json").read_text())
    names = [s["name"] for s in res["gradients"]["sensors"]]
    assert len(names) == 62 and "ΔspeedY" in names and "speedY" in names
    assert {g["name"] for g in res["reward_check"]["groups"]} >= {"plain × learned", "plain × permuted"}
    conds = {(c["trainer"], c["reward"]) for c in res["controls"]["conditions"]}
    assert conds == {("plain", "learned"), ("plain", "kai"), ("plain", "permuted")}


def test_a_policy_of_another_state_is_refused(frames_run):
    """A 2-frame policy on a 1-frame env fails at once, naming both sizes."""
    from comfort_irl.agents.policy import Policy
    from comfort_irl.rollout import rollout_course
    from comfort_irl.sim import EnvConfig

    run, _ = frames_run
    policy = Policy.load(run / "shaped" / "policy_seed005")
    with pytest.raises(ValueError, match="62"):
        rollout_course(policy, EnvConfig(), num_cars=1, seed=0)


def test_the_peers_reward_scales_read_the_k_frame_state(frames_run):
    """benchmarks/peers.py's normalisation reference is the run's K-frame transitions (a 2-frame
    history run once failed there: 'model takes 62, data/env has 31')."""
    import importlib.util

    run, _ = frames_run
    path = Path(__file__).resolve().parents[2] / "benchmarks" / "peers.py"
    spec = importlib.util.spec_from_file_location("peers_k_frames", path)
    peers = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = peers  # its dataclasses look their module up there
    spec.loader.exec_module(peers)
    scales = peers.reward_scales_for(peers.load_setup(run), {})
    assert scales["learned"]["scale"] == 1.0 and scales["learned"]["rms"] > 0


def test_controls_grid_runs_on_a_k_frame_run_with_both_stops_from_one_training(frames_run, tmp_path, run_controls_grid):
    """benchmarks/controls_grid.py on the 2-frame run (it once called scales_for_run without the
    run's frames: 'model takes 62, data/env has 31'): every condition, two bounds, the whole budget,
    and each cell's first-finish stop beside it."""
    run, _ = frames_run
    res = run_controls_grid(run, tmp_path / "cells", rewards="learned,permuted,oracle,survival", trainers="plain",
                            bounds="0.1,0.25")
    assert res["frames"] == 2 and res["frame_encoding"] == "delta"
    rows = {(c["bound"], c["stop"], c["reward"]): c for c in res["conditions"]}
    assert set(rows) == {(b, s, r) for b in (0.1, 0.25) for s in ("first", "whole")
                         for r in ("learned", "permuted", "oracle", "survival")}
    for (bound, stop, reward), row in rows.items():
        assert row["n"] == 1 and row["cells"][0]["seed"] == 5
        if stop == "first" and not row["finished"]:  # no finish: the stop trains the whole budget too
            assert row["cells"][0] == rows[(bound, "whole", reward)]["cells"][0]
        if stop == "first" and row["finished"]:
            assert row["cells"][0]["selected_env_steps"] <= rows[(bound, "whole", reward)]["cells"][0]["env_steps"]
