"""The reward wrappers give exactly ``transition_reward`` on the env's own transitions."""

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.spaces import Box
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from comfort_irl.rollout import ObsNormalizer
from comfort_irl.irl import RewardModel, ShapedRewardVectorWrapper, ShapedRewardWrapper, TerminalPricing, mlp
from comfort_irl.sim import ENV_ID, ZCourseVectorEnv  # importing comfort_irl.sim registers ENV_ID

sys.path.insert(0, str(Path(__file__).parents[1]))
from float_bounds import U32, gamma, net_forward_error  # noqa: E402

D = 3


class WalkEnv(gym.Env):
    """x += action; leaving |x| ≤ 1.2 is a failure, reaching step ``horizon`` a success,
    step ``truncate_at`` a truncation. Logs its true (s, s′, terminated, success)."""

    metadata = {"render_modes": []}

    def __init__(self, horizon=7, truncate_at=5):
        self.observation_space = Box(-np.inf, np.inf, (D,), np.float32)
        self.action_space = Box(-1.0, 1.0, (1,), np.float32)
        self.horizon, self.truncate_at = horizon, truncate_at
        self.log = []
        self.episodes = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episodes += 1
        self.t = 0
        self.s = np.array([0.0, 0.0, self.np_random.normal()], np.float32)
        return self.s.copy(), {"is_success": False}

    def step(self, action):
        s = self.s
        self.t += 1
        s1 = np.array([s[0] + action[0], 0.1 * self.t, self.np_random.normal()], np.float32)
        off = abs(s1[0]) > 1.2
        success = (not off) and self.t >= self.horizon
        terminated = bool(off or success)
        # truncate only some episodes so that all three ends occur
        truncated = (not terminated) and self.t == self.truncate_at and self.episodes % 2 == 0
        self.log.append((s.copy(), s1.copy(), terminated, success))
        self.s = s1
        return s1.copy(), float(-abs(s1[0])), terminated, truncated, {"is_success": success}


def model():
    torch.manual_seed(0)
    arch = {"in_dim": D, "hidden": [4], "dropout_in": 0.2, "dropout_hidden": 0.5, "activation": "selu"}
    nets = [mlp(D, hidden=(4,)) for _ in range(3)]
    return RewardModel(*nets, gamma=0.9, normalizer=ObsNormalizer.identity(D), architecture=arch,
                       terminal=TerminalPricing("absorbing", -2.0, 0.5))


def expected(m, entry):
    s, s1, term, succ = entry
    return m.transition_reward(s[None], s1[None], np.array([term]), np.array([succ]))[0]


def shaped_error(m, s, s1):
    """Bound on |r^ − r| of ``m.shaped_reward(s, s1)`` (rows) computed any float32 way
    (tests/float_bounds.py): the forwards of q̃(s), Ṽ(s), Ṽ(s′) (SELU MLPs; the identity
    normaliser is exact) and eq. 24's three roundings, −(q + γ32 V′ − V)."""
    x, x1 = (m.normalizer(np.atleast_2d(a)) for a in (s, s1))
    (q, eq), (v, ev), (v1, ev1) = (net_forward_error(n, a) for n, a in
                                   ((m.state_cost_net, x), (m.state_value_net, x), (m.state_value_net, x1)))
    g = float(np.float32(m.gamma))
    fwd = eq + g * ev1 + ev
    return (fwd + gamma(3) * (np.abs(q) + g * np.abs(v1) + np.abs(v) + fwd))[:, 0]


def tail_error(shaped, tail):
    """Bound on |fl32(shaped + fl32(tail)) − (shaped + tail)| (the float32 sum of
    ``transition_reward`` against a float64 one): the tail's rounding and the sum's, plus 1e-14
    for a tail γ/(1−γ)·c the test writes as the decimal (0.9/0.1 = 9 + 1.8e-15)."""
    return gamma(2) * (np.abs(shaped) + np.abs(tail)) + 1e-14


def test_single_env_wrapper():
    m = model()
    env = WalkEnv()
    wrapped = ShapedRewardWrapper(env, m)
    wrapped.reset(seed=0)
    rng = np.random.default_rng(0)
    ends = set()
    for _ in range(80):
        obs, r, term, trunc, info = wrapped.step(rng.uniform(-0.6, 0.6, 1).astype(np.float32))
        s, s1, t, succ = env.log[-1]
        assert isinstance(r, float)
        assert r == float(expected(m, env.log[-1]))  # the same call on the same rows: the same bits
        tail = 0 if not t else (9 * 0.5 if succ else 9 * -2.0)
        shaped = float(m.shaped_reward(s, s1))  # the same rows as the wrapper's (batch of 1): the same bits
        assert r == pytest.approx(shaped + tail, abs=tail_error(shaped, tail))  # tol: tail_error
        assert info["env_reward"] == pytest.approx(-abs(s1[0]))
        if term or trunc:
            ends.add("success" if succ else "failure" if term else "truncated")
            wrapped.reset()
    assert ends == {"success", "failure", "truncated"}


