"""Track export, race file and install errors without TORCS (default test run)."""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from comfort_irl.sim.track import load_track
from comfort_irl.torcs.install import TorcsError, load_install, robot_xml
from comfort_irl.torcs.race import race_xml
from comfort_irl.torcs.trackxml import (LEAD_IN_M, RUNOFF_M, TrackExportError, closed_layout, export_track,
                                        track_xml)

sys.path.insert(0, str(Path(__file__).parents[1]))
from float_bounds import LIBM_ULPS, U64, gamma  # noqa: E402


def end_pose(segments):
    """Integrate TORCS segments from (0, 0) heading 0: straights and circular arcs."""
    x = y = h = 0.0
    for s in segments:
        if s.kind == "str":
            x, y = x + s.length_m * math.cos(h), y + s.length_m * math.sin(h)
        else:
            sign = 1.0 if s.kind == "lft" else -1.0
            a = math.radians(s.arc_deg) * sign
            cx, cy = x - sign * s.radius_m * math.sin(h), y + sign * s.radius_m * math.cos(h)
            h += a
            x, y = cx + sign * s.radius_m * math.sin(h), cy - sign * s.radius_m * math.cos(h)
    return x, y, math.remainder(h, 2 * math.pi)


@pytest.mark.parametrize("name", ["zcourse", "arc", "straight"])
def test_the_loop_closes_and_keeps_the_course(name):
    track = load_track(name)
    layout = closed_layout(track)
    x, y, h = end_pose(layout.segments)
    assert abs(x) < 1e-6 and abs(y) < 1e-6 and abs(h) < 1e-9  # back at the start line, heading 0
    course = [s for s in layout.segments if s.part == "course"]
    assert len(course) == len(track.segments)
    # the same lengths (an arc's r·radians(θ), as the TOML parser computes it) summed in the same order
    assert sum(s.arc_length_m for s in course) == track.length_m
    assert layout.segments[len(course)].length_m == RUNOFF_M and layout.segments[-1].length_m >= LEAD_IN_M
    # the course's end pose in TORCS is the TOML's
    xe, ye, he = end_pose(course)
    tx, ty, th = track.pose_at([track.length_m])
    # tol: float64: end_pose (turns of radians(θ), from 0) and the track's table (turns of
    # (r·radians θ)/r, from −300 m) integrate the same segments: each side 2 (sin/cos + 3) roundings
    # a segment, a sin or cos 2 LIBM_ULPS, each on <= M = the course length plus its radii (every
    # coordinate, every R·angle); the heading 4 roundings a segment a side, on <= 2π
    n, M = len(course), track.length_m + sum(g.radius_m for g in track.segments if g.kind == "arc")
    e_xy, e_h = gamma(2 * n * 2 * (2 * LIBM_ULPS + 3), U64) * M, gamma(8 * n, U64) * 2 * math.pi
    assert (xe, ye) == pytest.approx((float(tx[0]), float(ty[0])), rel=0, abs=e_xy) and he == pytest.approx(float(th[0]), rel=0, abs=e_h)  # tol: above
    assert layout.loop_length_m == pytest.approx(sum(s.arc_length_m for s in layout.segments))


def test_straight_loop_by_hand():
    """straight: 600 + 300 m, a half circle R 200 m back, 1000 m back to x = -200, a half circle
    R 200 m, 200 m lead-in: 2300 + 400 pi m."""
    layout = closed_layout(load_track("straight"))
    assert [(s.kind, round(s.arc_length_m, 6)) for s in layout.segments] == [
        ("str", 600.0), ("str", 300.0), ("lft", round(200 * math.pi, 6)), ("str", 1100.0),
        ("lft", round(200 * math.pi, 6)), ("str", 200.0)]
    assert layout.loop_length_m == pytest.approx(2200.0 + 400.0 * math.pi)


def test_a_course_that_cannot_be_closed_is_refused(tmp_path):
    p = tmp_path / "hook.toml"
    p.write_text('name = "hook"\nwidth_m = 12.0\n[[segments]]\ntype = "arc"\ndirection = "right"\n'
                 'radius_m = 100.0\nangle_deg = 180.0\n')
    with pytest.raises(TrackExportError, match="hook.*no room to close"):
        closed_layout(load_track(p))


def test_track_and_race_files_are_xml(tmp_path):
    path, layout = export_track("zcourse", tmp_path)
    assert path == tmp_path / "tracks" / "comfort" / "zcourse" / "zcourse.xml"
    text = path.read_text().replace("&default-surfaces;", "")
    root = ET.fromstring(text.split("]>", 1)[1])
    segs = root.find("./section[@name='Main Track']/section[@name='Track Segments']")
    assert len(segs) == len(layout.segments)
    widths = root.findall("./section[@name='Main Track']/attnum[@name='width']")
    assert widths[0].get("val") == "12"
    race = ET.fromstring(race_xml("zcourse", 3).split("\n", 2)[2])
    drivers = race.findall("./section[@name='Drivers']/section")
    assert [d.find("attstr").get("val") for d in drivers] == ["comfort_scr"] * 3
    assert [d.find("attnum").get("val") for d in drivers] == ["0", "1", "2"]
    with pytest.raises(ValueError, match="1..10"):
        race_xml("zcourse", 11)
    robots = ET.fromstring(robot_xml(2).split("\n", 2)[2]).findall(".//section[@name='index']/section")
    assert [r.find("attstr[@name='car name']").get("val") for r in robots] == ["car1-trb1"] * 2
    assert track_xml(layout).count('<section name="') >= len(layout.segments)


def test_a_missing_build_names_the_command(tmp_path):
    with pytest.raises(TorcsError, match="comfort-irl torcs build --dir"):
        load_install(tmp_path / "nothing")


def test_cli_errors_are_one_line(tmp_path, capsys):
    from comfort_irl.cli import main

    assert main(["torcs", "serve", "--cars", "11", "--dir", str(tmp_path)]) == 2
    assert "--cars: expected 1..10" in capsys.readouterr().err
    assert main(["torcs", "export-track", "zcourse", "--dir", str(tmp_path / "none")]) == 2
    assert "comfort-irl torcs build --dir" in capsys.readouterr().err
