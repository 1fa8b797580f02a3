"""Property-based fuzzing of the SCR server: random and mutated datagrams, from the car's own
client and from a stranger, never crash it, never reach the car, and never get an answer;
the server keeps serving a correct episode."""

from __future__ import annotations

import socket
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from comfort_irl.scr import codec
from comfort_irl.scr.codec import CarControl, SCRProtocolError
from comfort_irl.scr.server import SCRServer, ServerConfig

from fakecar import FakeCar
from rawclient import RawClient

sys.path.insert(0, str(Path(__file__).parents[1]))
from float_bounds import U64, gamma  # noqa: E402

VALID = codec.format_control(CarControl(accel=0.5, brake=0.0, gear=2, steer=0.125))
INIT = codec.format_init()


def _accepted(data: bytes) -> bool:
    """Whether the server would act on ``data`` (a control, or an init that takes over)."""
    if len(data) > codec.UDP_MSGLEN:
        return False
    try:
        if codec.is_init(data):
            codec.parse_init(data)
        else:
            codec.parse_control(data)
        return True
    except SCRProtocolError:
        return False


def _insert(args):
    msg, pos, blob = args
    return msg[:pos] + blob + msg[pos:]


def _flip(args):
    msg, pos, byte = args
    return msg[:pos] + bytes([byte]) + msg[pos + 1:]


_base = st.sampled_from([VALID, INIT, codec.format_control(CarControl(meta=1)), b"(steer 0.5)"])
JUNK = st.one_of(
    st.binary(max_size=1200),
    st.binary(min_size=codec.UDP_MSGLEN + 1, max_size=4000),
    _base.flatmap(lambda m: st.integers(0, len(m) - 1).map(lambda n: m[:n])),
    st.tuples(_base, st.integers(0, 40), st.binary(min_size=1, max_size=4)).map(_insert),
    st.tuples(_base, st.integers(0, 40), st.integers(0, 255)).map(_flip),
    st.text(alphabet="()SCRinitacelbrkstgmfou 0123456789.-+eE\x00\t", max_size=120).map(str.encode),
    st.just(VALID * 120),
)


@pytest.fixture(scope="module")
def fuzz_server():
    srv = SCRServer(
        ServerConfig(port=0, reply_timeout_s=10.0, client_timeout_s=600.0, warn_interval_s=60.0),
        sim_factory=lambda angles: FakeCar(angles, length_m=1e9),
    ).start()
    owner = RawClient(srv.ports[0])
    stranger = RawClient(srv.ports[0])
    owner.init()
    yield srv, owner, stranger
    owner.close()
    stranger.close()
    srv.close()


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    own=st.lists(JUNK.filter(lambda d: not _accepted(d)), min_size=1, max_size=4),
    foreign=st.lists(JUNK.filter(lambda d: not (codec.is_init(d) and _accepted(d))), max_size=3),
    steer=st.floats(-1.0, 1.0),
)
def test_junk_never_reaches_the_car(fuzz_server, own, foreign, steer):
    srv, owner, stranger = fuzz_server
    car = srv._cars[0].sim
    n0 = len(car.inputs)
    dropped0 = srv.stats()[0]["dropped_total"]
    for data in foreign:
        stranger.send(data)
    for data in own:
        owner.send(data)
    ctrl = CarControl(accel=0.5, gear=2, steer=steer)
    reply = owner.control(ctrl)  # the only answer is the state after this control
    s = codec.parse_state(reply)
    assert car.inputs[n0:] == [(steer, 0.5, 0.0, 2)]
    # tol: printed: half a unit of the 6th significant digit, the float32 rounding (or 2^-150 below
    # its normal range) and the parse: as test_scr_codec's PRINTED_REL, PRINTED_ABS
    assert abs(s.trackPos - car.lat) <= (5e-6 + gamma(2)) * abs(car.lat) + 2.0**-149, (s.trackPos, car.lat)
    with pytest.raises(socket.timeout):
        stranger.recv(0.001)
    assert srv.stats()[0]["dropped_total"] - dropped0 == len(own) + len(foreign)
    assert srv._thread is not None and srv._thread.is_alive()


