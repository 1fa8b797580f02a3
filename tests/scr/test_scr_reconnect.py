"""A server that dies mid-episode (SIGKILL: no ***shutdown***, as a crashed TORCS) and is started
again on the same port, as TorcsServer's supervisor relaunches torcs-bin: the client env
identifies again, ends the interrupted episode as truncated and goes on; a course rollout
interrupted that way is driven again and equals an uninterrupted one; a server that does not
come back is a one-line SCRConnectionError within the bound; one relaunched within milliseconds
(TorcsServer's ~0.05 s, so no port unreachable comes back) is found in about GONE_AFTER_S, not
the step timeout."""

from __future__ import annotations

import logging
import select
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
from comfort_irl.scr.connection import GONE_AFTER_S, free_udp_port
from comfort_irl.scr.server import SCRServer, ServerConfig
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


def _first_steps(env, n: int = 30):
    """Reset with SEED and drive ``n`` lane-keeping steps, none of which ends the episode; the last observation."""
    obs, _ = env.reset(seed=SEED)
    for _ in range(n):
        obs, _, te, tr, _ = env.step(np.array([lane_keeping_steer(obs)], np.float32))
        assert not (te or tr)
    return obs


def test_a_server_killed_mid_episode_and_restarted_is_reconnected(servers):
    env = SCRClientEnv("127.0.0.1", servers.port, CFG, connect_timeout_s=120.0, step_timeout_s=1.0)
    try:
        obs = _first_steps(env)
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


def _server(port: int = 0) -> SCRServer:
    """An in-process server (the kernel is compiled by the first one; later ones bind at once)."""
    return SCRServer(ServerConfig(port=port, reply_timeout_s=5.0, client_timeout_s=60.0, seed=SEED)).start()


class Relay(threading.Thread):
    """A port of its own in front of an SCR server, forwarding both ways. Once ``die`` is set it
    takes the client's next datagram (our controls), closes its port without an answer and calls
    ``relaunch(port)`` at once: a TORCS race killed after our controls reached it, relaunched by
    TorcsServer's supervisor (its port is bound again ~0.05 s after the kill)."""

    def __init__(self, upstream: int, relaunch) -> None:
        super().__init__(daemon=True)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.connect(("127.0.0.1", upstream))
        self.relaunch, self.client = relaunch, None
        self.die, self.dead = threading.Event(), threading.Event()

    def run(self) -> None:
        try:
            while True:
                for s in select.select([self.front, self.back], [], [], 0.05)[0]:
                    if s is self.back:
                        self.front.sendto(self.back.recv(65536), self.client)
                        continue
                    data, self.client = self.front.recvfrom(65536)
                    if self.die.is_set():
                        self.front.close()
                        self.relaunch(self.port)
                        return
                    self.back.send(data)
        finally:
            self.back.close()
            self.dead.set()


@pytest.mark.parametrize("relaunch_after_s, why", [(0.0, "was restarted (it answered our identification"),
                                                   (1.5, "is gone (port unreachable")])
def test_a_race_killed_while_our_controls_were_on_their_way_is_found_in_a_second(caplog, relaunch_after_s, why):
    """The controls were taken, so no port unreachable comes back by itself. The client's
    identification, sent again after GONE_AFTER_S of silence, finds the port either bound again
    at once by a relaunched server (TorcsServer's supervisor: ~0.05 s), which drops controls until
    an init and answers this one, or still closed (a port unreachable): the episode ends truncated
    in about GONE_AFTER_S, not after the 30 s step timeout, and the next one is the relaunched
    server's."""
    caplog.set_level(logging.WARNING)
    first, relaunched = _server(), []

    def relaunch(port):
        time.sleep(relaunch_after_s)
        relaunched.append(_server(port))

    relay = Relay(first.ports[0], relaunch)
    relay.start()
    env = SCRClientEnv("127.0.0.1", relay.port, CFG, connect_timeout_s=30.0, step_timeout_s=30.0)
    try:
        obs = _first_steps(env)
        relay.die.set()
        last, t0 = obs, time.monotonic()
        obs, r, te, tr, info = env.step(np.array([lane_keeping_steer(obs)], np.float32))
        took = time.monotonic() - t0
        assert relay.dead.is_set() and len(relaunched) == 1
        assert tr and not te and r == 0.0 and info["scr_reconnected"] is True and env.reconnects == 1
        assert np.array_equal(obs, last)
        # GONE_AFTER_S (then the relaunch), the handshakes, scheduling; not the 30 s step timeout
        assert took < GONE_AFTER_S + relaunch_after_s + 3.0, took
        assert any(why in r.getMessage() for r in caplog.records), [r.getMessage() for r in caplog.records]
        obs, _ = env.reset()  # the relaunched server's episode
        obs, r, te, tr, info = drive(env, obs)
        assert te and not tr and info["success"] and env.reconnects == 1
    finally:
        env.close()
        for srv in (first, *relaunched):
            srv.close()


