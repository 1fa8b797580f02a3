"""Generation on the built-in simulator (Z course) with the lane-keeping demo controller as
a stand-in expert: reproducible, noise as configured, both datasets loadable."""

from __future__ import annotations

import math

import numpy as np
import pytest

from comfort_irl.data.generate import GenerateConfig, generate_trajectories
from comfort_irl.rollout.comfort import ComfortConfig
from comfort_irl.data.loader import load_irl_arrays, read_trajectories
from comfort_irl.sim import EnvConfig, lane_keeping_steer


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    out = []
    for name in ("a", "b"):
        run = tmp_path_factory.mktemp(name)
        s = generate_trajectories(run, GenerateConfig(episodes_per_model=2, seed=5, figures=False), EnvConfig(),
                                  comfort=ComfortConfig(), progress=False, policies={"lane_keeper": lane_keeping_steer})
        out.append((run, s))
    return out


def test_sim_generation_reproducible(two_runs):
    (ra, sa), (rb, sb) = two_runs
    a, b = load_irl_arrays(ra), load_irl_arrays(rb)
    for f in ("expert_s", "expert_s_next", "baseline_s", "baseline_s_next"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert sa["table"] == sb["table"]
    assert sa["transitions"]["expert"] > 1000  # the 600 m course at 80 km/h is ~1350 steps of 20 ms


def test_sim_noise_and_measures(two_runs):
    run, s = two_runs[0]
    for cls, w in (("expert", 0.01), ("baseline", 0.2)):
        trajs = read_trajectories(run, cls)
        noise = np.concatenate([(t.actions - t.actions_policy).ravel() for t in trajs])
        unclipped = np.concatenate([np.abs(t.actions).ravel() < 1 for t in trajs])
        assert np.all(np.abs(noise[unclipped]) <= w * (1 + 1e-5))
        # tol: statistics: the std of N draws of U(−w, w) has a relative standard error sqrt(0.2/N):
        # 0.86 % for the N = 2724 unclipped steps of two ~1360-step episodes; 0.05 is ~6 of it
        assert np.std(noise[unclipped]) == pytest.approx(w / math.sqrt(3), rel=0.05)
        for t in trajs:
            assert np.all(np.isfinite(t.lat_acc_g)) and np.all(np.isfinite(t.lat_acc_proxy_g))
            assert np.all(np.diff(t.dist_raced) > 0)
        assert s["transitions"][cls] == sum(t.num_steps for t in trajs)
