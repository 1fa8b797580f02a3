"""The course library (issue 14): each shipped course's geometry against hand-computed values,
its centripetal floor, and a drive by the lane keeper that finishes it no lower than the floor."""

import math

import numpy as np
import pytest

from comfort_irl.sim.demo import drive_episode
from comfort_irl.sim.env import EnvConfig
from comfort_irl.sim.track import Track, available_tracks, centripetal_floor_g, load_track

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
    assert t.centripetal_floor_g(80.0) == pytest.approx(0.100713, abs=1e-6)
    assert centripetal_floor_g("zcourse", 80.0) == t.centripetal_floor_g(80.0)
    assert centripetal_floor_g(t.source, 80.0) == t.centripetal_floor_g(80.0)  # by path
    assert t.centripetal_floor_g(40.0) == pytest.approx(0.100713 / 4, abs=1e-6)  # v^2


@pytest.mark.parametrize("radius, floor_g", [(150, 0.335709), (300, 0.167855), (500, 0.100713)])
def test_bends_both_ways(radius, floor_g):
    left, right = load_track(f"bend_r{radius}_left"), load_track(f"bend_r{radius}_right")
    for t in (left, right):
        assert t.min_radius_m == radius
        assert t.centripetal_floor_g(80.0) == pytest.approx(floor_g, abs=1e-6)
        assert t.length_m == pytest.approx(300 + radius * math.pi / 3)  # two 150 m straights and 60 deg
    s = np.linspace(0, left.length_m, 101)
    xl, yl, hl = left.pose_at(s)
    xr, yr, hr = right.pose_at(s)
    np.testing.assert_allclose(xl, xr, atol=1e-9)  # mirror images about the x axis
    np.testing.assert_allclose(yl, -yr, atol=1e-9)
    assert float(hl[-1]) == pytest.approx(math.pi / 3) and float(hr[-1]) == pytest.approx(-math.pi / 3)


def test_no_arcs_no_floor():
    t = load_track("straight")
    assert t.min_radius_m is None and t.centripetal_floor_g(80.0) == 0.0


def test_lane_change_shifts_the_road_and_comes_back():
    t = load_track("lane_change")
    r, a = 250.0, math.radians(7.0)
    shift = 2 * r * (1 - math.cos(a))  # 3.727 m over 2 r sin a = 60.9 m
    assert shift == pytest.approx(3.7269, abs=1e-4)
    s_mid = 150 + 2 * r * a + 12.5  # the middle of the 25 m straight
    x, y, h = t.pose_at(s_mid)
    assert float(y) == pytest.approx(shift, abs=1e-9) and float(h) == pytest.approx(0.0, abs=1e-12)
    assert float(x) == pytest.approx(150 + 2 * r * math.sin(a) + 12.5, abs=1e-9)
    x_end, y_end, h_end = t.pose_at(t.length_m)
    assert float(y_end) == pytest.approx(0.0, abs=1e-9) and float(h_end) == pytest.approx(0.0, abs=1e-12)
    assert t.min_radius_m == r


def test_multibend_is_long_and_returns_to_its_heading():
    t = load_track("multibend")
    assert t.length_m == pytest.approx(2000.0)
    arcs = [s for s in t.segments if s.kind == "arc"]
    assert len(arcs) == 6 and {s.direction for s in arcs} == {"left", "right"}
    assert len({s.radius_m for s in arcs}) == 6 and t.min_radius_m == 250.0
    assert float(t.pose_at(t.length_m)[2]) == pytest.approx(0.0, abs=1e-12)


def test_width_variants_share_zcourse_centreline():
    z = load_track("zcourse")
    s = np.linspace(-10, 610, 63)
    for name, width in (("zcourse_narrow", 8.0), ("zcourse_wide", 16.0)):
        t = load_track(name)
        assert t.width_m == width
        np.testing.assert_allclose(np.array(t.pose_at(s)), np.array(z.pose_at(s)), atol=1e-12)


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
