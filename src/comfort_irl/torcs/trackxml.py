"""A TOML track (``comfort_irl.sim.track``) as a TORCS 1.3.7 track: the XML its track loader reads.

TORCS tracks are loops; the project's courses are open. The export closes a course so that an
episode never reaches the closing part (:func:`closed_layout`):

1. the course's segments, from the start line (TORCS's s = 0 is the course's s = 0);
2. a run-off straight of ``RUNOFF_M`` (300 m, as the built-in track's run-off: the range finders
   look 200 m ahead, and the episode ends at the course end, ``distRaced`` = course length);
3. a left arc (radius ``RETURN_RADIUS_M``) that turns the heading to pi (back), a straight back,
   a left half circle that brings the road onto the start line's axis at heading 0, and the
   lead-in straight (at least ``LEAD_IN_M``) that ends at the start line; the grid stands on it.

The return road runs about 2 x ``RETURN_RADIUS_M`` (400 m) to the left of a straight course,
beyond the 200 m range of the range finders, which also stop at the first road edge they meet.
A course whose end and heading leave no room for this (it ends facing back, to the right of its
start axis) is refused with a :class:`TrackExportError` naming the track.

The road has the TOML's width and an asphalt surface; beside it lie 30 m of grass on each side
and a wall (a car that leaves the road fails the episode anyway), flat (z = 0), no pits; the
file is in TORCS's version 4 track format. The geometry is
exact: TORCS's straights and circular arcs are the TOML's (lengths, radii, angles).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from xml.sax.saxutils import quoteattr

from ..io import atomic_write_text
from ..sim.track import Track, load_track

__all__ = ["TrackExportError", "TorcsSegment", "ClosedLayout", "closed_layout", "track_xml", "export_track",
           "CATEGORY", "RUNOFF_M", "RETURN_RADIUS_M", "LEAD_IN_M"]

CATEGORY = "comfort"
"""TORCS track category (``tracks/comfort/NAME/NAME.xml``) of exported tracks."""
RUNOFF_M = 300.0
RETURN_RADIUS_M = 200.0
LEAD_IN_M = 200.0
SIDE_WIDTH_M = 30.0
_MIN_HALF_CIRCLE_R = 30.0


class TrackExportError(ValueError):
    """A track cannot be exported to TORCS; the message names the track and why."""


@dataclasses.dataclass(frozen=True)
class TorcsSegment:
    """One TORCS segment: kind "str", "lft" or "rgt"; length_m for straights; radius_m and
    arc_deg for arcs; part: "course", "runoff" or "return"."""

    name: str
    kind: str
    length_m: float = 0.0
    radius_m: float = 0.0
    arc_deg: float = 0.0
    part: str = "course"

    @property
    def arc_length_m(self) -> float:
        return self.length_m if self.kind == "str" else self.radius_m * math.radians(self.arc_deg)


@dataclasses.dataclass(frozen=True)
class ClosedLayout:
    """The closed loop: segments in TORCS order, the course length and the loop's length [m]."""

    name: str
    width_m: float
    segments: tuple[TorcsSegment, ...]
    course_length_m: float
    loop_length_m: float


def _end_pose(track: Track, extra_m: float) -> tuple[float, float, float]:
    x, y, h = track.pose_at([track.length_m + extra_m])
    return float(x[0]), float(y[0]), float(h[0])


def closed_layout(track: Track) -> ClosedLayout:
    """The course, its run-off and the return path that closes the loop (see the module doc)."""
    segs: list[TorcsSegment] = []
    for i, s in enumerate(track.segments):
        if s.kind == "straight":
            segs.append(TorcsSegment(f"c{i:02d}", "str", length_m=s.length_m))
        else:
            segs.append(TorcsSegment(f"c{i:02d}", "lft" if s.direction == "left" else "rgt",
                                     radius_m=s.radius_m, arc_deg=s.angle_deg))
    segs.append(TorcsSegment("runoff", "str", length_m=RUNOFF_M, part="runoff"))
    xe, ye, he = _end_pose(track, RUNOFF_M)  # the built-in track's run-off has the same pose
    he = math.remainder(he, 2 * math.pi)
    turn = math.pi - he  # left turn to heading pi, in [0, 2 pi)
    r1 = RETURN_RADIUS_M
    if turn > 1e-9:
        if 1 + math.cos(he) > 1e-6:  # make the return road at least 2 x RETURN_RADIUS_M to the left
            r1 = max(r1, (2 * RETURN_RADIUS_M - ye) / (1 + math.cos(he)))
        segs.append(TorcsSegment("turn back", "lft", radius_m=r1, arc_deg=math.degrees(turn), part="return"))
        cx, cy = xe - r1 * math.sin(he), ye + r1 * math.cos(he)
        x1, y1 = cx, cy + r1
    else:
        x1, y1 = xe, ye
    if y1 < 2 * _MIN_HALF_CIRCLE_R:
        raise TrackExportError(f"track {track.name!r}: its end (x={xe:.1f}, y={ye:.1f} m, heading "
                               f"{math.degrees(he):.1f} deg after the run-off) leaves no room to close the loop "
                               f"to the left of the start line (needs y >= {2 * _MIN_HALF_CIRCLE_R:.0f} m)")
    xa = min(x1, -LEAD_IN_M)
    if x1 - xa > 1e-6:
        segs.append(TorcsSegment("back", "str", length_m=x1 - xa, part="return"))
    segs.append(TorcsSegment("turn home", "lft", radius_m=y1 / 2, arc_deg=180.0, part="return"))
    segs.append(TorcsSegment("lead-in", "str", length_m=-xa, part="return"))
    loop = sum(s.arc_length_m for s in segs)
    return ClosedLayout(track.name, track.width_m, tuple(segs), track.length_m, loop)