def test_wrapper_checks_observation_dimension():
    with pytest.raises(ValueError, match="reward model's 3 features"):
        ShapedRewardWrapper(gym.make("CartPole-v1"), model())


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP])
def test_vector_wrapper(mode):
    m = model()
    vec = SyncVectorEnv([WalkEnv for _ in range(3)], autoreset_mode=mode)
    wrapped = ShapedRewardVectorWrapper(vec, m)
    wrapped.reset(seed=1)
    rng = np.random.default_rng(1)
    n_ends = 0
    for _ in range(60):
        lens = [len(e.log) for e in vec.envs]
        obs, r, term, trunc, info = wrapped.step(rng.uniform(-0.6, 0.6, (3, 1)).astype(np.float32))
        assert r.dtype == np.float32 and r.shape == (3,)
        for i, e in enumerate(vec.envs):
            if len(e.log) > lens[i]:
                # tol: a batch of 3 against one row: other GEMM shapes, other roundings, each within
                # shaped_error of the exact reward; the tails' float32 sums one rounding each
                want = float(expected(m, e.log[-1]))
                bound = 2 * shaped_error(m, e.log[-1][0], e.log[-1][1])[0] + gamma(1) * (abs(float(r[i])) + abs(want))
                assert r[i] == pytest.approx(want, abs=bound)  # tol: above
                assert info["env_reward"][i] == pytest.approx(-abs(e.log[-1][1][0]))
            else:  # NEXT_STEP reset step: no transition happened
                assert mode == AutoresetMode.NEXT_STEP and r[i] == 0.0
        n_ends += int((term | trunc).sum())
    assert n_ends >= 10


def test_vector_wrapper_rejects_disabled_autoreset():
    vec = SyncVectorEnv([WalkEnv], autoreset_mode=AutoresetMode.DISABLED)
    with pytest.raises(ValueError, match="autoreset mode"):
        ShapedRewardVectorWrapper(vec, model())


def project_model(dim):
    torch.manual_seed(0)
    arch = {"in_dim": dim, "hidden": [24, 12, 6], "dropout_in": 0.2, "dropout_hidden": 0.5, "activation": "selu"}
    return RewardModel(*[mlp(dim) for _ in range(3)], gamma=0.99, normalizer=ObsNormalizer.torcs(),
                       architecture=arch, terminal=TerminalPricing("absorbing", -1.0, 0.1))


def test_project_env():
    env = gym.make(ENV_ID)
    dim = env.observation_space.shape[-1]
    m = project_model(dim)
    wrapped = ShapedRewardWrapper(env, m)
    obs, _ = wrapped.reset(seed=0)
    for _ in range(20):
        prev = obs
        obs, r, term, trunc, info = wrapped.step(np.zeros(env.action_space.shape, np.float32))
        succ = bool(info.get("success", False))
        assert r == float(m.transition_reward(prev[None], obs[None], [term], [succ])[0])  # the wrapper's call: same bits
        assert "env_reward" in info
        if term or trunc:
            break


def test_project_vector_env():
    """Steer hard left so cars leave the track: the failure step is priced from final_obs."""
    vec = ZCourseVectorEnv(num_envs=3, max_episode_steps=400)
    m = project_model(vec.single_observation_space.shape[-1])
    wrapped = ShapedRewardVectorWrapper(vec, m)
    obs, _ = wrapped.reset(seed=0)
    fail_tail = m.terminal_tails()[0]
    n_fail = 0
    for _ in range(400):
        prev = obs.copy()
        obs, r, term, trunc, info = wrapped.step(np.ones((3, 1), np.float32))
        s_next = obs.copy()
        for i in np.flatnonzero(term | trunc):
            s_next[i] = info["final_obs"][i]
        succ = np.asarray(info.get("success", np.zeros(3, bool)), bool)
        shaped = m.shaped_reward(prev, s_next)  # the wrapper's rows, batch and all: the same bits
        tails = np.where(term & ~succ, fail_tail, 0.0) + np.where(term & succ, m.terminal_tails()[1], 0.0)
        # tol: transition_reward adds the tails in float32, this in float64: tail_error
        assert np.all(np.abs(r - (shaped + tails)) <= tail_error(shaped, tails)), (r, shaped + tails)
        assert np.array_equal(info["env_reward"].shape, (3,))
        n_fail += int((term & ~succ).sum())
        if n_fail:
            break
    assert n_fail >= 1
