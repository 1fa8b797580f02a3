"""The TORCS fidelity benchmark's parts that need no TORCS: the programs by hand, the split,
the RMS comparison on traces of known difference, and one program driven in the built-in env."""

from __future__ import annotations

import math

import numpy as np
import pytest

from comfort_irl.experiments import torcs_fidelity as tf
from comfort_irl.sim.observation import IDX_ANGLE, IDX_TRACK_POS, OBS_DIM


def _prog(name):
    return next(p for p in tf.PROGRAMS if p.name == name)


def test_programs_by_hand():
    step, ramp, sine = _prog("step_0.005"), _prog("ramp_0.01_20s"), _prog("sine_1Hz")
    assert tf.steer_at(step, 0.49) == 0.0 and tf.steer_at(step, 0.5) == 0.005 and tf.steer_at(step, 30.0) == 0.005
    assert tf.steer_at(ramp, 10.5) == pytest.approx(0.005) and tf.steer_at(ramp, 40.0) == pytest.approx(0.01)
    # sin(2 pi * 1 Hz * 0.25 s) = 1: the amplitude a quarter period after the start
    # tol: sin(2 pi) in doubles is -2.4e-16, not 0
    assert tf.steer_at(sine, 0.75) == pytest.approx(0.02) and tf.steer_at(sine, 1.0) == pytest.approx(0.0, abs=1e-12)
    chirp = _prog("chirp_0.1-2Hz_20s")
    # the instantaneous frequency sweeps 0.1 -> 2 Hz: the phase at the sweep's end is 2 pi (0.1 + 2) / 2 * 20
    end = 2 * math.pi * (0.1 * 20 + 0.5 * 1.9 * 20)
    assert tf.steer_at(chirp, 20.5) == pytest.approx(0.004 * math.sin(end))
    rec = tf.Program("r", "record", (), "fit", record=((0.0, 0.1), (0.02, -0.2), (0.04, 0.3)))
    assert [tf.steer_at(rec, t) for t in (0.0, 0.019, 0.02, 0.05, 9.0)] == [0.1, 0.1, -0.2, 0.3, 0.3]


def test_the_split_is_fixed_and_every_kind_is_held_out_somewhere():
    names = [p.name for p in tf.PROGRAMS]
    assert len(set(names)) == len(names)
    held = {p.kind for p in tf.PROGRAMS if p.split == "heldout"}
    assert {p.split for p in tf.PROGRAMS} == {"fit", "heldout"} and held == {"step", "ramp", "sine", "chirp"}


def _trace(times, lateral_m, half, ay):
    s = np.zeros((len(times), OBS_DIM))
    s[:, IDX_TRACK_POS] = np.asarray(lateral_m) / half
    s[:, IDX_ANGLE] = 0.01
    return {"time_s": np.asarray(times, float), "sensors": s, "lat_acc_g": np.asarray(ay, float), "steps": len(times) - 1,
            "finished": True, "dist_raced_m": np.linspace(0, 10, len(times))}


def test_rms_of_a_known_offset_on_two_clocks():
    half = 6.0
    ta = np.arange(0, 10.001, 0.02)
    tb = np.cumsum(np.r_[0.0, np.tile([0.02, 0.022], 240)])  # TORCS's alternating period
    a = _trace(ta, 0.5 * ta, half, np.full(ta.size, 0.10))
    b = _trace(tb, 0.5 * tb + 0.3, half, np.full(tb.size, 0.13))
    cmp = tf.compare_traces(a, b, half)
    # tol: linear interpolation of an exactly linear trace, float rounding only
    assert cmp["rms"]["lateral_m"] == pytest.approx(0.3, abs=1e-6)
    assert cmp["rms"]["lat_acc_g"] == pytest.approx(0.03, abs=1e-9) and cmp["rms"]["yaw_rad"] == 0.0  # tol: rounding
    assert cmp["sensors_rms"]["trackPos"] == pytest.approx(0.05, abs=1e-6)  # tol: rounding; 0.3 m of a 6 m half width
    assert cmp["common_s"] == pytest.approx(min(ta[-1], tb[-1]) - tf.GRID_S, abs=tf.GRID_S)  # tol: one grid step


def test_a_program_driven_in_the_builtin_env():
    from comfort_irl.sim import EnvConfig, make_env

    env = make_env(EnvConfig(track="straight"))
    tr = tf.drive_program(env, _prog("sine_0.5Hz"), max_steps=400)
    assert tr["steps"] == 400 and tr["sensors"].shape == (401, OBS_DIM)
    assert np.allclose(np.diff(tr["time_s"]), 0.02)  # the built-in clock
    # tol: the sine's peak falls between two 20 ms samples
    assert tr["steer"][:25].tolist() == [0.0] * 25 and np.abs(tr["steer"]).max() == pytest.approx(0.01, abs=1e-4)
    again = tf.drive_program(env, _prog("sine_0.5Hz"), max_steps=400)
    assert np.array_equal(again["sensors"], tr["sensors"])  # seeded: the same episode twice
    assert tf.compare_traces(tr, again, 6.0)["rms"]["lateral_m"] == 0.0
