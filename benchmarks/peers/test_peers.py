"""Tests of the peers' environment: run with ``make test-peers`` (inside benchmarks/peers/.venv).

They check, as a user of imitation 1.0.1 would meet it: this project's env under gymnasium 0.29
(reset, step, spaces, seeding), the expert dataset read from its HDF5 file, each peer trained
for a few hundred env steps on the project's env, and the exported networks giving what the
peers' own modules give.
"""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import peer_env  # noqa: E402
import peer_models  # noqa: E402
import train as peer_train  # noqa: E402

from comfort_irl.sim.env import EnvConfig, ZCourseEnv, ZCourseVectorEnv  # noqa: E402


def test_gymnasium_is_imitations_pin():
    import imitation
    import stable_baselines3

    assert gym.__version__ == "0.29.1" and imitation.__version__ == "1.0.1" and stable_baselines3.__version__ == "2.2.1"


def test_single_env_under_gymnasium_029():
    env = gym.make(peer_env.ENV_ID)
    assert env.observation_space.shape == (31,) and env.action_space.shape == (1,)
    assert env.spec.max_episode_steps == EnvConfig().max_episode_steps
    obs, info = env.reset(seed=3)
    assert obs.shape == (31,) and obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert info["distRaced"] == 0.0
    # flying start on the axis, aligned, at 80 km/h (index 3 = speedX, 25 = trackPos, 0 = angle),
    # without start noise (EnvConfig's default): float32 of (80/3.6)·3.6 is 80 exactly, 0/6 and 0 − 0 are 0
    assert obs[3] == 80.0 and obs[25] == 0.0 and obs[0] == 0.0
    obs1, r, term, trunc, info = env.step(np.array([0.0], dtype=np.float32))
    # 80 km/h for one 20 ms step is 0.444 m.
    # tol: physics: within one step the speed can change at most at the tyres' grip (μ = 1.6,
    # with the downforce < 2 g): ½·2 g·dt² = 3.9 mm of 0.444 m
    assert info["distRaced"] == pytest.approx(80 / 3.6 * 0.02, rel=0.5 * 2 * 9.80665 * 0.02**2 / (80 / 3.6 * 0.02))
    assert isinstance(r, float) and term is False and trunc is False
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan], dtype=np.float32))
    from gymnasium.utils.env_checker import check_env

    check_env(ZCourseEnv(), skip_render_check=True)


def test_seeding_is_deterministic_under_gymnasium_029():
    def run(seed):
        env = gym.make(peer_env.ENV_ID, start_offset_noise_m=0.5)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for k in range(50):
            out.append(env.step(np.array([0.02 * np.sin(k / 5)], dtype=np.float32))[0])
        return np.stack(out)

    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_vector_env_says_it_needs_gymnasium_1():
    with pytest.raises(RuntimeError, match="gymnasium >= 1.0"):
        ZCourseVectorEnv(num_envs=2)


def test_peer_view_scales_actions_and_normalises(tmp_path):
    raw = gym.make(peer_env.ENV_ID)
    view = peer_env.PeerView(gym.make(peer_env.ENV_ID), action_scale=0.1)
    o_raw, _ = raw.reset(seed=1)
    o_view, _ = view.reset(seed=1)
    norm = peer_env.ObsNormalizer.torcs()
    assert np.allclose(o_view, norm(o_raw))
    for _ in range(20):  # view action 0.5 = raw steering 0.05
        o_raw = raw.step(np.array([0.05], dtype=np.float32))[0]
        o_view = view.step(np.array([0.5], dtype=np.float32))[0]
    assert np.allclose(o_view, norm(o_raw)) and o_raw[25] != 0.0


def test_peer_view_of_a_two_frame_state():
    """On a K-frame run the view's observation is the env's K-frame state through the K-frame map."""
    cfg = EnvConfig(frames=2, frame_encoding="delta")
    raw = gym.make(peer_env.ENV_ID, cfg=cfg)
    view = peer_env.make_env(cfg, action_scale=0.1)
    norm = peer_env.ObsNormalizer.torcs(frames=2, encoding="delta")
    o_raw, _ = raw.reset(seed=1)
    o_view, _ = view.reset(seed=1)
    assert view.observation_space.shape == (62,) and o_view.shape == (62,)
    for _ in range(10):
        o_raw = raw.step(np.array([0.05], dtype=np.float32))[0]
        o_view = view.step(np.array([0.5], dtype=np.float32))[0]
    assert np.allclose(o_view, norm(o_raw)) and np.any(o_raw[:31] != 0.0)