def test_a_server_that_dies_in_the_handshake_and_is_relaunched_at_once_is_identified_again(tmp_path, caplog):
    """As above, in the handshake: ***identified***, then the port is closed and bound again by a
    new server before the client looks (so the port probe finds it open); the init sent again
    after GONE_AFTER_S is answered and the episode starts with the new server's first state, in
    about GONE_AFTER_S rather than the 60 s step timeout."""
    from comfort_irl.scr import codec

    caplog.set_level(logging.WARNING)
    _server().close()  # the kernel compiled: the relaunched server binds at once
    dying = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dying.bind(("127.0.0.1", 0))
    port = dying.getsockname()[1]
    env = SCRClientEnv("127.0.0.1", port, CFG, connect_timeout_s=120.0, step_timeout_s=60.0)
    relaunched = []
    try:
        result = {}
        t = threading.Thread(target=lambda: result.update(zip(("obs", "info"), env.reset(seed=SEED))))
        t0 = time.monotonic()
        t.start()
        _, client = dying.recvfrom(65536)  # the init
        dying.sendto(codec.IDENTIFIED.encode(), client)
        dying.close()
        relaunched.append(_server(port))
        t.join(120.0)
        took = time.monotonic() - t0
        assert not t.is_alive() and "obs" in result
        assert took < GONE_AFTER_S + 3.0, took
        assert any("died between ***identified*** and the first state and is back" in r.getMessage()
                   for r in caplog.records)
        ref, _ = make_env(CFG).reset(seed=SEED)  # the new server's first start, seeded by our init
        np.testing.assert_allclose(result["obs"], ref, rtol=PRINTED_RTOL, atol=0)  # tol: PRINTED_RTOL
    finally:
        env.close()
        for srv in relaunched:
            srv.close()


def test_a_server_that_stalls_for_longer_than_gone_after_s_is_waited_for(caplog):
    """A live server that does not answer for 1.5 s (a long garbage collection on a loaded CI
    machine: seen three times in the whole suite) is only slow: the client's init, sent after
    GONE_AFTER_S of silence, is ignored by a race it is driving, so the episode goes on with no
    reconnection and finishes as an unstalled one does."""
    from comfort_irl.scr.simcar import SimCar

    stall = {"at": 40, "n": 0}

    def factory(angles_deg):
        sim = SimCar(CFG.track, angles_deg, env_config=CFG)
        step = sim.step

        def slow_step(*a, **kw):
            stall["n"] += 1
            if stall["n"] == stall["at"]:
                time.sleep(GONE_AFTER_S + 0.5)
            return step(*a, **kw)

        sim.step = slow_step
        return sim

    caplog.set_level(logging.WARNING)
    results = []
    for stalled in (False, True):
        stall["n"], stall["at"] = 0, 40 if stalled else -1
        srv = SCRServer(ServerConfig(port=0, reply_timeout_s=5.0, client_timeout_s=60.0, seed=SEED),
                        sim_factory=factory).start()
        env = SCRClientEnv("127.0.0.1", srv.ports[0], CFG, step_timeout_s=30.0)
        try:
            obs, _ = env.reset(seed=SEED)
            t0 = time.monotonic()
            obs, r, te, tr, info = drive(env, obs)
            results.append((obs, r, te, tr, info["distRaced"], env.reconnects, time.monotonic() - t0))
        finally:
            env.close()
            srv.close()
    (o0, r0, te0, tr0, d0, n0, _), (o1, r1, te1, tr1, d1, n1, took) = results
    assert te0 and te1 and not tr1 and n0 == n1 == 0
    assert took > GONE_AFTER_S + 0.5  # the stall happened inside the driven episode
    assert np.array_equal(o0, o1) and r0 == r1 and d0 == d1
    assert not any("restarted" in rec.getMessage() for rec in caplog.records)
