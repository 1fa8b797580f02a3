"""The kernel's known answers: range finders, signs, v*t, v^2/R, leaving the Z course, step accuracy."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from comfort_irl.sim.controller import lane_keeping_steer, speed_gear_control
from comfort_irl.sim.kernel import Simulator
from comfort_irl.sim.observation import IDX_TRACK, IDX_WHEEL_SPIN, SENSOR_INDEX as SI
from comfort_irl.sim.vehicle import GRAVITY

sys.path.insert(0, str(Path(__file__).parents[1]))
from float_bounds import gamma  # noqa: E402

HALF = 6.0


def drive(sim, steps, steer_fn=None, target=80.0):
    """Step with the built-in speed controller reading the observation; returns per-step logs."""
    o = sim.observe()
    log = []
    for _ in range(steps):
        a, b, g = speed_gear_control(o[:, SI["speedX"]], o[:, SI["rpm"]], o[:, SI["gear"]], target)
        sim.step(0.0 if steer_fn is None else steer_fn(o), a, b, g)
        o = sim.observe()
        log.append((sim.dist_raced.copy(), sim.lat_acc_g.copy(), o.copy(), sim.off_track.copy()))
        if sim.off_track.all() or sim.finished.all():
            break
    return log


@pytest.mark.parametrize("track", ["straight", "zcourse"])
def test_range_finders_on_the_axis_at_the_start_of_a_straight(track):
    sim = Simulator(track, num_cars=1)
    sim.reset(speed_kmh=80.0)
    o = sim.observe()[0]
    rays = o[IDX_TRACK]
    assert o[SI["trackPos"]] == 0.0 and o[SI["angle"]] == 0.0
    assert rays[0] == pytest.approx(HALF) and rays[18] == pytest.approx(HALF)  # -90, +90
    assert rays[3] == pytest.approx(HALF * math.sqrt(2)) and rays[15] == pytest.approx(HALF * math.sqrt(2))  # -45, +45
    assert rays[9] == pytest.approx(200.0)  # straight ahead, capped


def test_sign_conventions_of_trackpos_angle_and_finders():
    sim = Simulator("straight", num_cars=1)
    sim.reset(offset_m=3.0, yaw_rad=0.1, speed_kmh=50.0)  # left of the axis, nose pointing left
    o = sim.observe()[0]
    assert o[SI["trackPos"]] == pytest.approx(0.5)  # SCR: +1 is the left edge
    assert o[SI["angle"]] == pytest.approx(-0.1)  # track direction - car heading
    sim.reset(offset_m=3.0, yaw_rad=0.0, speed_kmh=50.0)
    o = sim.observe()[0]
    assert o[SI["track1"]] == pytest.approx(3.0)  # -90 deg looks LEFT
    assert o[SI["track19"]] == pytest.approx(9.0)  # +90 deg looks right


def test_custom_angles_and_off_track_reads_minus_one():
    angles = tuple(np.linspace(-90.0, 90.0, 19))
    sim = Simulator("straight", num_cars=2, track_angles_deg=angles)
    sim.reset([0], offset_m=0.0)
    sim.reset([1], offset_m=7.0)
    o = sim.observe()
    assert o[0, SI["track1"]] == pytest.approx(HALF)
    assert np.all(o[1, IDX_TRACK] == -1.0) and o[1, SI["trackPos"]] > 1.0


def test_constant_speed_on_a_straight_covers_v_t():
    sim = Simulator("straight", num_cars=1)
    sim.reset(speed_kmh=80.0)
    log = drive(sim, 250)  # 5 s
    speeds = np.array([row[2][0, SI["speedX"]] for row in log]) / 3.6
    dist = log[-1][0][0]
    # tol: quadrature: the kernel integrates v over 10 substeps a step, this sums each step's end
    # speed × dt; within a step v stays between its ends (no reversal within 20 ms), so they differ
    # by <= dt × the speeds' total variation; the float32 speedX one rounding each
    tv = np.abs(np.diff(np.r_[80.0 / 3.6, speeds])).sum()
    assert dist == pytest.approx(np.sum(speeds) * 0.02, rel=0.02 * tv / dist + gamma(2))  # tol: above
    # tol: physics: the speed controller's start transient (a dip to 79.35 km/h) and its hold of
    # 80 km/h: within 1 % here; 2 % of v·t
    assert dist == pytest.approx(80.0 / 3.6 * 5.0, rel=0.02)
    assert abs(log[-1][2][0, SI["trackPos"]]) < 1e-6  # no steering, no drift


def test_steady_state_on_the_constant_radius_curve_gives_v2_over_r():
    sim = Simulator("arc", num_cars=1)
    sim.reset(speed_kmh=80.0)
    log = drive(sim, 1200, lane_keeping_steer)
    d = np.array([row[0][0] for row in log])
    ay = np.array([row[1][0] for row in log])
    v = np.array([row[2][0, SI["speedX"]] for row in log]) / 3.6
    sel = (d > 200.0) & (d < 500.0)  # well inside the 628 m arc
    assert sel.sum() > 100
    expected = v[sel] ** 2 / 200.0 / GRAVITY
    # tol: physics: the car's path radius is R − d for the lane keeper's small offset d, its speed
    # and v̇_y wander a little; a_y = v²/R within 2 % (0.3 % seen)
    np.testing.assert_allclose(ay[sel], expected, rtol=0.02)
    # a left turn: right wheels run faster than left ones (TORCS order FR, FL, RR, RL)
    w = log[int(np.flatnonzero(sel)[50])][2][0, IDX_WHEEL_SPIN]
    assert w[0] > w[1] and w[2] > w[3]


def test_zero_steering_on_the_zcourse_leaves_left_before_300_m():
    sim = Simulator("zcourse", num_cars=1)
    sim.reset(speed_kmh=80.0)
    log = drive(sim, 2000)
    dist, _, obs, off = log[-1]
    assert off[0] and obs[0, SI["trackPos"]] > 1.0 and dist[0] < 300.0


def test_heave_is_physical():
    sim = Simulator("straight", num_cars=1)
    sim.reset(speed_kmh=0.0)
    z0 = sim.observe()[0, SI["z"]]
    log = drive(sim, 300)
    z = np.array([row[2][0, SI["z"]] for row in log])
    vz = np.array([row[2][0, SI["speedZ"]] for row in log])
    assert z0 == pytest.approx(0.25)
    assert z[-1] < z0 - 1e-5  # downforce compresses the springs as speed builds
    assert np.any(vz != 0.0)


def _accuracy_run(dt, start_kmh, noise, steps):
    sim = Simulator("zcourse", num_cars=1, physics_dt=dt)
    sim.reset(speed_kmh=start_kmh)
    rng = np.random.default_rng(0)
    rows = []
    o = sim.observe()
    for _ in range(steps):
        a, b, g = speed_gear_control(o[:, SI["speedX"]], o[:, SI["rpm"]], o[:, SI["gear"]], 80.0)
        sim.step(lane_keeping_steer(o) + noise * rng.uniform(-1.0, 1.0), a, b, g)
        o = sim.observe()
        rows.append((sim.x[0], sim.y[0], sim.lat_acc_g[0], o[0, SI["speedX"]]))
        if sim.off_track[0] or sim.finished[0]:
            break
    return np.array(rows)


@pytest.mark.parametrize(
    "start_kmh, noise, pos_m, ay_g, speed_kmh",
    [
        (80.0, 0.0, 0.005, 0.002, 0.01),  # the expert case: smooth lane keeping (measured 1.4 mm, 0.0008 g)
        (80.0, 0.2, 0.02, 0.03, 0.02),  # the baseline case: +-0.2 steering noise (4 mm, 0.017 g)
        (0.0, 0.0, 0.2, 0.005, 1.0),  # launch from rest (5 cm, 0.5 km/h: a gear shift one step apart)
    ],
)
def test_physics_step_matches_a_much_finer_step(start_kmh, noise, pos_m, ay_g, speed_kmh):
    """The default 2 ms step against 0.25 ms over the Z course (1300-1600 control steps)."""
    a = _accuracy_run(0.002, start_kmh, noise, 1600)
    b = _accuracy_run(0.00025, start_kmh, noise, 1600)
    n = min(len(a), len(b)) - 1
    assert abs(len(a) - len(b)) <= 2
    assert np.max(np.hypot(a[:n, 0] - b[:n, 0], a[:n, 1] - b[:n, 1])) < pos_m
    assert np.max(np.abs(a[:n, 2] - b[:n, 2])) < ay_g
    assert np.max(np.abs(a[:n, 3] - b[:n, 3])) < speed_kmh


def test_batch_equals_single_cars():
    """The same car alone or inside a batch of 67 (vector body and remainder of the loops)."""
    rng = np.random.default_rng(3)
    n = 67
    offs = rng.uniform(-2, 2, n)
    batch = Simulator("zcourse", num_cars=n)
    batch.reset(offset_m=offs, speed_kmh=80.0)
    steer = rng.uniform(-0.05, 0.05, (40, n))
    for k in range(40):
        o = batch.observe()
        a, b, g = speed_gear_control(o[:, 3], o[:, 2], o[:, 1], 80.0)
        batch.step(steer[k], a, b, g)
    for i in (0, 5, 66):
        one = Simulator("zcourse", num_cars=1)
        one.reset(offset_m=offs[i], speed_kmh=80.0)
        for k in range(40):
            o = one.observe()
            a, b, g = speed_gear_control(o[:, 3], o[:, 2], o[:, 1], 80.0)
            one.step(steer[k, i], a, b, g)
        np.testing.assert_array_equal(one.observe()[0], batch.observe()[i])


def test_sliding_cars_equal_single_cars_too():
    """Steering large enough that the tyres slide (the magic formula's atan takes its 1/x branch,
    the division a vector body once did by an approximate reciprocal): still each car's bits alone."""
    rng = np.random.default_rng(3)
    n, steps = 67, 150
    offs = rng.uniform(-2, 2, n)
    batch = Simulator("zcourse", num_cars=n)
    batch.reset(offset_m=offs, speed_kmh=80.0)
    steer = rng.uniform(-0.6, 0.6, (steps, n))
    for k in range(steps):
        o = batch.observe()
        a, b, g = speed_gear_control(o[:, 3], o[:, 2], o[:, 1], 80.0)
        batch.step(steer[k], a, b, g)
    for i in range(0, n, 6):
        one = Simulator("zcourse", num_cars=1)
        one.reset(offset_m=offs[i], speed_kmh=80.0)
        for k in range(steps):
            o = one.observe()
            a, b, g = speed_gear_control(o[:, 3], o[:, 2], o[:, 1], 80.0)
            one.step(steer[k, i], a, b, g)
        np.testing.assert_array_equal(one.observe()[0], batch.observe()[i])