def _num(name: str, value: float, unit: str = "") -> str:
    u = f' unit="{unit}"' if unit else ""
    return f'<attnum name="{name}"{u} val="{value:.9g}"/>'


def track_xml(layout: ClosedLayout, surfaces: str = "../../../data/tracks/surfaces.xml") -> str:
    """The TORCS track XML of a closed layout. ``surfaces``: path of TORCS's surfaces list,
    relative to the track file (tracks/CATEGORY/NAME/NAME.xml in the data dir)."""
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<!DOCTYPE params SYSTEM "../../../config/params.dtd" [\n<!ENTITY default-surfaces SYSTEM {quoteattr(surfaces)}>\n]>',
        f'<!-- written by comfort-irl from the track {layout.name!r}: course {layout.course_length_m:.3f} m, '
        f'loop {layout.loop_length_m:.3f} m; see comfort_irl.torcs.trackxml -->',
        f'<params name={quoteattr(layout.name)} type="trackdef" mode="mw">',
        '  <section name="Surfaces"><section name="List">&default-surfaces;</section></section>',
        '  <section name="Header">',
        f'    <attstr name="name" val={quoteattr(layout.name)}/>',
        f'    <attstr name="category" val="{CATEGORY}"/>',
        '    <attnum name="version" val="4"/>',
        '    <attstr name="author" val="comfort-irl"/>',
        f'    <attstr name="description" val={quoteattr(f"{layout.name}, course {layout.course_length_m:g} m, closed")}/>',
        '  </section>',
        '  <section name="Graphic"><attstr name="3d description" val="none.ac"/></section>',
        '  <section name="Main Track">',
        f'    {_num("width", layout.width_m, "m")}',
        '    <attstr name="surface" val="asphalt"/>',
        f'    {_num("profil steps length", 4.0, "m")}',
    ]
    for side in ("Left", "Right"):
        out += [f'    <section name="{side} Side">', f'      {_num("width", SIDE_WIDTH_M, "m")}',
                '      <attstr name="surface" val="grass"/>', '      <attstr name="banking type" val="level"/>',
                '    </section>',
                f'    <section name="{side} Barrier">', '      <attstr name="style" val="wall"/>',
                f'      {_num("height", 1.0, "m")}', f'      {_num("width", 0.5, "m")}',
                '      <attstr name="surface" val="barrier"/>', '    </section>']
    out += [
        '    <section name="Track Segments">',
    ]
    for i, s in enumerate(layout.segments):
        out.append(f'      <section name="{i:02d} {s.name}">')
        out.append(f'        <attstr name="type" val="{s.kind}"/>')
        if i == 0:
            out.append(f'        {_num("z start", 0.0, "m")}')
        if s.kind == "str":
            out.append(f'        {_num("lg", s.length_m, "m")}')
        else:
            out.append(f'        {_num("radius", s.radius_m, "m")}')
            out.append(f'        {_num("arc", s.arc_deg, "deg")}')
        out.append(f'        {_num("z end", 0.0, "m")}')
        out.append('      </section>')
    out += ['    </section>', '  </section>', '</params>', '']
    return "\n".join(out)


def export_track(track_name_or_path: str | Path, data_dir: str | Path) -> tuple[Path, ClosedLayout]:
    """Write ``tracks/comfort/NAME/NAME.xml`` under a TORCS data dir; returns (path, layout)."""
    track = load_track(track_name_or_path)
    layout = closed_layout(track)
    name = track.name
    if not name or any(c in name for c in "/\\ \t") or name.startswith("."):
        raise TrackExportError(f"track {track.source}: name {name!r} cannot name a TORCS track directory")
    path = Path(data_dir) / "tracks" / CATEGORY / name / f"{name}.xml"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, track_xml(layout))
    return path, layout
