"""SCRClientEnv against our SCR server on loopback: the built-in env's trajectory, to the
protocol's printed precision; restarts between episodes; the vector env; clear errors."""

from __future__ import annotations

import socket
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from comfort_irl.scr.client_env import (
    SCRClientEnv, SCRConnectionError, is_scr_uri, make_scr_env, make_scr_vector_env, parse_simulator_uri,
)
from comfort_irl.scr.server import SCRServer, ServerConfig
from comfort_irl.sim import EnvConfig, lane_keeping_steer, make_env, make_vector_env
from comfort_irl.sim.observation import OBS_DIM

sys.path.insert(0, str(Path(__file__).parents[1]))
from float_bounds import U64, gamma  # noqa: E402
from frame_states import drive, expected_state  # noqa: E402

CFG = EnvConfig(start_offset_noise_m=0.5, start_yaw_noise_rad=0.01)
SEED = 7


def printed_tol(x: np.ndarray) -> np.ndarray:
    """One unit in the 6th significant digit of x (what "%g" keeps), at least 1e-6."""
    ax = np.abs(np.asarray(x, dtype=np.float64))
    mag = np.floor(np.log10(np.maximum(ax, 1e-30)))
    return np.maximum(10.0 ** (mag - 5), 1e-6)


@pytest.fixture(scope="module")
def server():
    srv = SCRServer(ServerConfig(port=0, num_cars=2, reply_timeout_s=5.0, client_timeout_s=60.0, seed=SEED),
                    env_config=CFG).start()
    yield srv
    srv.close()


def uri(srv, i=0):
    return f"scr://127.0.0.1:{srv.ports[i]}"


def builtin_run(seed, reset_seed=True, env=None):
    env = env or make_env(CFG)
    obs, _ = env.reset(seed=seed if reset_seed else None)
    out = {"obs": [obs], "act": [], "rew": [], "info": []}
    k = 0
    while True:
        a = np.array([lane_keeping_steer(obs) + 0.05 * np.sin(0.05 * k)], dtype=np.float32)
        obs, r, te, tr, info = env.step(a)
        out["obs"].append(obs), out["act"].append(a), out["rew"].append(r), out["info"].append(info)
        k += 1
        if te or tr:
            out["end"] = (te, tr)
            return env, out


def replay(env, actions, seed=None):
    obs, _ = env.reset(seed=seed)
    out = {"obs": [obs], "rew": [], "info": []}
    for a in actions:
        obs, r, te, tr, info = env.step(a)
        out["obs"].append(obs), out["rew"].append(r), out["info"].append(info)
        if te or tr:
            out["end"] = (te, tr)
            break
    return out


