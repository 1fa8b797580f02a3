"""The reward check that needs no RL (analysis/reward_check.py): Spearman with average ranks,
its seeded bootstrap, the transitions it reads, and a tiny run end to end."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from comfort_irl.analysis.reward_check import (
    TARGETS, _Ranks, _weighted_pearson, average_ranks, group_from_trajectories, spearman, spearman_check,
    transition_targets)
from comfort_irl.rollout.schema import Trajectory

sys.path.insert(0, str(Path(__file__).parents[1] / "pipeline"))


def _ay(n=400, seed=0):
    """|a_y|-like values with many ties (rounded to 0.01 g)."""
    return np.round(np.abs(np.random.default_rng(seed).normal(0, 0.1, n)), 2)


# ------------------------------------------------------------------ Spearman
def test_a_cost_equal_to_the_target_gives_plus_one_exactly_and_its_negative_minus_one():
    ay = _ay()
    assert len(np.unique(ay)) < ay.size / 4  # many ties
    assert spearman(ay, ay) == 1.0
    assert spearman(-ay, ay) == -1.0
    assert spearman(ay**3 + 2.0, ay) == 1.0  # any increasing map of it: ranks only
    res = spearman_check(ay, {"lat_acc_g": ay, "neg": -ay}, n_boot=50)
    assert res["lat_acc_g"]["rho"] == 1.0 and res["lat_acc_g"]["ci95"] == [1.0, 1.0]
    assert res["neg"]["rho"] == -1.0 and res["neg"]["ci95"] == [-1.0, -1.0]


def test_ties_get_average_ranks_hand_computed():
    assert average_ranks([3, 1, 2, 2]).tolist() == [4.0, 1.0, 2.5, 2.5]
    # ranks x (1, 2.5, 2.5, 4), y (1, 3, 2, 4): cov 4.5, var 4.5 and 5, rho = sqrt(0.9)
    assert spearman([1, 2, 2, 3], [1, 3, 2, 4]) == pytest.approx(np.sqrt(0.9))
    # ties on both sides: ranks (1.5, 1.5, 3.5, 3.5) and (1, 2.5, 2.5, 4): cov 3, var 4 and 4.5, rho = 1/sqrt(2)
    assert spearman([1, 1, 2, 2], [1, 2, 2, 3]) == pytest.approx(1 / np.sqrt(2))
    assert np.isnan(spearman([1, 1, 1], [1, 2, 3]))  # a constant side: undefined


def test_weighted_ranks_equal_ranking_the_resample_itself():
    """The bootstrap ranks a resample through multiplicities, without re-sorting; that must be
    Spearman on the resample written out."""
    rng = np.random.default_rng(4)
    x, y = _ay(60, 1), _ay(60, 2) + 0.5 * _ay(60, 1)
    draws = rng.integers(0, 60, 60)
    w = np.bincount(draws, minlength=60).astype(float)
    assert _weighted_pearson(_Ranks(x)(w), _Ranks(y)(w), w) == pytest.approx(spearman(x[draws], y[draws]))


def test_bootstrap_is_seeded_and_brackets_the_estimate():
    rng = np.random.default_rng(0)
    ep = np.repeat(np.arange(20), 30)
    ay = np.abs(rng.normal(0, 0.1, ep.size)) + 0.05 * rng.normal(size=20)[ep] ** 2
    cost = ay + rng.normal(0, 0.05, ep.size)
    a = spearman_check(cost, {"lat_acc_g": ay}, episodes=ep, n_boot=300, seed=7)
    b = spearman_check(cost, {"lat_acc_g": ay}, episodes=ep, n_boot=300, seed=7)
    c = spearman_check(cost, {"lat_acc_g": ay}, episodes=ep, n_boot=300, seed=8)
    assert a == b and a["lat_acc_g"]["ci95"] != c["lat_acc_g"]["ci95"]
    r = a["lat_acc_g"]
    assert r["rho"] == spearman(cost, ay) and 0.5 < r["rho"] < 1.0
    assert r["ci95"][0] < r["rho"] < r["ci95"][1]
    assert r["resampled"] == "episodes" and r["units"] == 20 and r["n"] == ep.size


def test_few_episodes_resample_blocks_and_non_finite_pairs_are_left_out():
    rng = np.random.default_rng(1)
    ep = np.repeat([3, 9], 120)
    ay = np.abs(rng.normal(0, 0.1, ep.size))
    rate = np.where(np.r_[True, ep[1:] != ep[:-1]], np.nan, ay)  # each episode's first step undefined
    r = spearman_check(ay, {"lat_acc_g": ay, "steer_rate_s": rate}, episodes=ep, n_boot=20, block=50)
    assert r["lat_acc_g"]["resampled"] == "blocks of 50 transitions"
    assert r["lat_acc_g"]["units"] == 6  # 120 transitions an episode: blocks of 50, 50, 20
    assert r["lat_acc_g"]["n"] == 240 and r["steer_rate_s"]["n"] == 238
    assert spearman_check(ay, {"a": ay}, n_boot=5, block=1)["a"]["resampled"] == "transitions"
    tiny = spearman_check([1.0, 2.0], {"a": [1.0, 2.0]}, n_boot=5)["a"]
    assert np.isnan(tiny["rho"]) and tiny["n"] == 2


# ------------------------------------------------------------------ transitions
def _traj(steer, terminated_last=True):
    T = len(steer)
    obs = np.zeros((T + 1, 31), np.float32)
    obs[:, 0] = np.arange(T + 1)
    term = np.zeros(T, bool)
    term[-1] = terminated_last
    a = np.asarray(steer, np.float32).reshape(T, 1)
    return Trajectory(observations=obs, actions_policy=a, actions=a, rewards=np.zeros(T, np.float32), terminated=term,
                      truncated=np.zeros(T, bool), dist_raced=np.arange(T, dtype=float), lat_acc_g=-np.arange(T) / 10.0,
                      lat_acc_proxy_g=np.arange(T) / 100.0, success=True)


class _Model:
    """A stand-in reward model: r(x, x′) = −x′[0] (cost = the next state's index), q̃(x) = 2·x[0]."""

    obs_dim = 31

    def transition_reward(self, s, s_next, terminated, success=None):
        assert not np.any(terminated)
        return -s_next[:, 0].astype(np.float32)

    def state_cost(self, s):
        return 2 * s[:, 0]


def test_targets_of_a_hand_made_trajectory():
    t = transition_targets(_traj([0.0, 0.1, 0.3, 0.2]), control_dt=0.02)
    assert np.isnan(t["steer_rate_s"][0])
    np.testing.assert_allclose(t["steer_rate_s"][1:], [5.0, 10.0, 5.0])  # float32 steering: default rtol
    assert t["lat_acc_g"].tolist() == [0.0, 0.1, 0.2, 0.3] and set(t) == set(TARGETS)


def test_terminal_transitions_are_left_out():
    g = group_from_trajectories("g", "dataset", _Model(), [(4, _traj([0.0, 0.1, 0.3, 0.2])), (7, _traj([0.0] * 3, False))],
                                control_dt=0.02)
    assert g.cost.tolist() == [1, 2, 3, 1, 2, 3] and g.state_cost.tolist() == [0, 2, 4, 0, 2, 4]
    assert g.episodes.tolist() == [4, 4, 4, 7, 7, 7] and g.num_episodes == 2
    res = spearman_check(g.cost, g.targets, episodes=g.episodes, n_boot=10)
    assert res["lat_acc_g"]["rho"] == 1.0 and res["steer_rate_s"]["n"] == 4


def test_recorded_frames_are_stacked_into_the_states_the_model_takes():
    from comfort_irl.io import ArtifactError
    from comfort_irl.sim.frames import stack_episode

    seen = []

    class TwoFrames(_Model):
        obs_dim = 62

        def transition_reward(self, s, s_next, terminated, success=None):
            seen.append((s, s_next))
            return super().transition_reward(s, s_next, terminated)

    traj = _traj([0.0, 0.1, 0.3, 0.2], terminated_last=False)
    group_from_trajectories("g", "dataset", TwoFrames(), [(0, traj)], control_dt=0.02, frames=2, encoding="delta")
    x = stack_episode(traj.observations, 2, "delta")
    assert np.array_equal(seen[0][0], x[:-1]) and np.array_equal(seen[0][1], x[1:])
    assert seen[0][0][0, 0] == 0.0 and seen[0][0][1, 0] == 1.0  # the delta block: frame 1 − frame 0
    with pytest.raises(ArtifactError, match="takes 62 values per state; 1 frame"):
        group_from_trajectories("g", "dataset", TwoFrames(), [(0, traj)], control_dt=0.02, frames=1)


# ------------------------------------------------------------------ a tiny run, end to end
@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """Hand-made experts → datasets (2 episodes a class) → 3 epochs of IRL; one controls cell
    copied from the shaped stage, one with its own policy, one whose policy is missing."""
    from handmade import lane_keeper_policy, write_handmade_experts

    from comfort_irl.io import write_json
    from comfort_irl.pipeline.config import load_pipeline_config
    from comfort_irl.pipeline.shaped import judge
    from comfort_irl.pipeline.stages import run_generate, run_irl

    run = tmp_path_factory.mktemp("run")
    cfg = load_pipeline_config("quick", overrides=["experts.k=2", "generate.episodes_per_model=1", "irl.max_epochs=3",
                                                   "generate.figures=false"])
    stems = write_handmade_experts(run, 2)
    write_json(run / "experts" / "summary.json", {"k_target": 2, "count": 2, "attempts": 2, "accepted": [
        {"index": i, "seed": i, "path": str(s), "max_abs_lat_acc_g": 0.1, "max_abs_lat_acc_proxy_g": 0.01}
        for i, s in enumerate(stems)]})
    run_generate(run, cfg, progress=False)
    run_irl(run, cfg, progress=False)
    seeds = []
    for stem, tag, gain in ((run / "shaped" / "policy_seed005", "learned_constrained_seed005", 0.6),
                            (run / "controls" / "policy_kai_plain_seed005", "kai_plain_seed005", 0.9)):
        policy = lane_keeper_policy(pos_gain=gain)
        metrics, _ = judge(policy, cfg.env, 5, 0.3, "physical", {"id": tag, "seed": 5})
        policy.save(stem)
        write_json(run / "controls" / f"{tag}.json", {"cell_key": tag, "metrics": metrics})
        seeds.append(metrics)
    write_json(run / "shaped" / "seed005.json", {"cell_key": "learned_constrained_seed005", "metrics": seeds[0]})
    write_json(run / "controls" / "summary.json", {"conditions": [
        {"trainer": "constrained", "reward": "learned", "seeds": [seeds[0]]},
        {"trainer": "plain", "reward": "kai", "seeds": [seeds[1]]},
        {"trainer": "plain", "reward": "survival", "seeds": [{**seeds[1], "seed": 6}]}]})
    return run, cfg


def test_tiny_run_end_to_end(tiny_run):
    from comfort_irl.analysis.report import build_blocks, validate_results
    from comfort_irl.analysis.reward_check import run_reward_check
    from comfort_irl.analysis.render import render_md
    from comfort_irl.data.loader import read_episodes
    from comfort_irl.io import read_json
    from comfort_irl.irl import RewardModel
    from test_report import _results

    run, cfg = tiny_run
    model = RewardModel.load(run / "irl" / "reward_model")
    entry, fig, kept = run_reward_check(run, model, cfg)
    assert (run / fig).stat().st_size > 0
    assert entry["split_source"].startswith("model.meta")  # the IRL stage's own held-out episodes
    held = model.meta["training_data"]["holdout_episodes"]
    groups = {g["name"]: g for g in entry["groups"]}
    assert list(groups) == ["expert, held out", "baseline, held out", "expert + baseline, held out",
                            "constrained × learned", "plain × kai"]
    for cls in ("expert", "baseline"):
        trajs = [t for e, t in read_episodes(run, cls) if e in held[cls]]
        n = sum(int((~t.terminated).sum()) for t in trajs)
        g = groups[f"{cls}, held out"]
        assert g["transitions"] == g["cost"]["lat_acc_g"]["n"] == g["state_cost"]["lat_acc_proxy_g"]["n"] == n
        assert g["cost"]["steer_rate_s"]["n"] == n - len(trajs)  # each episode's first step has no rate
        assert g["cost"]["lat_acc_g"]["resampled"] == "blocks of 50 transitions"
    assert groups["expert + baseline, held out"]["transitions"] == (groups["expert, held out"]["transitions"]
                                                                   + groups["baseline, held out"]["transitions"])
    assert groups["plain × kai"]["seeds"] == [5]
    # the controls groups keep the runs they re-drove (the course map draws them): the judged run, bit for bit
    runs = {g.name: g.trajectories for g in kept if g.source == "controls"}
    assert [s for s, _ in runs["plain × kai"]] == [5] and all(not g.trajectories for g in kept if g.source == "dataset")
    judged = read_json(run / "controls" / "kai_plain_seed005.json")["metrics"]["max_lat_acc_g"]
    assert float(np.max(np.abs(runs["plain × kai"][0][1].lat_acc_g))) == judged
    assert entry["controls"].startswith("2 controls policies re-driven") and "2 of them reproduced" in entry["controls"]
    assert "survival_plain_seed006" in entry["controls"]  # no policy: said, and left out
    for g in entry["groups"]:
        for key in ("cost", "state_cost"):
            for r in g[key].values():
                assert -1.0 <= r["rho"] <= 1.0 and r["ci95"][0] <= r["ci95"][1]
    results = {**_results(), "reward_check": entry, "paper_comparison": [{"quantity": "q", "paper": 1, "ours": 1}]}
    validate_results(results)
    md = render_md(build_blocks(results, {"reward_check": fig}))
    assert "Does the learned reward price comfort?" in md and "| plain × kai | −r(x, x′) | 1 |" in md


def test_a_run_without_controls_checks_the_datasets_only(tiny_run):
    from comfort_irl.analysis.reward_check import reward_check
    from comfort_irl.irl import RewardModel

    run, cfg = tiny_run
    model = RewardModel.load(run / "irl" / "reward_model")
    entry, groups = reward_check(run, model, cfg.env, n_boot=20, controls=False)
    assert [g.source for g in groups] == ["dataset"] * 3 and "datasets only" in entry["controls"]
    empty = run.parent / (run.name + "_nocontrols")
    empty.mkdir()
    (empty / "datasets").symlink_to(run / "datasets")
    entry, groups = reward_check(empty, model, cfg.env, n_boot=20)
    assert len(groups) == 3 and entry["controls"].startswith("no controls in this run")
