"""SCR server protocol behaviour, on loopback, with a tiny deterministic car (FakeCar)."""

from __future__ import annotations

import logging
import math
import re
import socket
import time

import numpy as np
import pytest

from comfort_irl.scr import codec
from comfort_irl.scr.codec import CarControl
from comfort_irl.scr.server import SCRServer, ServerConfig

from fakecar import FakeCar
from rawclient import RawClient


def fake_server(**kw) -> SCRServer:
    opts = dict(port=0, reply_timeout_s=5.0, client_timeout_s=30.0, warn_interval_s=0.01)
    opts.update(kw)
    return SCRServer(ServerConfig(**opts), sim_factory=lambda angles: FakeCar(angles))


@pytest.fixture
def server():
    srv = fake_server().start()
    yield srv
    srv.close()


@pytest.fixture
def client(server):
    c = RawClient(server.ports[0])
    yield c
    c.close()


def car(server, i=0):
    return server._cars[i].sim


def test_handshake_uses_the_clients_angles(server, client):
    angles = tuple(float(a) for a in range(-45, 50, 5))
    s = client.init(angles)
    assert s.track == tuple(a + 100.0 for a in angles)  # FakeCar echoes its angles
    assert s.racePos == 1 and s.fuel == 94.0 and s.opponents == (200.0,) * 36 and s.focus == (-1.0,) * 5
    assert s.distRaced == 0.0 and s.curLapTime == 0.0


def test_init_without_angles_gets_torcs_fallback(server, client):
    s = client.init(raw=b"SCR")
    assert s.track == tuple(float(a) + 100.0 for a in range(-90, 91, 10))


def test_controls_are_applied_clipped_and_bad_gear_ignored(server, client):
    s0 = client.init()
    s1 = codec.parse_state(client.control(CarControl(accel=1.0, gear=2, steer=0.5)))
    # tol: both speeds (36 to 40 km/h) travel with 6 significant digits (%g): half a unit of the
    # 6th each, 1e-4 between them; the float64 sums are far below
    half = 0.5 * 10.0 ** (math.floor(math.log10(abs(s0.speedX))) - 5)
    assert s1.speedX == pytest.approx(s0.speedX + 1.0 * 0.02 * 3.6, rel=0, abs=2 * half)  # tol: above
    assert s1.gear == 2 and s1.trackPos == pytest.approx(0.01)
    assert s1.curLapTime == pytest.approx(0.02)
    client.send(b"(accel 7)(steer -3)(gear 9)")  # clipped to 1 / -1; gear 9 does not exist
    s2 = codec.parse_state(client.recv())
    assert s2.gear == 2 and car(server).inputs[-1] == (-1.0, 1.0, 0.0, 2)


def test_race_end_sends_final_state_then_shutdown(server, client):
    client.init()
    for _ in range(1000):
        msg = client.control(CarControl(accel=1.0))
        if codec.server_event(msg) is None and codec.parse_state(msg).distRaced >= 5.0:
            break
    assert codec.server_event(client.recv()) == "shutdown"
    assert server.stats()[0]["mode"] == "waiting"
    client.send(codec.format_control(CarControl()))  # nobody drives until a new init
    assert client.pending(0.2) == []
    client.init()
    assert server.stats()[0]["episodes"] == 2


def test_meta_restart_then_new_init(server, client):
    client.init()
    client.control()
    assert codec.server_event(client.control(CarControl(meta=1))) == "restart"
    client.send(codec.format_control(CarControl(accel=1.0)))
    assert client.pending(0.2) == []  # waits for the identification, as scr_server does
    s = client.init()
    assert s.curLapTime == 0.0 and server.stats()[0]["steps"] == 0