def assert_same_trajectory(ref, got):
    assert len(got["obs"]) == len(ref["obs"]) and got["end"] == ref["end"]
    o_ref, o_got = np.array(ref["obs"], np.float64), np.array(got["obs"], np.float64)
    err = np.abs(o_got - o_ref) / printed_tol(o_ref)
    # observations: the built-in values printed with 6 digits, plus what those last digits
    # feed back through the speed controller over a whole course (measured: < 100 units)
    assert err.max() < 150, f"obs differ by {err.max():.0f} printed units at {np.unravel_index(err.argmax(), err.shape)}"
    assert np.median(err) <= 1.0
    # tol: empirical, not derived: the client computes the reward from the printed observations
    # (the kai terms' slopes reach 13 per rad of angle or trackPos, 0.2 per km/h/s of Yac = a
    # speedY difference over 20 ms), and their last digits feed back through the controller;
    # seen: <= 4e-6 over a whole course
    np.testing.assert_allclose(got["rew"], ref["rew"], rtol=0, atol=1e-4)
    # tol: distRaced <= 999 m travels with 6 significant digits: half a unit of 1e-3 from the
    # printing, the rest for the feedback (5.2e-4 seen)
    np.testing.assert_allclose([i["distRaced"] for i in got["info"]], [i["distRaced"] for i in ref["info"]], rtol=0, atol=1e-3)
    # tol: the proxy is a difference of two printed speedY (6 significant digits: a unit <= 1e-5
    # km/h below 10 km/h) over KMH·dt·g = 0.71, so 1.4e-5 g from the printing, the rest for the
    # feedback (7.6e-7 seen): 1e-4, as the course rollout below holds it (1e-3 before)
    np.testing.assert_allclose([i["lat_acc_proxy_g"] for i in got["info"]], [i["lat_acc_proxy_g"] for i in ref["info"]],
                               rtol=0, atol=1e-4)  # tol: above
    t_ref = np.array([i["time"] for i in ref["info"]])
    # tol: the server's clock is k control steps of 0.02 s, which %g prints exactly (<= 5 digits
    # below 1000 s) and the client parses to the nearest float; the built-in env adds k times
    # n_sub·dt in float64: gamma(2k) of the time, and the parse's rounding one more
    np.testing.assert_allclose([i["time"] for i in got["info"]], t_ref, rtol=0, atol=gamma(2 * t_ref.size + 1, U64) * t_ref.max())
    # the physical a_y is estimated from the track's heading (SCR sends no yaw rate)
    lat_ref = np.array([i["lat_acc_g"] for i in ref["info"]])
    lat_got = np.array([i["lat_acc_g"] for i in got["info"]])
    assert np.abs(lat_got - lat_ref).max() < 0.02 and np.median(np.abs(lat_got - lat_ref)) < 0.002
    assert [i["success"] for i in got["info"]] == [i["success"] for i in ref["info"]]


def test_uri_parsing():
    assert parse_simulator_uri("scr://127.0.0.1:3001") == ("127.0.0.1", 3001)
    assert parse_simulator_uri("scr://torcs.lab") == ("torcs.lab", 3001)
    assert parse_simulator_uri("scr://[::1]:3005") == ("::1", 3005)
    assert is_scr_uri("scr://h:1") and not is_scr_uri("builtin") and not is_scr_uri(None)
    for bad in ("builtin", "udp://h:1", "scr://", "scr://h:x", "scr://h:70000", "scr://::1:3001"):
        with pytest.raises(ValueError, match="scr://"):
            parse_simulator_uri(bad)


def test_no_server_is_a_clear_error():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nobody listens there now
    env = SCRClientEnv("127.0.0.1", port, CFG, connect_timeout_s=0.5)
    t0 = time.monotonic()
    with pytest.raises(SCRConnectionError, match=f"127.0.0.1:{port}"):
        env.reset()
    assert time.monotonic() - t0 < 3.0
    env.close()


def test_same_trajectory_as_the_builtin_env(server):
    builtin, ref = builtin_run(SEED)
    assert ref["end"] == (True, False) and ref["info"][-1]["success"]  # a whole course
    env = make_scr_env(uri(server, 0), CFG)
    try:
        got = replay(env, ref["act"], seed=SEED)
        assert_same_trajectory(ref, got)
        # second episode: restart over the protocol; the server's car continues its
        # generator as the built-in env does on reset() without a seed
        _, ref2 = builtin_run(None, reset_seed=False, env=builtin)
        got2 = replay(env, ref2["act"])
        assert not np.allclose(ref2["obs"][0], ref["obs"][0])  # start noise: another start
        assert_same_trajectory(ref2, got2)
    finally:
        env.close()
        builtin.close()


def start_server(cfg, num_cars=1, **kw) -> SCRServer:
    """A server on consecutive free ports (car i on base + i, as scr_server numbers them)."""
    rng = np.random.default_rng()
    for _ in range(50):
        base = int(rng.integers(20000, 60000))
        try:
            return SCRServer(ServerConfig(port=base, num_cars=num_cars, reply_timeout_s=5.0, client_timeout_s=60.0,
                                          seed=SEED, **kw), env_config=cfg).start()
        except OSError:
            continue
    raise RuntimeError("no free consecutive UDP ports found")


def test_check_env():
    cfg = EnvConfig()  # no start noise: check_env wants equal resets for equal seeds
    srv = start_server(cfg)
    env = SCRClientEnv("127.0.0.1", srv.ports[0], cfg)
    try:
        from gymnasium.utils.env_checker import check_env

        check_env(env, skip_render_check=True)
    finally:
        env.close()
        srv.close()


