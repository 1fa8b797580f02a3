"""Steering-noise processes (rollout/noise.py): white equal to the paper's draws, hold piecewise
constant, Ornstein–Uhlenbeck with its correlation and spread, seeded, and through rollout_course."""

import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from comfort_irl.rollout import SteeringNoise, rollout_course, steering_noise
from comfort_irl.rollout.noise import hold_steps

sys.path.insert(0, str(Path(__file__).parent))
from test_comfort import fake_vector  # noqa: E402

DT = 0.02


def _rng(seed):
    """The generator rollout_course draws the noise from (course._rollout)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EED]))


def _series(noise, steps):
    return np.stack([noise() for _ in range(steps)])  # (steps, n, 1)


def _zero_policy(o):
    return np.zeros((o.shape[0], 1))


def _timed(venv):
    venv.cfg = SimpleNamespace(control_dt=DT)  # the control step rollout_course reads off a built env
    return venv


@pytest.mark.parametrize("dist", ["uniform", "gaussian"])
def test_white_is_the_papers_draw_through_rollout_course(dist):
    """rollout_course's default (and process="white") adds, step by step, one (n, 1) draw of the
    law from the seeded generator: the noise the paper profile's datasets were made with."""
    n, steps, w, seed = 3, 30, 0.2, 11
    rng = _rng(seed)
    draw = {"uniform": lambda: rng.uniform(-w, w, size=(n, 1)), "gaussian": lambda: rng.normal(0.0, w, size=(n, 1))}[dist]
    want = np.stack([draw() for _ in range(steps)])
    for kw in ({}, {"noise_process": "white", "noise_time_s": 3.0}):
        trajs = rollout_course(_zero_policy, fake_vector([steps] * n, gain=0.001), num_cars=n, seed=seed,
                               steer_noise=w, noise_distribution=dist, **kw)
        for i, t in enumerate(trajs):
            assert t.num_steps == steps
            np.testing.assert_array_equal(t.actions, np.clip(want[:, i], -1, 1).astype(np.float32))
            assert (t.meta["noise_process"], t.meta["noise_time_s"]) == ("white", None)
    # the process object itself: the same draws as steering_noise's, in order
    rng_a, rng_b = _rng(seed), _rng(seed)
    got = _series(SteeringNoise(rng_a, n, w, dist), steps)
    np.testing.assert_array_equal(got, np.stack([steering_noise(rng_b, (n, 1), w, dist) for _ in range(steps)]))


