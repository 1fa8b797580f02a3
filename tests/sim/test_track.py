"""Track files: shipped layouts, geometry round trips, and the errors of invalid files."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from comfort_irl.sim.track import TrackError, available_tracks, load_track

sys.path.insert(0, str(Path(__file__).parents[1]))
from float_bounds import LIBM_ULPS, U64, gamma  # noqa: E402


def test_zcourse_is_the_spec_course():
    t = load_track("zcourse")
    assert t.width_m == 12.0
    assert t.length_m == pytest.approx(600.0)
    kinds = [(s.kind, s.direction) for s in t.segments]
    assert kinds == [("straight", ""), ("arc", "right"), ("straight", ""), ("arc", "left"), ("straight", "")]
    assert t.segments[0].length_m == 150.0 and t.segments[-1].length_m == 150.0
    assert t.segments[1].radius_m == 500.0 and t.segments[1].angle_deg == 8.0
    # back to the original heading at the end: the two arcs turn by −q and +q, one float, so exactly
    _, _, h = t.pose_at(t.length_m)
    assert float(h) == 0.0


def test_shipped_tracks_include_a_constant_radius_layout():
    names = available_tracks()
    assert {"zcourse", "arc"} <= set(names)
    arc = load_track("arc")
    assert any(s.kind == "arc" and s.radius_m == 200.0 for s in arc.segments)


@pytest.mark.parametrize("name", ["zcourse", "arc", "straight"])
def test_pose_and_frenet_round_trip(name):
    t = load_track(name)
    s = np.linspace(-50.0, t.length_m + 50.0, 301)
    d = np.linspace(-5.5, 5.5, 301)
    x, y, h = t.pose_at(s, d)
    s2, d2, h2 = t.frenet(x, y)
    # tol: float64: both directions use the same segment table (its own roundings cancel); pose_at
    # and frenet round about 24 times plus 4 sin/cos/atan2/hypot (2 LIBM_ULPS each), each on a
    # coordinate (<= max |x|, |y|, |s|) or on an angle <= 2π that s and d see times R:
    # gamma(64) M, M = 2π R_max + the largest coordinate
    radii = [g.radius_m for g in t.segments if g.kind == "arc"]
    M = 2 * math.pi * max(radii, default=0.0) + np.abs(np.r_[x, y, s]).max()
    np.testing.assert_allclose(s2, s, rtol=0, atol=gamma(64, U64) * M)  # tol: above
    np.testing.assert_allclose(d2, d, rtol=0, atol=gamma(64, U64) * M)  # tol: above
    # tol: the heading error (<= gamma(64) 2π, ~1e-13) has cos 1 − 1e-26: only cos's LIBM_ULPS
    # ulps of 1 are left (2^-53 each below 1, 2^-52 above)
    np.testing.assert_allclose(np.cos(h2 - h), 1.0, rtol=0, atol=2 * LIBM_ULPS * U64)


def test_load_by_path_equals_load_by_name(tmp_path):
    src = load_track("zcourse").source
    t = load_track(src)
    assert t.name == "zcourse" and t.length_m == pytest.approx(600.0)


def _write(tmp_path, body, name="bad.toml"):
    p = tmp_path / name
    p.write_text(body)
    return p


GOOD_STRAIGHT = '[[segments]]\ntype = "straight"\nlength_m = 100.0\n'


@pytest.mark.parametrize(
    "segment, field",
    [
        ('type = "spiral"\nlength_m = 10.0', "type"),
        ('type = "straight"\nlength_m = 0.0', "length_m"),
        ('type = "straight"\nlength_m = -5.0', "length_m"),
        ('type = "arc"\ndirection = "left"\nradius_m = 0.0\nangle_deg = 10.0', "radius_m"),
        ('type = "arc"\ndirection = "left"\nradius_m = -100.0\nangle_deg = 10.0', "radius_m"),
        ('type = "arc"\ndirection = "left"\nradius_m = 100.0\nangle_deg = 0.0', "angle_deg"),
        ('type = "arc"\ndirection = "up"\nradius_m = 100.0\nangle_deg = 10.0', "direction"),
        ('type = "arc"\ndirection = "left"\nangle_deg = 10.0', "radius_m"),
    ],
)
def test_invalid_segment_names_file_index_and_field(tmp_path, segment, field):
    p = _write(tmp_path, f"width_m = 12.0\n{GOOD_STRAIGHT}\n[[segments]]\n{segment}\n")
    with pytest.raises(TrackError) as err:
        load_track(p)
    msg = str(err.value)
    assert str(p) in msg and "segment 1" in msg and f"'{field}'" in msg


def test_missing_width_is_an_error(tmp_path):
    p = _write(tmp_path, GOOD_STRAIGHT)
    with pytest.raises(TrackError, match=r"bad\.toml.*'width_m' is missing"):
        load_track(p)


def test_track_error_is_a_value_error_and_unknown_name_lists_tracks():
    assert issubclass(TrackError, ValueError)
    with pytest.raises(TrackError, match="zcourse"):
        load_track("no_such_track")


def test_fill_needs_total_length(tmp_path):
    p = _write(tmp_path, 'width_m = 12.0\n[[segments]]\ntype = "straight"\nlength_m = "fill"\n')
    with pytest.raises(TrackError, match="segment 0.*total_length_m"):
        load_track(p)


def test_unsteered_line_leaves_the_zcourse_on_the_left_before_300_m():
    t = load_track("zcourse")
    xs = np.linspace(0.0, 400.0, 4001)
    s, d, _ = t.frenet(xs, np.zeros_like(xs))
    first_out = np.argmax(np.abs(d) > t.half_width_m)
    assert d[first_out] > 0 and s[first_out] < 300.0
    assert math.isclose(t.half_width_m, 6.0)