def test_no_reply_steps_with_old_controls_then_parks():
    srv = fake_server(reply_timeout_s=0.03, client_timeout_s=0.4).start()
    c = RawClient(srv.ports[0])
    try:
        c.init()
        c.send(codec.format_control(CarControl(accel=0.5, steer=0.25)))
        msgs = c.pending(0.3)  # no more replies: the server keeps stepping on its own
        states = [codec.parse_state(m) for m in msgs]
        assert len(states) >= 4
        times = [s.curLapTime for s in states]
        assert times == sorted(times) and len(set(times)) == len(times)
        assert set(car(srv).inputs) == {(0.25, 0.5, 0.0, 1)}  # the last controls, reused
        time.sleep(0.2)
        assert srv.stats()[0]["mode"] == "parked" and srv.stats()[0]["timeouts"] >= 3
        assert c.pending(0.3) == []  # a parked car is not stepped
        n = len(car(srv).inputs)
        s = codec.parse_state(c.control(CarControl(accel=0.5)))  # the client is back
        assert len(car(srv).inputs) == n + 1 and s.curLapTime > times[-1]
    finally:
        c.close()
        srv.close()


def test_new_init_takes_over_the_car(server, client):
    client.init()
    for _ in range(3):
        client.control(CarControl(accel=1.0))
    other = RawClient(server.ports[0])
    try:
        s = other.init()
        assert s.curLapTime == 0.0
        client.send(codec.format_control(CarControl(accel=1.0)))  # the old owner is ignored
        assert client.pending(0.2) == [] and other.pending(0.2) == []
        assert codec.parse_state(other.control()).curLapTime == pytest.approx(0.02)
        assert server.stats()[0]["ignored"] == 1
    finally:
        other.close()


def test_an_init_from_the_cars_own_client_mid_race_is_ignored(server, client):
    """As our TORCS robot: the client's identification retry or its probe after a second of
    silence must not restart the race it is driving (a slow server would lose the episode)."""
    client.init()
    t = [codec.parse_state(client.control(CarControl(accel=1.0))).curLapTime for _ in range(3)]
    client.send(codec.format_init())
    assert client.pending(0.2) == []  # no ***identified***, no new first state
    st = server.stats()[0]
    assert st["ignored"] == 1 and st["episodes"] == 1 and st["dropped_total"] == 0
    s = codec.parse_state(client.control(CarControl(accel=1.0)))
    assert s.curLapTime == pytest.approx(t[-1] + 0.02) and len(car(server).inputs) == 4
    client.restart()
    assert client.init().curLapTime == 0.0 and server.stats()[0]["episodes"] == 2  # after (meta 1): a new one


@pytest.mark.parametrize("junk, reason", [
    (b"(accel 1", "malformed"), (b"\xff\xfe(accel 1)", "binary"), (b"(accel 1)" * 200, "oversized"),
    (b"(accel 1)\x00garbage", "binary"), (b"hello", "malformed"), (b"SCR(init 1 2 3)", "malformed init"),
])
def test_junk_is_dropped_counted_and_changes_nothing(server, client, junk, reason, caplog):
    client.init()
    client.control(CarControl(accel=0.3))
    before = list(car(server).inputs)
    with caplog.at_level(logging.WARNING, logger="comfort_irl.scr.server"):
        for _ in range(3):
            client.send(junk)
        assert client.pending(0.2) == []
        st = server.stats()[0]
        assert st["dropped"] == {reason: 3} and car(server).inputs == before
        s = codec.parse_state(client.control(CarControl(accel=0.3)))  # still serving
        assert s.curLapTime == pytest.approx(0.04)
    counts = [int(re.search(r"dropped (\d+) datagram", r.getMessage()).group(1)) for r in caplog.records
              if "dropped" in r.getMessage()]
    assert sum(counts) == 3


def test_drop_warnings_are_rate_limited(caplog):
    srv = fake_server(warn_interval_s=60.0).start()
    c = RawClient(srv.ports[0])
    try:
        c.init()
        with caplog.at_level(logging.WARNING, logger="comfort_irl.scr.server"):
            for _ in range(50):
                c.send(b"\xff" * 10)
            c.pending(0.2)
            s = codec.parse_state(c.control())
        assert s.curLapTime == pytest.approx(0.02)
        assert srv.stats()[0]["dropped"] == {"binary": 50}
        assert len([r for r in caplog.records if "dropped" in r.getMessage()]) == 1
    finally:
        c.close()
        srv.close()