def test_reset_rejects_bad_steps():
    with pytest.raises(ValueError, match="multiple"):
        Simulator("straight", control_dt=0.02, physics_dt=0.003)


def test_parallel_batch_equals_single_cars():
    """A batch large enough for the threaded path gives each car what it gets alone."""
    from comfort_irl.sim.kernel import PARALLEL_MIN_CARS

    n = PARALLEL_MIN_CARS + 37
    rng = np.random.default_rng(5)
    offs = rng.uniform(-2, 2, n)
    batch = Simulator("zcourse", num_cars=n)
    assert batch.parallel or __import__("numba").config.NUMBA_NUM_THREADS == 1
    batch.reset(offset_m=offs, speed_kmh=80.0)
    steer = rng.uniform(-0.05, 0.05, (30, n))
    for k in range(30):
        o = batch.observe()
        a, b, g = speed_gear_control(o[:, 3], o[:, 2], o[:, 1], 80.0)
        batch.step(steer[k], a, b, g)
    for i in (0, 300, n - 1):
        one = Simulator("zcourse", num_cars=1)
        one.reset(offset_m=offs[i], speed_kmh=80.0)
        for k in range(30):
            o = one.observe()
            a, b, g = speed_gear_control(o[:, 3], o[:, 2], o[:, 1], 80.0)
            one.step(steer[k, i], a, b, g)
        np.testing.assert_array_equal(one.observe()[0], batch.observe()[i])
