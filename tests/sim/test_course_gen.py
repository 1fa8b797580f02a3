"""The seeded course generator: same seed, same bytes; the loader accepts every course; the
bounds hold on the segments and on the built geometry; contradictory bounds name the bound."""

import math
import tomllib

import numpy as np
import pytest

from comfort_irl.sim.course_gen import CourseBounds, CourseBoundsError, generate_course
from comfort_irl.sim.track import TrackError, load_track, track_from_toml

SEEDS = range(12)
TIGHT = dict(length_m=2500.0, min_radius_m=60.0, max_radius_m=120.0, min_angle_deg=20.0, max_angle_deg=80.0,
             min_straight_m=20.0, max_straight_m=40.0, max_heading_deg=85.0, width_m=16.0)


def test_same_seed_same_bytes_other_seed_other_course():
    assert generate_course(7) == generate_course(7)
    assert generate_course(7, **TIGHT) == generate_course(7, **TIGHT)
    assert generate_course(7) != generate_course(8)
    assert generate_course(7) != generate_course(7, length_m=1200.0)


def test_seed_3_is_pinned():
    """The draws are numpy's PCG64 stream from the seed; a change of algorithm shows here."""
    segs = tomllib.loads(generate_course(3))["segments"]
    assert segs[0] == {"type": "straight", "length_m": 150.0}
    assert segs[1] == {"type": "arc", "direction": "right", "radius_m": 360.0, "angle_deg": 14.47}
    assert segs[-1] == {"type": "straight", "length_m": "fill"}


def test_written_file_loads_like_the_text(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text(generate_course(5, name="five"))
    t = load_track(p)
    assert t.name == "five" and t.length_m == pytest.approx(1000.0)
    assert track_from_toml(generate_course(5, name="five")).segments == t.segments


def _check_bounds(t, b: CourseBounds):
    seg = t.segments
    assert t.width_m == b.width_m
    assert abs(t.length_m - b.length_m) < 1e-6
    assert seg[0].kind == "straight" and seg[0].length_m == pytest.approx(b.lead_in_m)
    assert seg[-1].kind == "straight" and seg[-1].length_m >= b.lead_out_m - 1e-9
    for a, c in zip(seg, seg[1:]):
        assert not (a.kind == c.kind == "straight")  # straights are merged, never back to back
    for s in seg[1:-1]:
        if s.kind == "arc":
            assert b.min_radius_m <= s.radius_m <= b.max_radius_m
            assert b.min_angle_deg <= s.angle_deg <= b.max_angle_deg
        else:
            assert b.min_straight_m <= s.length_m <= b.max_straight_m
    # the built geometry: curvature |dh/ds| <= 1 / min_radius, heading within +-max_heading
    step = 0.25
    s = np.arange(0.0, t.length_m, step)
    x, y, h = t.pose_at(s)
    h = np.unwrap(h)
    assert np.max(np.abs(np.diff(h))) / step <= 1.0 / b.min_radius_m * (1 + 1e-9)
    assert np.max(np.abs(h)) <= math.radians(b.max_heading_deg) + 1e-9
    assert np.all(np.diff(x) > 0)  # forward along x only
    # clearance: points more than 3 widths apart along the road are more than a width apart
    xs, ys = x[::8], y[::8]
    d = np.hypot(xs[:, None] - xs[None, :], ys[:, None] - ys[None, :])
    far = np.abs(s[::8][:, None] - s[::8][None, :]) > 3 * b.width_m
    assert d[far].min() > b.width_m


@pytest.mark.parametrize("bounds", [{}, TIGHT], ids=["default", "tight"])
def test_every_seed_loads_and_keeps_its_bounds(bounds):
    b = CourseBounds(**bounds)
    arcs = 0
    for seed in SEEDS:
        t = track_from_toml(generate_course(seed, **bounds), source=f"seed {seed}")
        _check_bounds(t, b)
        assert any(s.kind == "arc" for s in t.segments)
        arcs += sum(s.kind == "arc" for s in t.segments)
        if t.min_radius_m is not None:
            assert t.centripetal_floor_g(80.0) <= (80 / 3.6) ** 2 / b.min_radius_m / 9.80665
    assert arcs >= len(SEEDS)  # every course bends


@pytest.mark.parametrize("bounds, field", [
    ({"min_radius_m": 5.0}, "min_radius_m"),          # below the width
    ({"min_radius_m": 900.0, "max_radius_m": 800.0}, "min_radius_m"),
    ({"max_angle_deg": 70.0}, "max_angle_deg"),      # above max_heading_deg
    ({"max_heading_deg": 90.0}, "max_heading_deg"),
    ({"length_m": 250.0}, "length_m"),                # shorter than the two lead straights
    ({"length_m": 310.0}, "length_m"),                # 10 m left for an arc of 5 deg at R 1000 m (87 m)
    ({"width_m": -1.0}, "width_m"),
    ({"lead_in_m": float("nan")}, "lead_in_m"),
])
def test_contradictory_bounds_name_the_bound(bounds, field):
    with pytest.raises(CourseBoundsError, match=field) as exc:
        generate_course(0, **bounds)
    assert exc.value.field == field


def test_bad_seed_and_unknown_bound():
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        generate_course(-1)
    with pytest.raises(TypeError, match="radius"):
        generate_course(0, radius=3.0)


def test_track_from_toml_names_its_source():
    with pytest.raises(TrackError, match="mine: field 'width_m' is missing"):
        track_from_toml('[[segments]]\ntype = "straight"\nlength_m = 10.0\n', source="mine")
    with pytest.raises(TrackError, match="mine: invalid TOML"):
        track_from_toml("width_m = ", source="mine")
