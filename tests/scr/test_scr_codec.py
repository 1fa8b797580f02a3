"""SCR codec: message strings from the SCR manual, the championship's C++ sources and a real
TORCS capture, parsed and formatted as ``scr_server`` does."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from comfort_irl.scr import codec
from comfort_irl.scr.codec import (
    CarControl, CarState, SCRProtocolError, format_control, format_float, format_init,
    format_state, parse_control, parse_init, parse_state, server_event,
)
from comfort_irl.sim.observation import SCR_DEFAULT_TRACK_ANGLES_DEG

sys.path.insert(0, str(Path(__file__).parents[1]))
from float_bounds import gamma  # noqa: E402

# What a float survives on the wire (format_float: rounded to float32, then %g): half a unit of
# the 6th significant digit (<= 5e-6 of it), the float32 rounding (U32, or 2^-150 absolute below
# the normal range) and the float64 parse (U64)
PRINTED_REL, PRINTED_ABS = 5e-6 + gamma(2), 2.0**-149

# A state message captured from TORCS + scr_server (quoted in a public SCR client's sources;
# its line breaks inside "55.2448" and "-6.55104" removed). MSVC wrote the exponent "e-005".
TORCS_CAPTURE = (
    "(angle -0.00335615)(curLapTime 2.886)(damage 0)(distFromStart 2485.2)(distRaced -2.32861)"
    "(fuel 94)(gear 0)(lastLapTime 0)"
    "(opponents" + " 200" * 36 + ")"
    "(racePos 1)(rpm 942.478)(speedX -5.69438)(speedY -0.000136728)(speedZ -0.285393)"
    "(track 4.99961 5.17132 5.76188 7.04686 9.94142 14.4843 19.078 28.2538 55.2448"
    " 200 59.6625 29.3552 19.5653 14.7564 10.0594 7.09552 5.78523 5.18151 5.00045)"
    "(trackPos 8.44955e-005)(wheelSpinVel -3.23628 -6.285 -2.99431 -6.55104)"
    "(z 0.353945)(focus -1 -1 -1 -1 -1)"
)


@pytest.mark.parametrize("value, text", [
    (0.1, "0.1"), (-0.00335615, "-0.00335615"), (8.44955e-05, "8.44955e-05"), (942.478, "942.478"),
    (200.0, "200"), (1e6, "1e+06"), (123456789.0, "1.23457e+08"), (-0.0, "-0"), (0.0, "0"),
    (2485.2, "2485.2"), (1.0 / 3.0, "0.333333"), (float("inf"), "inf"), (float("nan"), "nan"),
])
def test_format_float_is_cpp_ostream_of_a_float(value, text):
    assert format_float(value) == text


def test_real_torcs_capture_parses_and_reformats():
    st_ = parse_state(TORCS_CAPTURE.encode() + b"\x00")
    assert st_.angle == pytest.approx(-0.00335615)
    assert st_.gear == 0 and st_.racePos == 1 and st_.fuel == 94.0
    assert st_.distRaced == pytest.approx(-2.32861)
    assert st_.track[9] == 200.0 and st_.track[0] == pytest.approx(4.99961)
    assert st_.trackPos == pytest.approx(8.44955e-05)
    assert st_.opponents == (200.0,) * 36 and st_.focus == (-1.0,) * 5
    obs = st_.observation()
    assert obs.shape == (31,) and obs.dtype == np.float32
    assert obs[3] == np.float32(-5.69438) and obs[6 + 9] == 200.0 and obs[25] == np.float32(8.44955e-05)
    assert obs[26] == np.float32(-3.23628) and obs[30] == np.float32(0.353945)
    # glibc writes the exponent with two digits; everything else is byte-identical
    assert format_state(st_) == TORCS_CAPTURE.replace("e-005", "e-05").encode() + b"\x00"


def test_state_groups_in_torcs_order():
    text = format_state(CarState()).decode().rstrip("\x00")
    tags = [g.split()[0] for g in text.strip("()").split(")(")]
    assert tags == ["angle", "curLapTime", "damage", "distFromStart", "distRaced", "fuel", "gear",
                    "lastLapTime", "opponents", "racePos", "rpm", "speedX", "speedY", "speedZ",
                    "track", "trackPos", "wheelSpinVel", "z", "focus"]
    assert format_state(CarState()).endswith(b"\x00") and not format_state(CarState(), nul=False).endswith(b"\x00")


finite = st.floats(-1e7, 1e7, allow_nan=False, width=32)


@settings(max_examples=60, deadline=None)
@given(obs=st.lists(finite, min_size=31, max_size=31), dist=finite, gear=st.integers(-1, 6))
def test_state_round_trip_to_printed_precision(obs, dist, gear):
    obs[1] = gear
    s = CarState.from_observation(obs, distRaced=dist)
    msg = format_state(s)
    back = parse_state(msg)
    # what comes back is the value printed with 6 significant digits; a second trip is exact
    expect = np.array([float("%g" % np.float32(v)) for v in s.observation()], dtype=np.float32)
    np.testing.assert_array_equal(back.observation(), expect)
    assert back.distRaced == float(format_float(dist))
    assert format_state(back) == msg


def test_init_strings_of_known_clients():
    # the C++ and Java example clients: SCR(init -90 -75 ... 90)
    msg = format_init(SCR_DEFAULT_TRACK_ANGLES_DEG)
    assert msg == b"SCR(init -90 -75 -60 -45 -30 -20 -15 -10 -5 0 5 10 15 20 30 45 60 75 90)"
    req = parse_init(msg)
    assert req.client_id == "SCR" and req.angles_deg == SCR_DEFAULT_TRACK_ANGLES_DEG and not req.fallback
    # snakeoil3's "more aggressive" angles, with leading-dot numbers
    snake = b"SCR(init -45 -19 -12 -7 -4 -2.5 -1.7 -1 -.5 0 .5 1 1.7 2.5 4 7 12 19 45)"
    assert parse_init(snake).angles_deg[8] == -0.5 and parse_init(snake).angles_deg[10] == 0.5
    # a championship bot id, and a trailing NUL as C clients send it
    assert parse_init(b"SCR-1(init" + b" 0" * 19 + b")\x00").client_id == "SCR-1"


def test_init_without_angles_takes_torcs_fallback():
    for msg in (b"SCR", b"SCR(init)", b"SCR(foo 1)"):
        req = parse_init(msg)
        assert req.fallback and req.angles_deg == tuple(float(a) for a in range(-90, 91, 10))


@pytest.mark.parametrize("msg", [
    b"XYZ(init 0)", b"SCR(init" + b" 1" * 18 + b")", b"SCR(init" + b" 1" * 20 + b")",
    b"SCR(init" + b" 1" * 18 + b" x)", b"SCR(init -90 -75", b"SCR \xff", b"SCR" + b" " * 1000,
])
def test_bad_init_is_rejected(msg):
    with pytest.raises(SCRProtocolError):
        parse_init(msg)


def test_control_strings_of_known_clients():
    # C++ client CarControl::toString and snakeoil3's DriverAction docstring
    c = parse_control(b"(accel 1)(brake 0)(gear 1)(steer 0)(clutch 0)(focus 0)(meta 0)")
    assert c == CarControl(accel=1.0, brake=0.0, gear=1, steer=0.0, clutch=0.0, focus=0, meta=0)
    c = parse_control(b"(accel 1)(brake 0)(gear 1)(steer 0)(clutch 0)(focus -90 -45 0 45 90)(meta 0)")
    assert c.focus == -90  # TORCS reads the first value into an int
    # snakeoil3 writes every scalar with "%.3f": gear and meta arrive as "2.000", "1.000"
    c = parse_control(b"(accel 0.730)(brake 0.000)(clutch 0.000)(gear 2.000)(steer -0.125)(focus -90 -45 0 45 90)(meta 1.000)")
    assert (c.accel, c.gear, c.steer, c.meta, c.restart) == (0.73, 2, -0.125, 1, True)
    assert parse_control(b"(gear -1.000)").gear == -1


def test_control_defaults_clipping_and_focus():
    assert parse_control(b"(meta 1)") == CarControl(meta=1)  # absent: accel 0, brake 0, gear 1, ...
    assert parse_control(b"(steer 0.5)").gear == 1
    c = parse_control(b"(accel 3)(brake -2)(steer -7)(clutch 1.5)(focus 100)")
    assert (c.accel, c.brake, c.steer, c.clutch, c.focus) == (1.0, 0.0, -1.0, 1.0, codec.FOCUS_OFF)
    assert parse_control(b"(steer 1e999)").steer == 1.0  # C++ overflow stores FLT_MAX, then clipped
    assert parse_control(b"(steer 0.1)(steer 0.9)").steer == 0.1  # first occurrence wins
    assert parse_control(b"(accel 0.5)(foo bar)").accel == 0.5  # unknown groups ignored
    assert parse_control(b"(gear 1e3)").gear == 1  # istream >> int stops at 'e'


@settings(max_examples=100, deadline=None)
@given(a=st.floats(0, 1), b=st.floats(0, 1), s=st.floats(-1, 1), g=st.integers(-1, 6), m=st.integers(0, 1))
def test_control_round_trip_is_exact(a, b, s, g, m):
    c = CarControl(accel=a, brake=b, gear=g, steer=s, meta=m)
    assert parse_control(format_control(c)) == c
    short = parse_control(format_control(c, full_precision=False))
    # tol: PRINTED_REL, PRINTED_ABS (a sum of the two, not the max pytest.approx would take)
    assert abs(short.steer - s) <= PRINTED_REL * abs(s) + PRINTED_ABS, (short.steer, s)


@pytest.mark.parametrize("msg", [
    b"", b"\x00", b"(accel 1", b"(accel 1)(brake", b"accel 1", b"(accel)", b"(accel one)",
    b"(accel nan)", b"(steer inf)", b"(accel 1)\x00(brake 1)", b"\xff\xfe\x00\x01", b"(accel \xc3\xa9)",
    b"(accel 1)" * 200, b"(foo 1)", b"((accel 1))", b"(accel 1 2)", b"(1accel 1)", b"(accel 0.5)x",
    b"(steer 0.1)\x07",
])
def test_malformed_control_is_rejected(msg):
    with pytest.raises(SCRProtocolError):
        parse_control(msg)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=1200))
def test_arbitrary_bytes_never_escape_the_protocol_error(data):
    try:
        c = parse_control(data)
    except SCRProtocolError:
        return
    assert 0.0 <= c.accel <= 1.0 and 0.0 <= c.brake <= 1.0 and -1.0 <= c.steer <= 1.0
    assert c.focus == codec.FOCUS_OFF or -90 <= c.focus <= 90
    assert all(math.isfinite(v) for v in (c.accel, c.brake, c.steer, c.clutch))


def test_server_events():
    assert server_event(b"***identified***\x00") == "identified"
    assert server_event(b"***restart***\x00") == "restart"
    assert server_event("***shutdown***") == "shutdown"
    assert server_event(TORCS_CAPTURE) is None


@pytest.mark.parametrize("msg", [
    b"(angle 0)(gear 1)", TORCS_CAPTURE.replace("(track 4.99961 ", "(track ").encode(),
    TORCS_CAPTURE[:-5].encode(), TORCS_CAPTURE.replace("0.353945", "abc").encode(), b"\xff",
])
def test_bad_state_is_rejected(msg):
    with pytest.raises(SCRProtocolError):
        parse_state(msg)


def test_state_keeps_extra_groups_of_torcs_forks():
    s = parse_state(TORCS_CAPTURE + "(totalDistFromStart 12.5)(fast 1)")
    assert s.extra == {"totalDistFromStart": (12.5,), "fast": (1.0,)}


def test_seed_extension_of_the_init():
    msg = format_init(seed=7)
    assert msg.endswith(b")(seed 7)")
    req = parse_init(msg)
    assert req.seed == 7 and req.angles_deg == SCR_DEFAULT_TRACK_ANGLES_DEG
    assert parse_init(format_init()).seed is None
    # TORCS's SimpleParser finds the init group among the others: the extension is harmless there
    assert parse_init(b"SCR(seed 3)(init" + b" 1" * 19 + b")").angles_deg == (1.0,) * 19
    for bad in (b"SCR(init" + b" 0" * 19 + b")(seed -1)", b"SCR(init" + b" 0" * 19 + b")(seed 1.5)",
                b"SCR(init" + b" 0" * 19 + b")(seed 1 2)", b"SCR(init" + b" 0" * 19 + b")(seed 99999999999999999999)"):
        with pytest.raises(SCRProtocolError, match="seed"):
            parse_init(bad)
    with pytest.raises(ValueError):
        format_init(seed=-1)