@pytest.mark.parametrize("time_s", [0.1, 0.25, 0.5, 1.0])
def test_hold_is_piecewise_constant_runs_of_round_T_over_dt(time_s):
    n, w, seed = 4, 0.2, 3
    k = max(1, round(time_s / DT))
    assert hold_steps(time_s, DT) == k
    steps = 3 * k + k // 2  # three whole runs and a cut one
    x = _series(SteeringNoise(_rng(seed), n, w, "uniform", "hold", time_s, DT), steps)[:, :, 0]
    rng = _rng(seed)
    draws = [rng.uniform(-w, w, size=(n, 1))[:, 0] for _ in range(4)]  # one fresh draw per run, in order
    for s in range(steps):
        np.testing.assert_array_equal(x[s], draws[s // k])
    for i in range(n):  # runs of exactly k steps (the last one cut by the episode end), each within ±w
        change = np.flatnonzero(np.diff(x[:, i]) != 0) + 1
        np.testing.assert_array_equal(change, np.arange(k, steps, k))
        assert np.all(np.abs(x[:, i]) <= w)


def test_hold_of_one_control_step_is_white_draw_for_draw():
    """T under 1.5 control steps holds each draw for one step: the white noise."""
    for time_s in (DT, 1.4 * DT, 1e-6):
        got = _series(SteeringNoise(_rng(5), 3, 0.2, "gaussian", "hold", time_s, DT), 40)
        np.testing.assert_array_equal(got, _series(SteeringNoise(_rng(5), 3, 0.2, "gaussian"), 40))


@pytest.mark.parametrize("dist, sigma_of_w", [("gaussian", 1.0), ("uniform", 1 / math.sqrt(3))])
def test_ou_correlation_and_spread(dist, sigma_of_w):
    """Across N independent cars at a fixed step, mean(x²) estimates σ² and Σ x_t x_{t+1} / Σ x_t²
    the lag-1 autocorrelation ρ = exp(−dt/T); the step-0 variance shows the stationary start."""
    n, steps, w, time_s = 20000, 60, 0.2, 0.5
    x = _series(SteeringNoise(_rng(9), n, w, dist, "ou", time_s, DT), steps)[:, :, 0]
    sigma2, rho = (sigma_of_w * w) ** 2, math.exp(-DT / time_s)
    for s in (0, 1, steps - 1):
        # tol: statistics: mean(x²) of N normal draws of variance σ² has standard error σ² sqrt(2/N),
        # 1.0 % of σ² for N = 20000; 4 of it (3 such checks)
        assert np.mean(x[s] ** 2) == pytest.approx(sigma2, rel=4 * math.sqrt(2 / n))
    for s in (0, steps - 2):
        r = np.sum(x[s] * x[s + 1]) / np.sum(x[s] ** 2)
        # tol: statistics: the regression estimate of ρ from N independent pairs has standard error
        # sqrt((1 − ρ²)/N) = 0.0020 for ρ = exp(−0.04), N = 20000; 4 of it (2 such checks)
        assert r == pytest.approx(rho, abs=4 * math.sqrt((1 - rho ** 2) / n))
    assert abs(np.mean(x)) < 4 * math.sqrt(sigma2 / n)  # the step-0 values alone bound it; the rest only narrow it


def test_ou_is_the_exact_recursion_on_the_generator_draws():
    n, w, time_s = 2, 0.1, 0.25
    x = _series(SteeringNoise(_rng(1), n, w, "uniform", "ou", time_s, DT), 5)
    rng, rho, sigma = _rng(1), math.exp(-DT / time_s), w / math.sqrt(3)
    want = [sigma * rng.standard_normal((n, 1))]
    for _ in range(4):
        want.append(rho * want[-1] + math.sqrt(1 - rho ** 2) * sigma * rng.standard_normal((n, 1)))
    np.testing.assert_array_equal(x, np.stack(want))


@pytest.mark.parametrize("process", ["hold", "ou"])
def test_seeded_and_restarted_each_rollout(process):
    """Same seed, same noise; another seed, another; a second rollout starts the process afresh
    (its first step is a fresh hold draw / a stationary OU start), so it repeats the first."""
    venv = _timed(fake_vector([40, 40], gain=0.001))
    run = lambda seed: rollout_course(_zero_policy, venv, num_cars=2, seed=seed, steer_noise=0.2,  # noqa: E731
                                      noise_process=process, noise_time_s=0.1)
    a, b, c = run(4), run(4), run(5)
    for t, u in zip(a, b):
        np.testing.assert_array_equal(t.actions, u.actions)
        assert (t.meta["noise_process"], t.meta["noise_time_s"], t.meta["control_dt_s"]) == (process, 0.1, DT)
    assert not np.array_equal(a[0].actions, c[0].actions)
    want = _series(SteeringNoise(_rng(4), 2, 0.2, "uniform", process, 0.1, DT), 40)
    np.testing.assert_array_equal(a[1].actions, want[:, 1].astype(np.float32))
    np.testing.assert_array_equal(SteeringNoise(_rng(4), 2, 0.0, "uniform", process, 0.1, DT)(), np.zeros((2, 1)))


def test_bad_noise_arguments_say_which_and_what_was_expected():
    venv = fake_vector([5])
    with pytest.raises(ValueError, match=r"noise_process must be 'white', 'hold' or 'ou', got 'pink'"):
        rollout_course(_zero_policy, venv, steer_noise=0.1, noise_process="pink")
    for bad in (0.0, -1.0, math.nan, math.inf, True):
        with pytest.raises(ValueError, match=r"noise_time_s must be a finite number of seconds > 0, got"):
            rollout_course(_zero_policy, venv, steer_noise=0.1, noise_process="hold", noise_time_s=bad)
    with pytest.raises(ValueError, match=r"noise_process 'ou' needs the env's control step \[s\].*got None"):
        rollout_course(_zero_policy, venv, steer_noise=0.1, noise_process="ou")  # a built env without a config
    with pytest.raises(ValueError, match="steer_noise"):
        SteeringNoise(_rng(0), 1, -0.1, "uniform", "hold", 0.5, DT)
    with pytest.raises(ValueError, match="noise_distribution"):
        SteeringNoise(_rng(0), 1, 0.1, "laplace", "ou", 0.5, DT)
