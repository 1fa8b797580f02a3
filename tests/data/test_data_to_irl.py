"""Datasets → loader → LogReg-IRL → classifier and gradient analyses, end to end on the toy env.

Toy: expert steering noise 0.01, baseline 0.5; obs[0] records the applied steering, so the
baseline states are far more spread in feature 0 and F(s) separates the classes well.
"""

from __future__ import annotations

import numpy as np

from comfort_irl.analysis.classifier import evaluate_density_ratio_classifier
from comfort_irl.analysis.gradients import state_cost_gradients
from comfort_irl.data.generate import GenerateConfig, generate_trajectories
from comfort_irl.rollout.comfort import ComfortConfig
from comfort_irl.data.loader import load_irl_arrays
from comfort_irl.irl.trainer import IRLConfig, train_logreg_irl

from toy_data_env import ToyVectorEnv


def test_toy_datasets_train_a_separating_classifier(tmp_path, toy_policies):
    cfg = GenerateConfig(episodes_per_model=4, baseline_noise=0.5, figures=False, seed=3)
    generate_trajectories(tmp_path, cfg, ToyVectorEnv(8), comfort=ComfortConfig(), progress=False, policies=toy_policies, track="toy")
    a = load_irl_arrays(tmp_path)
    model, hist = train_logreg_irl(
        a.expert_s, a.expert_s_next, a.baseline_s, a.baseline_s_next,
        IRLConfig(max_epochs=30, batch_size=256, seed=0, hidden=(8,)),
        progress=False, expert_groups=a.expert_episode, baseline_groups=a.baseline_episode,
    )
    res = evaluate_density_ratio_classifier(model, a)
    assert res["all"]["n"] == a.num_expert + a.num_baseline
    assert res["all"]["indices"]["textbook"]["accuracy"] > 0.7
    g = state_cost_gradients(model, a.s)
    assert g["gradients"].shape == (a.s.shape[0], 31)
    assert np.all(np.isfinite(g["gradients"]))
    assert g["paper_comparison"]["num_compared"] == 12


def test_loader_builds_k_frame_pairs_from_the_recorded_frames(tmp_path, toy_policies):
    """One 31-sensor dataset serves every K: the loader's (x, x′) for K = 3 are the hand-stacked
    last three frames of each recorded episode (padded with its first), oldest first."""
    from comfort_irl.data.loader import read_trajectories

    cfg = GenerateConfig(episodes_per_model=2, baseline_noise=0.5, figures=False, seed=5)
    generate_trajectories(tmp_path, cfg, ToyVectorEnv(4), comfort=ComfortConfig(), progress=False, policies=toy_policies, track="toy")
    one, three = load_irl_arrays(tmp_path), load_irl_arrays(tmp_path, frames=3)
    assert three.expert_s.shape == (one.num_expert, 93) and three.frames == 3
    np.testing.assert_array_equal(three.labels, one.labels)
    rows = 0
    for traj in read_trajectories(tmp_path, "expert"):
        obs = traj.observations
        for t in range(traj.num_steps):
            x = np.concatenate([obs[max(0, t - 2)], obs[max(0, t - 1)], obs[t]])
            x_next = np.concatenate([obs[max(0, t - 1)], obs[t], obs[t + 1]])
            np.testing.assert_array_equal(three.expert_s[rows], x)
            np.testing.assert_array_equal(three.expert_s_next[rows], x_next)
            rows += 1
    assert rows == three.num_expert
    # the present frame is the 1-frame state
    np.testing.assert_array_equal(three.baseline_s[:, -31:], one.baseline_s)