def test_vector_env_matches_the_builtin_vector_env():
    short = EnvConfig(**{**CFG.__dict__, "max_episode_steps": 30})
    srv = start_server(short, num_cars=2)
    ref = make_vector_env(short, num_envs=2)
    got = make_scr_vector_env(f"scr://127.0.0.1:{srv.ports[0]}", short, num_envs=2)
    try:
        from gymnasium.vector import AutoresetMode

        assert got.metadata["autoreset_mode"] == ref.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
        assert got.single_observation_space == ref.single_observation_space
        assert got.single_action_space == ref.single_action_space
        o_ref, _ = ref.reset(seed=SEED)  # car i seeded SEED + i, as the server's car i
        o_got, _ = got.reset(seed=SEED)
        for k in range(40):
            err = np.abs(np.asarray(o_got, np.float64) - o_ref) / printed_tol(o_ref)
            assert err.max() < 150, f"step {k}: {err.max():.0f} printed units"
            a = lane_keeping_steer(o_ref).reshape(2, 1).astype(np.float32)
            o_ref, _, te_r, tr_r, info_r = ref.step(a)
            o_got, _, te, tr, info = got.step(a)
            assert (te == te_r).all() and (tr == tr_r).all()
            if k == 29:  # the time limit: SAME_STEP autoreset, the next episodes already begun
                assert tr.all()
                for key in ("final_obs", "final_info"):
                    assert key in info and key in info_r
                # tol: empirical, as the observations above: 6 significant digits (rtol 1e-4 is 10 to
                # 100 units of the 6th), their feedback over 30 steps, atol for values near 0
                np.testing.assert_allclose(np.stack(info["final_obs"]), np.stack(info_r["final_obs"]), rtol=1e-4, atol=1e-3)
                assert {"distRaced", "lat_acc_g", "lat_acc_proxy_g", "success"} <= set(info["final_info"])
            else:
                assert not tr.any()
    finally:
        got.close()
        ref.close()
        srv.close()


def test_course_rollout_on_scr_matches_the_builtin_one():
    """The pipeline's rollout (generate / evaluate stages) takes the SCR vector env as is."""
    from comfort_irl.rollout import rollout_course

    srv = start_server(CFG, num_cars=1)
    venv = make_scr_vector_env(f"scr://127.0.0.1:{srv.ports[0]}", CFG, num_envs=1, seed=SEED)
    try:
        got = rollout_course(lane_keeping_steer, venv, num_cars=1, seed=SEED, steer_noise=0.01)[0]
    finally:
        venv.close()
        srv.close()
    ref = rollout_course(lane_keeping_steer, CFG, num_cars=1, seed=SEED, steer_noise=0.01)[0]
    assert got.success and ref.success and got.num_steps == ref.num_steps
    assert got.meta["control_dt_s"] == ref.meta["control_dt_s"] == CFG.control_dt
    err = np.abs(got.observations.astype(np.float64) - ref.observations) / printed_tol(ref.observations)
    assert err.max() < 150
    # tol: printed precision and feedback, as in assert_same_trajectory: distRaced with 6
    # significant digits (a unit 1e-3 below 1000 m), the proxy a difference of printed speedY
    np.testing.assert_allclose(got.dist_raced, ref.dist_raced, rtol=0, atol=1e-3)
    np.testing.assert_allclose(got.lat_acc_proxy_g, ref.lat_acc_proxy_g, rtol=0, atol=1e-4)  # tol: above
    assert np.abs(got.lat_acc_g - ref.lat_acc_g).max() < 0.02


