"""DDPG: learns a task with a known optimum, seeded determinism, save/load, checkpoint resume."""

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from comfort_irl.agents.checkpoint import CheckpointError
from comfort_irl.agents.ddpg import DDPGConfig, train_ddpg
from comfort_irl.agents.policy import Policy
from comfort_irl.agents.noise import ExplorationNoise
from comfort_irl.agents.replay import ReplayBuffer
from comfort_irl.agents.toy import PointToTargetVectorEnv, optimal_action, optimal_return
from comfort_irl.config import ConfigError, from_dict
from comfort_irl.io import ArtifactError

sys.path.insert(0, str(Path(__file__).parents[1]))
from float_bounds import mirror_actor_pre_error, tanh_diff_bound  # noqa: E402

GRID = np.linspace(-1.0, 1.0, 81)[:, None].astype(np.float32)

TOY = DDPGConfig(
    obs_normalization="identity", num_envs=8, hidden_sizes=(32, 32), gamma=0.9, tau=0.01, batch_size=128,
    warmup_steps=400, noise="gaussian", noise_sigma=0.3, total_env_steps=16_000, eval_interval=0,
    checkpoint_interval=100_000, buffer_size=50_000, action_scale=1.0, actor_lr=5e-4,
)


def policy_error(policy):
    return float(np.mean(np.abs(policy(GRID)[:, 0] - optimal_action(GRID[:, 0]))))


def greedy_return(policy, starts=np.linspace(-1, 1, 21)):
    x = starts.copy()
    ret = np.zeros_like(x)
    for _ in range(10):
        x = np.clip(x + 0.25 * policy(x[:, None].astype(np.float32))[:, 0], -2, 2)
        ret -= x**2
    return ret.mean()


def weights(policy):
    return {k: v.clone() for k, v in policy.actor.state_dict().items()}


def test_learns_known_optimum_in_seconds():
    policy, hist = train_ddpg(PointToTargetVectorEnv(8), TOY, seed=3, progress=False)
    assert hist.summary["env_steps"] == 16_000 and hist.summary["updates"] > 1500
    assert policy_error(policy) < 0.1
    opt = optimal_return(np.linspace(-1, 1, 21)).mean()  # about -0.47
    assert greedy_return(policy) > opt - 0.05
    # an untrained actor (output ~0) scores far worse: the threshold is meaningful
    zero = greedy_return(lambda o: np.zeros((o.shape[0], 1)))
    assert zero < opt - 1.0


def test_stop_on_pass_with_custom_evaluator_and_callback():
    cfg = dataclasses.replace(TOY, eval_interval=2_000, total_env_steps=40_000)
    events = []

    def evaluator(policy):
        err = policy_error(policy)
        return {"passed": err < 0.15, "error": err}

    policy, hist = train_ddpg(PointToTargetVectorEnv(8), cfg, seed=0, progress=False, evaluator=evaluator,
                              callback=lambda e: events.append(e.kind))
    assert hist.summary["stop_reason"] == "passed"
    assert hist.evals[-1]["passed"] and all(not e["passed"] for e in hist.evals[:-1])
    assert hist.summary["env_steps"] < 40_000
    assert policy_error(policy) < 0.15  # the returned policy is the one that passed
    assert "eval" in events and "episode" in events
    assert policy.meta["metrics"]["passed"] is True


def test_same_seed_identical_weights_other_seed_differs():
    cfg = dataclasses.replace(TOY, total_env_steps=2_000)
    a, ha = train_ddpg(PointToTargetVectorEnv(8), cfg, seed=11, progress=False)
    b, hb = train_ddpg(PointToTargetVectorEnv(8), cfg, seed=11, progress=False)
    c, _ = train_ddpg(PointToTargetVectorEnv(8), cfg, seed=12, progress=False)
    for k, v in weights(a).items():
        assert torch.equal(v, weights(b)[k])
    assert any(not torch.equal(v, weights(c)[k]) for k, v in weights(a).items())
    assert [e["episode_return"] for e in ha.episodes] == [e["episode_return"] for e in hb.episodes]