def test_controls_from_a_stranger_are_ignored(server, client):
    client.init()
    stranger = RawClient(server.ports[0])
    try:
        stranger.send(codec.format_control(CarControl(accel=1.0)))
        assert stranger.pending(0.2) == [] and client.pending(0.05) == []
        assert car(server).inputs == [] and server.stats()[0]["ignored"] == 1
    finally:
        stranger.close()


def test_one_car_per_port():
    srv = fake_server(num_cars=2).start()
    a, b = RawClient(srv.ports[0]), RawClient(srv.ports[1])
    try:
        assert len(set(srv.ports)) == 2
        a.init()
        b.init()
        a.control(CarControl(accel=1.0))
        sb = codec.parse_state(b.control(CarControl(accel=0.0)))
        assert sb.curLapTime == pytest.approx(0.02)
        assert [len(car(srv, i).inputs) for i in (0, 1)] == [1, 1]
        sa = codec.parse_state(a.control(CarControl(accel=1.0)))
        assert sa.racePos == (1 if sa.distRaced >= sb.distRaced else 2)  # ranked by distRaced
        sb = codec.parse_state(b.control())
        assert sb.racePos == (1 if sb.distRaced >= sa.distRaced else 2)
    finally:
        a.close()
        b.close()
        srv.close()


def test_close_tells_the_client_and_frees_the_port():
    srv = fake_server().start()
    c = RawClient(srv.ports[0])
    port = srv.ports[0]
    c.init()
    srv.close()
    assert codec.server_event(c.recv(1.0)) == "shutdown"
    c.close()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))  # free again
    s.close()


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="num_cars"):
        ServerConfig(num_cars=0)
    with pytest.raises(ValueError, match="reply_timeout_s"):
        ServerConfig(reply_timeout_s=0)
    with pytest.raises(ValueError, match="port"):
        ServerConfig(port=70000)


def test_seeds_per_car_and_from_the_init():
    srv = fake_server(num_cars=2, seed=5).start()
    a, b = RawClient(srv.ports[0]), RawClient(srv.ports[1])
    try:
        v = lambda s: round(s.speedX / 3.6 - 10.0, 4)  # FakeCar's start draw, U(0, 1)
        first_a, first_b = v(a.init()), v(b.init())
        assert first_a == round(np.random.default_rng(5).uniform(), 4)  # car i: default_rng(seed + i)
        assert first_b == round(np.random.default_rng(6).uniform(), 4)
        a.restart()
        second_a = v(a.init())  # the generator goes on, as reset() without a seed
        rng = np.random.default_rng(5)
        rng.uniform()
        assert second_a == round(rng.uniform(), 4)
        seeded = []
        for _ in range(2):  # reset(seed=11), twice
            a.restart()
            seeded.append(v(a.init(raw=codec.format_init(seed=11))))
        assert seeded == [round(np.random.default_rng(11).uniform(), 4)] * 2
    finally:
        a.close()
        b.close()
        srv.close()


def test_client_env_reads_past_states_the_server_stepped_on_its_own():
    """A late client (TORCS timing): the env takes the newest state and says how many it skipped."""
    from comfort_irl.scr.client_env import SCRClientEnv
    from comfort_irl.sim import EnvConfig

    srv = fake_server(reply_timeout_s=0.02, client_timeout_s=30.0).start()
    env = SCRClientEnv("127.0.0.1", srv.ports[0], EnvConfig(), track=None)
    try:
        env.reset()
        env.step(np.zeros(1, np.float32))
        time.sleep(0.25)  # the server steps on every 20 ms meanwhile
        obs, _, _, _, info = env.step(np.zeros(1, np.float32))
        assert info["scr_skipped_states"] >= 3
        # tol: timing: the server steps on every 20 ms by itself, so it may have stepped once more
        # since the state the env read: one step, plus 1 ms for the printed time's rounding
        assert info["time"] == pytest.approx(srv._cars[0].sim.time_s, abs=0.021)
        assert np.isnan(info["lat_acc_g"])  # track=None: no heading to estimate the yaw rate
    finally:
        env.close()
        srv.close()