@pytest.mark.parametrize("reward", ["kai", "tutorial"])
def test_off_track_end_and_rewards_match(server, reward):
    """No steering: the Z course sends the car off its left edge; both envs end it alike."""
    import dataclasses

    cfg = dataclasses.replace(CFG, reward=reward)  # rewards are computed client-side
    builtin = make_env(cfg)
    env = make_scr_env(uri(server, 1), cfg)
    try:
        o_ref, _ = builtin.reset(seed=11)
        o_got, _ = env.reset(seed=11)
        rew_ref, rew_got = [], []
        for _ in range(3000):
            o_ref, r_ref, te_ref, tr_ref, i_ref = builtin.step(np.zeros(1, np.float32))
            o_got, r_got, te_got, tr_got, i_got = env.step(np.zeros(1, np.float32))
            rew_ref.append(r_ref), rew_got.append(r_got)
            assert (te_got, tr_got) == (te_ref, tr_ref)
            if te_ref or tr_ref:
                break
        assert te_ref and not i_ref["success"] and o_ref[25] > 1.0  # off the left edge
        assert rew_ref[-1] == rew_got[-1] == {"kai": -10.0, "tutorial": -1.0}[reward]
        # tol: empirical: rewards of printed observations (6 significant digits) and their feedback;
        # the tutorial reward is speedX-scaled (km/h, up to 76): 2.2e-4 seen, rtol 1e-4 of it
        np.testing.assert_allclose(rew_got, rew_ref, rtol=1e-4, atol=1e-3)
        assert set(i_got["rewards"]) == set(i_ref["rewards"])
        assert all(o_got[6:25] == -1.0)  # range finders read -1 off the track, as TORCS's
    finally:
        env.close()
        builtin.close()


def test_ddpg_trains_on_an_scr_vector_env():
    """The expert and shaped-reward stages hand train_ddpg the SCR vector env for scr://."""
    from comfort_irl.agents.ddpg import DDPGConfig, train_ddpg

    cfg = EnvConfig()
    srv = start_server(cfg)
    venv = make_scr_vector_env(f"scr://127.0.0.1:{srv.ports[0]}", cfg, num_envs=1, seed=0)
    try:
        policy, _ = train_ddpg(venv, DDPGConfig(total_env_steps=300, warmup_steps=100, eval_interval=0, num_envs=1),
                               seed=0, progress=False)
        steps = srv.stats()[0]["total_steps"]
    finally:
        venv.close()
        srv.close()
    assert steps >= 300  # every env step went over UDP
    assert np.asarray(policy(np.zeros((1, 31), np.float32))).shape in ((1, 1), (1,))


def test_simulator_step_reproduces_the_env_step():
    """The server drives Simulator.step with explicit controls; the built-in env runs its fused
    step. They must agree exactly, or no SCR client can reproduce the built-in env. (Seen once:
    a stale Numba cache of sim/env.py after sim/kernel.py changed; Numba does not invalidate a
    cached function when a callee in another file changes; sim/jit.py now drops the cache when any
    sim source changes. Remedy by hand: delete the *.nbi/*.nbc files under sim.jit.cache_dir(mode).)"""
    from comfort_irl.sim.controller import speed_gear_control
    from comfort_irl.sim.env import build_simulator, reset_simulator

    env = make_env(CFG)
    obs, _ = env.reset(seed=SEED)
    sim = build_simulator(CFG, 1)
    reset_simulator(sim, CFG, np.random.default_rng(SEED))
    o2 = sim.observe()[0]
    try:
        for k in range(200):
            np.testing.assert_array_equal(obs, o2, err_msg=f"step {k}: env and Simulator.step differ")
            steer = float(np.float32(lane_keeping_steer(obs) + 0.05 * np.sin(0.1 * k)))
            accel, brake, gear = speed_gear_control(o2[3], o2[2], o2[1], CFG.target_speed_kmh)
            sim.step(steer, accel, brake, gear)
            o2 = sim.observe()[0]
            obs, *_ = env.step(np.array([steer], np.float32))
    finally:
        env.close()


