"""A server that dies mid-episode (SIGKILL: no ***shutdown***, as a crashed TORCS) and is started
again on the same port, as TorcsServer's supervisor relaunches torcs-bin: the client env
identifies again, ends the interrupted episode as truncated and goes on; a course rollout
interrupted that way is driven again and equals an uninterrupted one; a server that does not
come back is a one-line SCRConnectionError within the bound."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from comfort_irl.rollout import rollout_course
from comfort_irl.scr.client_env import SCRClientEnv, SCRConnectionError, make_scr_vector_env
from comfort_irl.scr.connection import free_udp_port
from comfort_irl.sim import EnvConfig, lane_keeping_steer, make_env

sys.path.insert(0, str(Path(__file__).parents[1]))
from float_bounds import gamma  # noqa: E402

# A start state through the protocol: the server prints each float64 sensor with 6 significant
# digits (%g: within half a unit of the 6th, <= 5e-6 of the value; 0 stays 0), the client and the
# built-in env each round to float32 (one U32 each)
PRINTED_RTOL = 5e-6 + gamma(2)

SEED = 5
CFG = EnvConfig()  # the server process's task (comfort-irl serve's defaults)


class Servers:
    """`python -m comfort_irl.scr.server` processes on one port, each killed by the test."""

    def __init__(self, logs) -> None:
        self.port = free_udp_port()
        self.logs = logs
        self.procs: list[subprocess.Popen] = []

    def start(self) -> None:
        """Start one and wait (60 s at most) for the line saying it serves."""
        log = self.logs / f"server{len(self.procs)}.log"
        with open(log, "w") as out:
            self.procs.append(subprocess.Popen(
                [sys.executable, "-m", "comfort_irl.scr.server", "--port", str(self.port), "--reply-timeout", "5",
                 "--seed", str(SEED)], stdout=out, stderr=subprocess.STDOUT))
        deadline = time.monotonic() + 60.0
        while f"udp://127.0.0.1:{self.port}" not in log.read_text():
            assert self.procs[-1].poll() is None and time.monotonic() < deadline, \
                f"expected the SCR server to serve on {self.port}: {log.read_text()}"
            time.sleep(0.05)

    def kill(self) -> None:
        """SIGKILL the running server: its socket closes without a ***shutdown***."""
        p = self.procs[-1]
        p.kill()
        p.wait()

    def restart(self) -> None:
        self.kill()
        self.start()


@pytest.fixture
def servers(tmp_path):
    s = Servers(tmp_path)
    s.start()
    yield s
    for p in s.procs:
        if p.poll() is None:
            p.kill()
        p.wait()


def drive(env, obs, limit=5000):
    for _ in range(limit):
        obs, r, te, tr, info = env.step(np.array([lane_keeping_steer(obs)], np.float32))
        if te or tr:
            return obs, r, te, tr, info
    raise AssertionError("no episode end")


def test_a_server_killed_mid_episode_and_restarted_is_reconnected(servers):
    env = SCRClientEnv("127.0.0.1", servers.port, CFG, connect_timeout_s=120.0, step_timeout_s=1.0)
    try:
        obs, _ = env.reset(seed=SEED)
        for _ in range(30):
            obs, _, te, tr, _ = env.step(np.array([lane_keeping_steer(obs)], np.float32))
            assert not (te or tr)
        servers.restart()
        last = obs
        obs, r, te, tr, info = env.step(np.array([lane_keeping_steer(obs)], np.float32))
        assert tr and not te and r == 0.0 and not info["success"]
        assert info["scr_reconnected"] is True and info["scr_reconnects"] == env.reconnects == 1
        assert np.array_equal(obs, last)  # nothing moved: the episode ends at its last state
        with pytest.raises(RuntimeError, match="call reset"):
            env.step(np.zeros(1, np.float32))
        # the next episode is the restarted server's first: car 0's first start from default_rng(SEED),
        # the built-in env's reset(seed=SEED), to the protocol's printed precision
        obs, _ = env.reset()
        ref, _ = make_env(CFG).reset(seed=SEED)
        np.testing.assert_allclose(obs, ref, rtol=PRINTED_RTOL, atol=0)  # tol: PRINTED_RTOL
        obs, r, te, tr, info = drive(env, obs)
        assert te and not tr and info["success"] and "scr_reconnected" not in info and env.reconnects == 1
    finally:
        env.close()


def test_a_rollout_interrupted_by_a_server_restart_is_driven_again(servers):
    """The vector env face, as the trainers' evaluations and the generate stage drive it: the fault
    at the 50th step makes rollout_course drive the course again with the same seed, and what it
    returns is the uninterrupted rollout, array for array."""
    venv = make_scr_vector_env(f"scr://127.0.0.1:{servers.port}", CFG, num_envs=1, connect_timeout_s=120.0,
                               step_timeout_s=1.0)
    calls = 0

    def faulty(obs):
        nonlocal calls
        calls += 1
        if calls == 50:
            servers.restart()
        return lane_keeping_steer(obs)

    try:
        ref = rollout_course(lane_keeping_steer, venv, num_cars=1, seed=SEED, steer_noise=0.01)[0]
        got = rollout_course(faulty, venv, num_cars=1, seed=SEED, steer_noise=0.01)[0]
        assert venv.envs[0].unwrapped.reconnects == 1
    finally:
        venv.close()
    assert ref.success and ref.num_steps > 500 and calls == 50 + ref.num_steps
    for name in ("observations", "actions", "rewards", "terminated", "truncated", "dist_raced", "lat_acc_g"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)


@pytest.mark.parametrize("max_reconnects, why", [(3, "did not come back: no SCR server answered"),
                                                 (0, "not reconnecting: 0 reconnection")])
def test_a_server_that_does_not_come_back_is_a_one_line_error(servers, max_reconnects, why):
    env = SCRClientEnv("127.0.0.1", servers.port, CFG, connect_timeout_s=1.0, step_timeout_s=30.0,
                       max_reconnects=max_reconnects)
    try:
        obs, _ = env.reset(seed=SEED)
        obs, *_ = env.step(np.zeros(1, np.float32))
        servers.kill()
        t0 = time.monotonic()
        with pytest.raises(SCRConnectionError, match=f"127.0.0.1:{servers.port}") as exc:
            env.step(np.zeros(1, np.float32))
        # the port unreachable cuts the 30 s step timeout to GONE_AFTER_S (1 s), then connect_timeout_s
        # (1 s) of identifying: 2 s, plus scheduling
        assert time.monotonic() - t0 < 3.0
        assert why in str(exc.value) and "\n" not in str(exc.value)
    finally:
        env.close()


def test_a_server_that_dies_in_the_handshake_is_identified_again_when_it_restarts(tmp_path):
    """It answers ***identified***, then its port closes before the first state (TORCS killed during
    the rolling start); the server started on the port afterwards gives the episode its first state."""
    from comfort_irl.scr import codec

    servers = Servers(tmp_path)
    dying = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dying.bind(("127.0.0.1", servers.port))
    env = SCRClientEnv("127.0.0.1", servers.port, CFG, connect_timeout_s=120.0, step_timeout_s=60.0)
    try:
        result = {}
        t = threading.Thread(target=lambda: result.update(zip(("obs", "info"), env.reset())))
        t.start()
        _, client = dying.recvfrom(65536)  # the init
        dying.sendto(codec.IDENTIFIED.encode(), client)
        dying.close()
        servers.start()
        t.join(120.0)
        assert not t.is_alive() and "obs" in result
        ref, _ = make_env(CFG).reset(seed=SEED)  # the restarted server's first start (seed SEED)
        np.testing.assert_allclose(result["obs"], ref, rtol=PRINTED_RTOL, atol=0)  # tol: PRINTED_RTOL
    finally:
        env.close()
        for p in servers.procs:
            p.kill()
            p.wait()