def test_after_the_fuzz_a_whole_episode_is_served(fuzz_server):
    srv, owner, _ = fuzz_server
    for data in (b"\xff" * 50, b"(accel", b"(steer nan)", VALID * 200):
        owner.send(data)
    # a fresh episode ((meta 1), as TORCS wants before a new init), driven to a short course's end
    owner.restart()
    s0 = owner.init()
    srv._cars[0].sim.length_m = 3.0
    steps, last = 0, s0
    while True:
        msg = owner.control(CarControl(accel=1.0))
        if codec.server_event(msg) == "shutdown":
            break
        last = codec.parse_state(msg)
        steps += 1
        assert steps < 1000
    # tol: the clock, k steps of 0.02 s summed in float64 (gamma(k) of it, far below the printed
    # digits), rounds to float32 and prints as the decimal 0.02 k exactly (<= 5 significant digits:
    # the float32 error 6e-8 is below half a unit of the 6th, 5e-7); parsed and 0.02 * steps are
    # each its nearest or next float64
    assert last.distRaced >= 3.0 and last.curLapTime == pytest.approx(0.02 * steps, rel=gamma(2, U64), abs=0)
    assert srv._cars[0].sim.inputs == [(0.0, 1.0, 0.0, 1)] * steps


# --- the real simulator: junk during a whole episode leaves the trajectory untouched --------------

@pytest.fixture(scope="module")
def sim_setup():
    import numpy as np

    from comfort_irl.scr.client_env import SCRClientEnv
    from comfort_irl.sim import EnvConfig, lane_keeping_steer, make_env

    cfg = EnvConfig(start_offset_noise_m=0.5)
    ref_env = make_env(cfg)
    obs, _ = ref_env.reset(seed=3)
    ref_obs, actions = [obs], []
    while True:
        a = np.array([lane_keeping_steer(obs)], np.float32)
        obs, _, te, tr, _ = ref_env.step(a)
        ref_obs.append(obs), actions.append(a)
        if te or tr:
            break
    ref_env.close()
    srv = SCRServer(ServerConfig(port=0, reply_timeout_s=10.0, client_timeout_s=600.0, warn_interval_s=60.0),
                    env_config=cfg).start()
    env = SCRClientEnv("127.0.0.1", srv.ports[0], cfg)
    yield srv, env, np.array(ref_obs, np.float64), actions
    env.close()
    srv.close()


@settings(max_examples=4, deadline=None, print_blob=False, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(schedule=st.lists(st.tuples(st.integers(0, 1400), JUNK.filter(lambda d: not _accepted(d))), max_size=40))
def test_junk_during_an_episode_leaves_the_builtin_trajectory(sim_setup, schedule):
    import numpy as np

    srv, env, ref_obs, actions = sim_setup

    def junk_dropped():  # a (meta 1) of the env after the race's shutdown is dropped too: not junk
        d = srv.stats()[0]["dropped"]
        return sum(n for r, n in d.items() if r != "no race running (init expected)")

    dropped0 = junk_dropped()
    junk_at: dict[int, list[bytes]] = {}
    for k, data in schedule:
        junk_at.setdefault(k, []).append(data)
    obs, _ = env.reset(seed=3)
    got, sent = [obs], 0
    for k, a in enumerate(actions):
        for data in junk_at.get(k, []):
            env._conn._sock.send(data)  # from the client's own address: the hardest case
            sent += 1
        obs, _, te, tr, _ = env.step(a)
        got.append(obs)
        if te or tr:
            break
    got = np.array(got, np.float64)
    assert got.shape == ref_obs.shape
    tol = np.maximum(np.abs(ref_obs) * 1e-4, 1e-3)  # printed precision, accumulated (see test_scr_client_env)
    assert (np.abs(got - ref_obs) <= tol).all()
    assert junk_dropped() - dropped0 == sent