def _tiny_run(tmp_path: Path, env: dict | None = None) -> Path:
    """A run directory with a two-episode expert dataset written by this project's Minari writer
    layout (episode_N groups) of 31-sensor frames, steering a slow sine of amplitude 0.02; its
    config's ``env`` section is ``env`` (the frames setting the peers must read)."""
    import h5py
    import json

    run = tmp_path / "run"
    d = run / "datasets" / "comfort-irl" / "zcourse" / "expert-v0" / "data"
    d.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"env": {"max_episode_steps": 300, **(env or {})}}))
    env = gym.make(peer_env.ENV_ID, max_episode_steps=300)
    with h5py.File(d / "main_data.hdf5", "w") as f:
        for e in range(2):
            obs, _ = env.reset(seed=e)
            os_, acts, terms = [obs], [], []
            for k in range(120):
                a = np.array([0.02 * np.sin(k / 10 + e)], dtype=np.float32)
                obs, _, t, tr, _ = env.step(a)
                os_.append(obs), acts.append(a), terms.append(t)
            g = f.create_group(f"episode_{e}")
            g["observations"] = np.stack(os_)
            g["actions"] = np.stack(acts)
            g["terminations"] = np.array(terms)
            g["truncations"] = np.zeros(len(terms), bool)
    return run


def test_expert_trajectories_read_from_hdf5(tmp_path):
    run = _tiny_run(tmp_path)
    trajs = peer_env.expert_trajectories(run, action_scale=0.1)
    assert len(trajs) == 2 and trajs[0].obs.shape == (121, 31) and trajs[0].acts.shape == (120, 1)
    import h5py

    with h5py.File(run / "datasets/comfort-irl/zcourse/expert-v0/data/main_data.hdf5") as f:
        raw_a = f["episode_0/actions"][:]
        raw_o = f["episode_0/observations"][:]
    assert np.allclose(trajs[0].acts, raw_a / 0.1)
    assert np.allclose(trajs[0].obs, peer_env.ObsNormalizer.torcs()(raw_o))
    with pytest.raises(ValueError, match="exceeds the peers' action bound"):
        peer_env.expert_trajectories(run, action_scale=0.001)


def test_expert_trajectories_of_a_two_frame_run(tmp_path):
    """The same 31-sensor dataset read for a 2-frame delta run: row t is (frame t − frame t−1,
    frame t), frame 0 repeated before the start, through the 2-frame map."""
    run = _tiny_run(tmp_path, {"frames": 2, "frame_encoding": "delta"})
    trajs = peer_env.expert_trajectories(run, action_scale=0.1)
    import h5py

    with h5py.File(run / "datasets/comfort-irl/zcourse/expert-v0/data/main_data.hdf5") as f:
        raw_o = f["episode_0/observations"][:].astype(np.float32)
    by_hand = np.concatenate([raw_o - np.concatenate([raw_o[:1], raw_o[:-1]]), raw_o], axis=1)
    assert trajs[0].obs.shape == (121, 62) and np.all(by_hand[0, :31] == 0)
    assert np.allclose(trajs[0].obs, peer_env.ObsNormalizer.torcs(frames=2, encoding="delta")(by_hand))


