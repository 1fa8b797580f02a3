"""The course library (issue 14): each shipped course's geometry against hand-computed values,
its centripetal floor, and a drive by the lane keeper that finishes it no lower than the floor."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from comfort_irl.sim.demo import drive_episode
from comfort_irl.sim.env import EnvConfig
from comfort_irl.sim.track import Track, available_tracks, centripetal_floor_g, load_track

sys.path.insert(0, str(Path(__file__).parents[1]))
from float_bounds import LIBM_ULPS, U64, gamma  # noqa: E402

# The geometry's float64 bounds below count n roundings, each on a quantity of at most M metres
# (or radians): |error| <= gamma(n, U64) M, a sin or cos counted as 2 LIBM_ULPS roundings.
TRIG = 2 * LIBM_ULPS

G = 9.80665
V80 = 80 / 3.6  # m/s
LIBRARY = ["bend_r150_left", "bend_r150_right", "bend_r300_left", "bend_r300_right", "bend_r500_left", "bend_r500_right",
           "lane_change", "multibend", "zcourse_narrow", "zcourse_wide"]


def test_the_library_is_shipped_and_every_course_starts_and_ends_straight():
    names = available_tracks()
    assert set(LIBRARY) <= set(names)
    for name in names:
        t = load_track(name)
        assert t.name == name  # the file's name field is its stem
        assert t.segments[0].kind == "straight" and t.segments[-1].kind == "straight", name


def test_zcourse_floor_by_hand():
    # v = 80 km/h = 22.222 m/s, R = 500 m: v^2 / R / g = 493.827 / 500 / 9.80665 = 0.100713 g
    t = load_track("zcourse")
    assert t.min_radius_m == 500.0
    assert t.centripetal_floor_g(80.0) == pytest.approx(0.100713, abs=5e-7)  # tol: 6 decimals: half a unit in the last place
    assert centripetal_floor_g("zcourse", 80.0) == t.centripetal_floor_g(80.0)
    assert centripetal_floor_g(t.source, 80.0) == t.centripetal_floor_g(80.0)  # by path
    # tol: v^2, so a quarter of the value printed to 6 decimals: a quarter of half a unit in its last place
    assert t.centripetal_floor_g(40.0) == pytest.approx(0.100713 / 4, abs=5e-7 / 4)


@pytest.mark.parametrize("radius, floor_g", [(150, 0.335709), (300, 0.167855), (500, 0.100713)])
def test_bends_both_ways(radius, floor_g):
    left, right = load_track(f"bend_r{radius}_left"), load_track(f"bend_r{radius}_right")
    for t in (left, right):
        assert t.min_radius_m == radius
        assert t.centripetal_floor_g(80.0) == pytest.approx(floor_g, abs=5e-7)  # tol: 6 decimals: half a unit
        assert t.length_m == pytest.approx(300 + radius * math.pi / 3)  # two 150 m straights and 60 deg
    s = np.linspace(0, left.length_m, 101)
    xl, yl, hl = left.pose_at(s)
    xr, yr, hr = right.pose_at(s)
    # mirror images about the x axis, exactly: a right bend differs only in sigma = -1, and every
    # operation commutes with a sign flip (round to nearest is symmetric; sin is odd and cos
    # even in libm and in NumPy's SIMD loops: baseline, AVX2 and AVX-512 alike)
    np.testing.assert_array_equal(xl, xr)
    np.testing.assert_array_equal(yl, -yr)
    assert float(hl[-1]) == pytest.approx(math.pi / 3) and float(hr[-1]) == pytest.approx(-math.pi / 3)


def test_no_arcs_no_floor():
    t = load_track("straight")
    assert t.min_radius_m is None and t.centripetal_floor_g(80.0) == 0.0


def test_lane_change_shifts_the_road_and_comes_back():
    t = load_track("lane_change")
    r, a = 250.0, math.radians(7.0)
    shift = 2 * r * (1 - math.cos(a))  # 3.727 m over 2 r sin a = 60.9 m
    assert shift == pytest.approx(3.7269, abs=5e-5)  # tol: 4 decimals: half a unit in the last place
    s_mid = 150 + 2 * r * a + 12.5  # the middle of the 25 m straight
    x, y, h = t.pose_at(s_mid)
    # the two arcs turn by +q and −q, the same float: the heading is 0 exactly.
    # tol: y: 2 arcs × 2 (r cos h: TRIG + 1, the sum: 1) = 4 (TRIG + 2) roundings on <= 504 m in the
    # chain, shift's cos and product TRIG + 1, and q = L/r vs a: 2 roundings of a times ∂y/∂a·a = 7.5 m
    assert float(y) == pytest.approx(shift, abs=gamma(4 * (TRIG + 2) + TRIG + 3, U64) * 504) and float(h) == 0.0
    # tol: x: the chain's 2 (r sin q: TRIG + 1, sum: 1), s and u's 5 additions, x + u; the hand
    # value's sin, product and two sums; q vs a 2 more; every quantity <= 224 m
    assert float(x) == pytest.approx(150 + 2 * r * math.sin(a) + 12.5, abs=gamma(2 * (TRIG + 2) + 6 + TRIG + 3 + 2, U64) * 224)
    x_end, y_end, h_end = t.pose_at(t.length_m)
    # heading q, 0, −q, 0: exactly 0.
    # tol: y: 4 arcs × 2 (r cos h and its sum) on <= 504 m
    assert float(y_end) == pytest.approx(0.0, abs=gamma(8 * (TRIG + 2), U64) * 504) and float(h_end) == 0.0
    assert t.min_radius_m == r


def test_multibend_is_long_and_returns_to_its_heading():
    t = load_track("multibend")
    assert t.length_m == pytest.approx(2000.0)
    arcs = [s for s in t.segments if s.kind == "arc"]
    assert len(arcs) == 6 and {s.direction for s in arcs} == {"left", "right"}
    assert len({s.radius_m for s in arcs}) == 6 and t.min_radius_m == 250.0
    # tol: the six turns add up to 0 deg; each q = (r·radians(θ))/r is within 4 roundings of
    # θ rad <= 0.873 (π/180, ×θ, ×r, /r), and the heading's 6 sums are <= 0.70 rad
    assert float(t.pose_at(t.length_m)[2]) == pytest.approx(0.0, abs=gamma(6 * 4 + 6, U64) * 0.873)


def test_width_variants_share_zcourse_centreline():
    z = load_track("zcourse")
    s = np.linspace(-10, 610, 63)
    for name, width in (("zcourse_narrow", 8.0), ("zcourse_wide", 16.0)):
        t = load_track(name)
        assert t.width_m == width
        # the width changes the edge pieces only: the centreline tables and poses are the same bits
        np.testing.assert_array_equal(np.array(t.pose_at(s)), np.array(z.pose_at(s)))


@pytest.mark.parametrize("name", LIBRARY)
def test_the_lane_keeper_finishes_each_course_no_lower_than_its_floor(name):
    """The lane keeper at the pipeline's 80 km/h: finishes, and its max |a_y| lies between the
    floor v^2/R_min (no car that follows the road can do less) and 15 % above it."""
    t: Track = load_track(name)
    speed = EnvConfig().target_speed_kmh
    steps = math.ceil(1.5 * t.length_m / (speed / 3.6) / EnvConfig().control_dt)
    ep = drive_episode(EnvConfig(track=name, max_episode_steps=steps))
    assert bool(ep["success"]) and ep["distRaced"][-1] >= t.length_m
    peak = float(np.max(np.abs(ep["lat_acc_g"])))
    floor = t.centripetal_floor_g(speed)
    assert 0.99 * floor <= peak <= 1.15 * floor, (peak, floor)