def test_save_load_same_actions_and_metadata(tmp_path):
    cfg = dataclasses.replace(TOY, total_env_steps=1_000)
    policy, _ = train_ddpg(PointToTargetVectorEnv(8), cfg, seed=1, progress=False)
    policy.save(tmp_path / "p", extra_meta={"metrics": {"max_abs_lat_acc_g": 0.1}})
    loaded = Policy.load(tmp_path / "p")
    np.testing.assert_array_equal(loaded(GRID), policy(GRID))
    assert loaded(GRID[0]).shape == (1,)
    meta = json.loads((tmp_path / "p.json").read_text())
    assert meta["seed"] == 1 and meta["reward"]["source"] == "env"
    assert meta["config"]["gamma"] == 0.9 and meta["normalizer"]["kind"] == "identity"
    assert meta["metrics"]["max_abs_lat_acc_g"] == 0.1
    (tmp_path / "p.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(ArtifactError, match="p.safetensors"):
        Policy.load(tmp_path / "p")


def test_custom_reward_replaces_env_reward_on_raw_batches():
    seen = []

    def reward(obs, next_obs, terminated, success):
        seen.append((obs.shape, next_obs.shape, terminated.dtype))
        return np.ones(obs.shape[0])

    reward.name = "ones"
    cfg = dataclasses.replace(TOY, total_env_steps=400)
    policy, hist = train_ddpg(PointToTargetVectorEnv(8), cfg, reward=reward, seed=0, progress=False)
    assert seen[0] == ((8, 1), (8, 1), np.dtype(bool))
    assert all(e["episode_return"] == 10.0 for e in hist.episodes)  # horizon 10, reward 1
    assert all(e["env_return"] < 0 for e in hist.episodes)
    assert policy.meta["reward"] == {"source": "callable", "name": "ones"}


def _split_run(tmp_path, cfg, stop_after_checkpoints):
    stem = tmp_path / "ckpt"
    count = {"n": 0}

    def killer(event):
        if event.kind == "checkpoint":
            count["n"] += 1
            if count["n"] == stop_after_checkpoints:
                raise KeyboardInterrupt  # a kill right after the checkpoint was written

    with pytest.raises(KeyboardInterrupt):
        train_ddpg(PointToTargetVectorEnv(8), cfg, seed=5, progress=False, checkpoint=stem, callback=killer)
    return train_ddpg(PointToTargetVectorEnv(8), cfg, seed=5, progress=False, checkpoint=stem)


@pytest.mark.parametrize("smooth", [0.0, 0.5])
def test_checkpoint_resume_equals_uninterrupted_run(tmp_path, smooth):
    # smooth_spatial > 0 draws from torch's global RNG: its state must travel in the checkpoint too
    cfg = dataclasses.replace(TOY, total_env_steps=3_200, checkpoint_interval=57, noise="ou", warmup_steps=300,
                              updates_per_step=1.5, smooth_spatial=smooth, smooth_temporal=smooth)
    full, hfull = train_ddpg(PointToTargetVectorEnv(8), cfg, seed=5, progress=False)
    resumed, hres = _split_run(tmp_path, cfg, stop_after_checkpoints=3)
    for k, v in weights(full).items():
        assert torch.equal(v, weights(resumed)[k]), k
    assert hres.summary["updates"] == hfull.summary["updates"]
    assert [e["episode_return"] for e in hres.episodes] == [e["episode_return"] for e in hfull.episodes]
    assert (tmp_path / "ckpt.curves.csv").read_text().startswith("kind,env_steps")


def test_corrupt_or_mismatched_checkpoint_names_file_and_field(tmp_path):
    cfg = dataclasses.replace(TOY, total_env_steps=800, checkpoint_interval=50)
    stem = tmp_path / "ck"
    train_ddpg(PointToTargetVectorEnv(8), cfg, seed=0, progress=False, checkpoint=stem)
    # run length may change on resume
    train_ddpg(PointToTargetVectorEnv(8), dataclasses.replace(cfg, total_env_steps=1_200), seed=0,
               progress=False, checkpoint=stem)
    with pytest.raises(CheckpointError, match=r"ck\.json.*actor_lr"):
        train_ddpg(PointToTargetVectorEnv(8), dataclasses.replace(cfg, actor_lr=1e-2), seed=0, progress=False,
                   checkpoint=stem)
    with pytest.raises(CheckpointError, match=r"ck\.json.*seed"):
        train_ddpg(PointToTargetVectorEnv(8), cfg, seed=1, progress=False, checkpoint=stem)
    with pytest.raises(CheckpointError, match=r"ck\.json.*num_envs"):
        train_ddpg(PointToTargetVectorEnv(4), cfg, seed=0, progress=False, checkpoint=stem)
    data = (tmp_path / "ck.safetensors").read_bytes()
    (tmp_path / "ck.safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=r"ck\.safetensors"):
        train_ddpg(PointToTargetVectorEnv(8), cfg, seed=0, progress=False, checkpoint=stem)
    (tmp_path / "ck.json").write_text("{ truncated")
    with pytest.raises(CheckpointError, match=r"ck\.json"):
        train_ddpg(PointToTargetVectorEnv(8), cfg, seed=0, progress=False, checkpoint=stem)


def test_config_rejects_unknown_keys_and_bad_values():
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict(DDPGConfig, {"learning_rate": 1e-3})
    with pytest.raises(ConfigError, match="tau"):
        from_dict(DDPGConfig, {"tau": 0.0})
    with pytest.raises(ConfigError, match="noise"):
        from_dict(DDPGConfig, {"noise": "brown"})
    assert DDPGConfig().gamma == 0.99
    assert from_dict(DDPGConfig, {"hidden_sizes": [16, 8]}).hidden_sizes == (16, 8)


def test_noise_schedule():
    cfg = DDPGConfig(noise_sigma=0.2, noise_sigma_final=0.05, noise_decay_steps=100)
    assert cfg.noise_scale(0) == 1.0
    assert cfg.noise_scale(50) == pytest.approx(0.125 / 0.2)
    assert cfg.noise_scale(10_000) == pytest.approx(0.25)
    assert DDPGConfig().noise_scale(10_000) == 1.0


def test_replay_buffer_wraps_and_samples_rows():
    buf = ReplayBuffer(5, obs_dim=2, act_dim=1)
    for k in range(3):  # 3 batches of 2 transitions: rows 0..5, capacity 5
        v = np.array([2 * k, 2 * k + 1], dtype=np.float32)
        buf.add(np.stack([v, v], 1), v[:, None], v, np.stack([v, v], 1) + 100, np.zeros(2))
    assert buf.size == 5 and buf.ptr == 1
    assert sorted(buf.data[:, 0].tolist()) == [1, 2, 3, 4, 5]  # row 0 was overwritten by row 5
    s, a, r, s2, d = buf.sample(64, torch.Generator().manual_seed(0))
    assert torch.equal(s[:, 0], a[:, 0]) and torch.equal(r[:, 0], a[:, 0]) and torch.equal(s2[:, 1], s[:, 1] + 100)
    assert set(s[:, 0].tolist()) <= {1, 2, 3, 4, 5}


def test_ou_noise_mean_reverts_and_gaussian_scale():
    rng = np.random.default_rng(0)
    ou = ExplorationNoise("ou", 2000, 1, sigma=0.2, theta=0.15)
    for _ in range(300):
        x = ou.sample(rng)
    # stationary OU std (dt = 1, Euler): sigma / sqrt(1 - (1 - theta)^2)
    # tol: statistics: 2000 independent processes, past their start by 0.85^300: the sample std's
    # relative standard error is 1/sqrt(2·2000) = 1.6 %; 0.08 is 5 of it
    assert x.std() == pytest.approx(0.2 / np.sqrt(1 - 0.85**2), rel=0.08)
    ou.reset(np.arange(2000) < 1000)
    assert np.all(ou.state[:1000] == 0) and np.any(ou.state[1000:] != 0)
    g = ExplorationNoise("gaussian", 20000, 1, sigma=0.3).sample(rng)
    # tol: statistics: 20000 draws, relative standard error of the std 1/sqrt(2·20000) = 0.5 %: 5 of it
    assert g.std() == pytest.approx(0.3, rel=5 / np.sqrt(2 * 20000))


def test_action_scale_bounds_policy_and_survives_save_load(tmp_path):
    cfg = dataclasses.replace(TOY, total_env_steps=3_000, action_scale=0.5)
    actions = []

    class Recording(PointToTargetVectorEnv):
        def step(self, a):
            actions.append(np.asarray(a).copy())
            return super().step(a)

    policy, _ = train_ddpg(Recording(8), cfg, seed=0, progress=False)
    assert np.all(np.abs(np.concatenate(actions)) <= 0.5 + 1e-6)  # exploration is clipped to the bound
    big = np.array([[-1.0], [1.0]], dtype=np.float32)
    assert np.all(np.abs(policy(big)) <= 0.5)
    assert np.abs(policy(big)).max() > 0.3  # it learned to push hard from far away
    policy.save(tmp_path / "p")
    np.testing.assert_array_equal(Policy.load(tmp_path / "p")(big), policy(big))


def test_replay_checkpoint_rows_keep_the_plain_layout():
    """Memory rows carry a learner slot and 1 - done; saved rows are [s | a | r | s' | done]."""
    buf = ReplayBuffer(8, obs_dim=2, act_dim=1)
    obs = np.arange(6, dtype=np.float32).reshape(3, 2)
    buf.add(obs, np.array([[0.5], [-0.5], [0.1]]), np.array([1.0, 2.0, 3.0]), obs + 10, np.array([0.0, 1.0, 0.0]))
    saved = buf.state_arrays()["data"]
    assert saved.shape == (3, buf.width) == (3, 7)
    np.testing.assert_array_equal(saved[1], [2, 3, -0.5, 2, 12, 13, 1])
    other = ReplayBuffer(8, obs_dim=2, act_dim=1)
    other.load_state(saved, buf.ptr, buf.size)
    assert torch.equal(other.data, buf.data)
    s, a, r, s2, d = other.sample(32, torch.Generator().manual_seed(0))
    assert torch.equal(d[:, 0], (s[:, 0] == 2).float()) and torch.equal(s2, s + 10)


def test_replay_add_in_place_and_wrapping_paths_store_the_same_rows():
    rng = np.random.default_rng(0)
    obs, act, rew = rng.standard_normal((4, 2)), rng.uniform(-1, 1, (4, 1)), rng.standard_normal(4)
    nxt, done = rng.standard_normal((4, 2)), np.array([0.0, 1.0, 0.0, 1.0], dtype=np.float32)
    wrapped = ReplayBuffer(3, obs_dim=2, act_dim=1)
    wrapped.add(obs, act, rew, nxt, done)  # more rows than capacity: the last 3 are kept
    direct = ReplayBuffer(3, obs_dim=2, act_dim=1)
    direct.add(obs[1:], act[1:], rew[1:], nxt[1:], done[1:])  # fits: written in place
    assert torch.equal(wrapped.data, direct.data) and wrapped.ptr == direct.ptr == 0


def test_mirror_actor_survives_save_load_and_bad_mirror_is_named(tmp_path):
    from comfort_irl.agents.networks import Actor
    from comfort_irl.rollout import ObsNormalizer
    from comfort_irl.sim.observation import OBS_DIM, mirror_map

    perm, sign = mirror_map()
    torch.manual_seed(0)
    actor = Actor(OBS_DIM, 1, (8,), final_init=1.0, mirror=(perm, sign, (-1.0,)))
    policy = Policy(actor, ObsNormalizer.torcs(), {"seed": 0})
    policy.save(tmp_path / "m")
    loaded = Policy.load(tmp_path / "m")
    obs = np.random.default_rng(0).normal(50.0, 30.0, (16, OBS_DIM)).astype(np.float32)
    np.testing.assert_array_equal(loaded(obs), policy(obs))
    # the normaliser commutes with the mirror bit for bit (zero offsets where the sign flips,
    # equal scales on swapped sensors), so the raw-observation policy is odd too, up to the
    # rounding of the forwards: μ(s) = tanh ½(f(s) − f(Ms)) and μ(Ms) = tanh ½(f(Ms) − f(s)) come
    # from two calls whose float32 f(s), f(Ms) may round differently (BLAS blocking, SIMD width,
    # alignment: off by 2.6e-6 on an AVX-512 EPYC)
    mirrored = obs[:, list(perm)] * np.asarray(sign, dtype=np.float32)
    x = loaded.normalizer(obs)
    np.testing.assert_array_equal(loaded.normalizer(mirrored), x[:, list(perm)] * np.asarray(sign, dtype=np.float32))
    with torch.no_grad():
        pre = loaded.actor.pre(torch.from_numpy(x)).numpy().astype(np.float64)
    # tol: tests/float_bounds.py: μ(Ms) + μ(s) = tanh p^(Ms) − tanh(−p^(s)), both arguments within
    # e_p of −p (e_p: two float32 forwards, fan-in 31 and 8, bounded from the weights and inputs),
    # so <= 2 e_p sech²(near p) + 4 ulps of each tanh
    bound = tanh_diff_bound(-pre, -pre, 2 * mirror_actor_pre_error(loaded.actor, x))
    err = np.abs(loaded(mirrored).astype(np.float64) + loaded(obs))
    assert np.all(err <= bound), (err.max(), bound[err > bound])
    # the bound still catches a mirror that is not one (track sensors not swapped): far off
    wrong = obs * np.asarray(sign, dtype=np.float32)
    assert np.sum(np.abs(loaded(wrong).astype(np.float64) + loaded(obs)) > bound) >= 8
    meta = json.loads((tmp_path / "m.json").read_text())
    assert meta["architecture"]["mirror"]["obs_perm"] == list(perm)
    meta["architecture"]["mirror"]["obs_perm"][0] = 1  # no longer a permutation
    (tmp_path / "m.json").write_text(json.dumps(meta))
    with pytest.raises(ArtifactError, match="m.json.*obs_perm"):
        Policy.load(tmp_path / "m")


def test_mirror_actor_rejects_asymmetric_range_finders():
    from comfort_irl.sim.env import EnvConfig
    from comfort_irl.sim.observation import SCR_DEFAULT_TRACK_ANGLES_DEG

    angles = (-80.0, *SCR_DEFAULT_TRACK_ANGLES_DEG[1:])
    cfg = dataclasses.replace(DDPGConfig(), mirror_actor=True, total_env_steps=10)
    with pytest.raises(ConfigError, match="mirror_actor.*track_angles_deg.*-80"):
        train_ddpg(EnvConfig(track_angles_deg=angles), cfg, progress=False)


def test_divergence_stops_training_instead_of_stepping_with_nan():
    """A reward that blows the critic up to NaN ends the run with stop_reason "diverged"; the env
    never receives a NaN action."""
    cfg = dataclasses.replace(TOY, total_env_steps=4_000)
    env = PointToTargetVectorEnv(8)
    real_step = env.step
    seen = []

    def step(action):
        seen.append(bool(np.all(np.isfinite(action))))
        return real_step(action)

    env.step = step
    nan_reward = lambda s, s2, term, succ: np.full(len(s), np.nan)  # noqa: E731
    _, hist = train_ddpg(env, cfg, reward=nan_reward, seed=0, progress=False)
    assert hist.summary["stop_reason"] == "diverged"
    assert hist.summary["env_steps"] < 4_000 and all(seen)