@pytest.mark.parametrize("method", peer_train.METHODS)
def test_each_peer_trains_a_few_hundred_steps_and_exports(tmp_path, method):
    run = _tiny_run(tmp_path)
    out = tmp_path / "models"
    # two envs, PPO's n_steps lowered so one round is 2 x 128 = 256 env steps
    orig = dict(peer_train.PPO_SETTINGS.get(method, {}))
    if method != "bc":
        peer_train.PPO_SETTINGS[method] = {**orig, "n_steps": 128, "batch_size": 64}
        peer_train.TRAINER_SETTINGS[method] = {**peer_train.TRAINER_SETTINGS[method], "demo_batch_size": 64}
    try:
        rec = peer_train.train(method, run, seed=5, out=out, env_steps=256, n_envs=2)
    finally:
        if method != "bc":
            peer_train.PPO_SETTINGS[method] = orig
    assert rec["env_steps"] == (0 if method == "bc" else 256)
    assert rec["wall_s"] > 0 and (rec["reward_wall_s"] is None) == (method == "bc")
    pol = peer_models.PeerModel(out / f"{method}_seed005_policy")
    obs = np.stack(peer_env.expert_trajectories(run)[0].obs[:50])  # normalised; the model wants raw
    raw = obs * peer_env.ObsNormalizer.torcs().scale + peer_env.ObsNormalizer.torcs().offset
    a = pol.policy(raw)
    assert a.shape == (50, 1) and np.all(np.abs(a) <= 0.1 + 1e-9)


def test_exported_networks_match_the_peers_modules(tmp_path):
    """The plain-torch forward passes equal SB3's deterministic predict and imitation's reward nets."""
    from imitation.rewards.reward_nets import BasicRewardNet, BasicShapedRewardNet
    from imitation.util.networks import RunningNorm
    from stable_baselines3 import PPO

    torch.manual_seed(0)
    venv_env = peer_env.make_env(EnvConfig())
    space_o, space_a = venv_env.observation_space, venv_env.action_space
    ppo = PPO("MlpPolicy", venv_env, seed=0, n_steps=64, batch_size=32)
    with torch.no_grad():
        for p in ppo.policy.parameters():
            p.add_(0.3 * torch.randn_like(p))
    rng = np.random.default_rng(0)
    raw = rng.normal(0, 1, (64, 31)) * peer_env.ObsNormalizer.torcs().scale + peer_env.ObsNormalizer.torcs().offset
    raw_next = raw + rng.normal(0, 0.1, raw.shape) * peer_env.ObsNormalizer.torcs().scale
    done = rng.random(64) < 0.3
    x, xn = peer_env.ObsNormalizer.torcs()(raw), peer_env.ObsNormalizer.torcs()(raw_next)
    peer_train.export_policy(ppo.policy, tmp_path / "pol", {"action_scale": 0.1}, EnvConfig())
    want = ppo.predict(x, deterministic=True)[0]
    # tol: empirical, not derived (this runs only in the peers' pinned environment): the same
    # float32 tanh MLP through SB3's modules (addmm; the float64 normaliser rounded to float32) and
    # through the exported layers (x @ W.T + b; the normaliser in float32: inputs a few ulps
    # apart); no worst-case bound (float_bounds.mlp_forward_error plus the inputs' error) is
    # written for it yet; 1e-6 (and np.allclose's rtol 1e-5) of actions <= 0.1
    assert np.allclose(peer_models.PeerModel(tmp_path / "pol").policy(raw), np.clip(want, -1, 1) * 0.1, atol=1e-6)

    for method, cls in (("airl", BasicShapedRewardNet), ("gail", BasicRewardNet)):
        net = cls(space_o, space_a, normalize_input_layer=RunningNorm, use_action=False)
        net.train()
        with torch.no_grad():
            for _ in range(3):  # non-trivial running statistics
                net(torch.as_tensor(x), torch.zeros(64, 1), torch.as_tensor(xn), torch.as_tensor(done, dtype=torch.float32))
            for p in net.parameters():
                p.add_(0.3 * torch.randn_like(p))
        net.eval()
        peer_train.export_reward(net, tmp_path / method, method, {"action_scale": 0.1}, EnvConfig())
        with torch.no_grad():
            out = net(torch.as_tensor(x), torch.zeros(64, 1), torch.as_tensor(xn), torch.as_tensor(done, dtype=torch.float32))
            if method == "gail":
                out = -torch.nn.functional.logsigmoid(-out)
        got = peer_models.PeerModel(tmp_path / method).reward(raw, raw_next, done)
        # tol: empirical, not derived, as the policy above: imitation's modules and the exported
        # layers, float32 inputs a few ulps apart, the running-norm and the potential's γ(1 − done)
        assert np.allclose(got, out.numpy(), atol=1e-5), method

