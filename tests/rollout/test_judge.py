"""Comfort judged for any policy (``rollout.judge_policy``, ``comfort-irl judge``)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from comfort_irl.rollout import judge_policy
from comfort_irl.sim import EnvConfig

ROOT = Path(__file__).resolve().parents[2]


def zero_steering(obs):
    return np.zeros((len(obs), 1))


def test_zero_steering_on_a_straight_road_is_zero_g(tmp_path):
    """Aligned on the axis without start noise, a car that never steers keeps heading straight:
    no lateral acceleration at all, physical or proxy, so every run is comfortable."""
    res = judge_policy(zero_steering, EnvConfig(track="straight", max_episode_steps=1400), seeds=(0, 1), out=tmp_path)
    assert res["n"] == 2 and res["finished"] == 2 and res["comfortable"] == 2
    for r in res["runs"]:
        assert r["max_lat_acc_g"] == 0.0 and r["max_lat_acc_proxy_g"] == 0.0
        assert r["measures"]["iso2631_wd_rms_m_s2"] == 0.0 and r["measures"]["iso2631_band"] == "not uncomfortable"
    assert json.loads((tmp_path / "judge.json").read_text())["comfortable"] == 2
    assert all(Path(f).is_file() for f in res["figures"])


def test_bad_policies_are_refused_naming_what_was_expected():
    with pytest.raises(ValueError, match=r"expected one steering value per observation, shape \(1, 1\)"):
        judge_policy(lambda obs: np.zeros(3), EnvConfig(track="straight"))

    class TwoFrames:  # a policy that reads a 2-frame state
        normalizer = type("N", (), {"dim": 62})()

        def __call__(self, obs):
            return np.zeros((len(obs), 1))

    with pytest.raises(ValueError, match="the policy reads 62 observation values, the env gives 31"):
        judge_policy(TwoFrames(), EnvConfig())
    with pytest.raises(TypeError, match="expected a callable obs -> steering"):
        judge_policy(42, EnvConfig())


def test_the_command_names_a_missing_policy(tmp_path, capsys):
    from comfort_irl.cli import main

    assert main(["judge", "--policy", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope.json: no saved policy there" in err[0]


def test_the_command_judges_a_saved_policy(tmp_path, capsys):
    """A saved policy (a DDPG actor, untrained) judged by the command: its numbers are the
    function's on the same env."""
    import torch

    from comfort_irl.agents.networks import Actor
    from comfort_irl.agents.policy import Policy
    from comfort_irl.cli import main
    from comfort_irl.rollout import ObsNormalizer

    torch.manual_seed(0)
    policy = Policy(Actor(31, 1, (8, 8)), ObsNormalizer.torcs())
    policy.save(tmp_path / "policy_x")
    assert main(["judge", "--policy", str(tmp_path / "policy_x"), "--track", "straight", "--seeds", "3",
                 "--out", str(tmp_path / "out")]) == 0
    shown = json.loads(capsys.readouterr().out)
    again = judge_policy(Policy.load(tmp_path / "policy_x"), EnvConfig(track="straight", max_episode_steps=2500), seeds=(3,))
    assert shown["runs"][0]["max_lat_acc_g"] == again["runs"][0]["max_lat_acc_g"]
    assert (tmp_path / "out" / "judge.json").is_file()


def test_the_command_judges_on_the_runs_dynamics(tmp_path, capsys):
    """A policy saved in a run judged on that run's simulator set-up (the profiles' torcs): the
    verdict the shaped stage gave it, bit for bit; --dynamics nominal judges it on the other one."""
    sys.path.insert(0, str(Path(__file__).parents[1] / "pipeline"))
    from handmade import lane_keeper_policy

    from comfort_irl.cli import main
    from comfort_irl.pipeline.config import load_pipeline_config, save_run_config
    from comfort_irl.pipeline.shaped import judge

    run = tmp_path / "run"
    cfg = load_pipeline_config("quick")
    assert cfg.env.dynamics == "torcs"
    save_run_config(run, cfg)
    policy = lane_keeper_policy()
    stage, _ = judge(policy, cfg.env, 100, 0.3, "physical", {"id": "seed100", "seed": 100})
    policy.save(run / "shaped" / "policy_seed100", extra_meta={"evaluation": stage})
    stem = str(run / "shaped" / "policy_seed100")
    assert main(["judge", "--policy", stem, "--seeds", "100"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["dynamics"] == "torcs" and shown["runs"][0]["max_lat_acc_g"] == stage["max_lat_acc_g"]
    assert main(["judge", "--policy", stem, "--seeds", "100", "--dynamics", "nominal"]) == 0
    nominal = json.loads(capsys.readouterr().out)
    assert nominal["dynamics"] == "nominal" and nominal["runs"][0]["max_lat_acc_g"] != stage["max_lat_acc_g"]


def test_the_sb3_example_trains_td3_on_the_learned_reward_and_judges_it(tmp_path):
    """examples/sb3_td3_judged.py on a reward model with hand-set (random) networks: TD3 trains a
    few hundred steps through ShapedRewardWrapper, and its predict() is judged like any policy."""
    import torch

    from comfort_irl.irl import RewardModel, TerminalPricing, mlp
    from comfort_irl.rollout import ObsNormalizer

    torch.manual_seed(0)
    arch = {"in_dim": 31, "hidden": [24, 12, 6], "dropout_in": 0.2, "dropout_hidden": 0.5, "activation": "selu"}
    RewardModel(*[mlp(31) for _ in range(3)], gamma=0.99, normalizer=ObsNormalizer.torcs(), architecture=arch,
                terminal=TerminalPricing("absorbing", -1.0, 0.1)).save(tmp_path / "run" / "irl" / "reward_model")
    spec = importlib.util.spec_from_file_location("sb3_td3_judged", ROOT / "examples" / "sb3_td3_judged.py")
    example = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = example
    spec.loader.exec_module(example)
    res = example.train_and_judge(str(tmp_path / "run"), steps=400, seeds=(0,), out=str(tmp_path / "judged"))
    assert res["n"] == 1 and 0 <= res["comfortable"] <= 1 and np.isfinite(res["runs"][0]["max_lat_acc_g"])
    assert (tmp_path / "judged" / "judge.json").is_file()