def test_envconfig_simulator_dispatches_to_scr():
    """``EnvConfig(simulator="scr://HOST:PORT")`` (``--simulator``): rollout.envs.make_env /
    make_vector_env hand the task to the SCR client env; sim's own builders refuse it."""
    import dataclasses

    from comfort_irl import rollout

    srv = start_server(CFG, num_cars=2)
    cfg = dataclasses.replace(CFG, simulator=f"scr://127.0.0.1:{srv.ports[0]}")
    with pytest.raises(ValueError, match="rollout.envs"):
        make_vector_env(cfg, num_envs=2)
    with pytest.raises(ValueError, match="rollout.envs"):
        make_env(cfg)
    single = rollout.make_env(cfg)
    venv = rollout.make_vector_env(cfg, num_envs=2, seed=SEED)
    try:
        assert isinstance(single.unwrapped, SCRClientEnv) and single.unwrapped.address.endswith(str(srv.ports[0]))
        assert [e.unwrapped.address for e in venv.envs] == [f"127.0.0.1:{p}" for p in srv.ports]
        obs, _, _, _, _ = venv.step(np.zeros((2, 1), np.float32))
        assert obs.shape == (2, 31)
    finally:
        venv.close()
        single.close()
        srv.close()


# --- EnvConfig.frames: the client's K-frame state is the last K printed states ----------------------

@pytest.fixture
def server2():
    srv = start_server(EnvConfig(), num_cars=2)
    yield srv
    srv.close()


@pytest.mark.parametrize("encoding", ["stack", "delta"])
def test_scr_client_state_is_the_last_k_frames(server2, encoding):
    uri = f"scr://127.0.0.1:{server2.ports[0]}"
    one = make_scr_env(uri, EnvConfig())
    try:
        frames = drive(one, 40, seed=4)
    finally:
        one.close()
    many = make_scr_env(uri, EnvConfig(frames=3, frame_encoding=encoding))
    try:
        states = drive(many, 40, seed=4)
    finally:
        many.close()
    assert many.observation_space.shape == (93,)
    for t in range(len(frames)):  # the same server, seed and actions: the same printed states
        np.testing.assert_array_equal(states[t], expected_state(list(frames[: t + 1]), 3, encoding))


def test_scr_vector_env_state(server2):
    uri = f"scr://127.0.0.1:{server2.ports[0]}"
    venv = make_scr_vector_env(uri, EnvConfig(frames=2), num_envs=2, seed=1)
    try:
        obs, _ = venv.reset(seed=1)
        assert obs.shape == (2, 62)
        np.testing.assert_array_equal(obs[:, :OBS_DIM], obs[:, OBS_DIM:])  # padded with the first frame
        prev = obs[:, OBS_DIM:].copy()
        obs, *_ = venv.step(np.zeros((2, 1), np.float32))
        np.testing.assert_array_equal(obs[:, :OBS_DIM], prev)
    finally:
        venv.close()


def test_one_simulator_address_everywhere():
    """``scr://HOST`` works (port 3001) in every place that reads the setting, and a bad form is
    refused by the one parser with the form it expected (sim/address.py)."""
    import dataclasses

    from comfort_irl.agents.ddpg import evaluation_env_config
    from comfort_irl.sim.address import SimulatorAddress

    cfg = EnvConfig(simulator="scr://torcs.lab")
    assert cfg.simulator == "scr://torcs.lab:3001" and parse_simulator_uri(cfg.simulator) == ("torcs.lab", 3001)
    assert evaluation_env_config(cfg, 4).simulator == "scr://torcs.lab:3005"  # the car after the 4 training cars
    six = dataclasses.replace(cfg, simulator="scr://[::1]:3005")
    assert evaluation_env_config(six, 1).simulator == "scr://[::1]:3006"
    assert evaluation_env_config(EnvConfig(), 4) == EnvConfig() and is_scr_uri(cfg.simulator) and not is_scr_uri("builtin")
    assert str(SimulatorAddress.parse("scr://10.0.0.2:3101")) == "scr://10.0.0.2:3101"
    for bad, says in (("scr://", "no host"), ("scr://h:99999", "1..65535"), ("tcp://h:1", "expected builtin or scr://"),
                      ("scr://::1:3001", "IPv6 host in brackets")):
        with pytest.raises(ValueError, match=says):
            EnvConfig(simulator=bad)
    with pytest.raises(ValueError, match="past 65535"):
        SimulatorAddress.parse("scr://h:65535").shifted(1)
