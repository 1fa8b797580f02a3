"""Seeded random courses within curvature and length bounds, written as track TOML.

``generate_course(seed, length_m=..., min_radius_m=..., ...)`` returns the text of a track file
(the format of ``track.py``) that ``load_track`` accepts. The same seed and bounds give the
same bytes: the draws come from ``numpy.random.default_rng(seed)`` (PCG64, the same stream on
every platform) and every number is rounded before it is used or written.

The course: a lead-in straight (the env starts a car at s = 0 aligned with the road at the
target speed, so the first piece must be straight), then arcs with straights between them,
then a lead-out straight that ends the course (``length_m = "fill"`` with ``total_length_m``,
so the length is exact). Each arc's radius is drawn uniformly in [min_radius_m, max_radius_m]
and its angle in [min_angle_deg, max_angle_deg], its direction at random unless that would
turn the heading beyond ±max_heading_deg of the start's, when it turns the other way. With
|heading| < 90° the centreline only moves forward along x, and with radii above the width the
road cannot come back near itself (the tests check the clearance on the built geometry).
The last arc is shortened to fit when at least min_angle_deg of it fits; the bounds must leave
room for one arc of min_angle_deg at max_radius_m, so every course bends.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np

__all__ = ["CourseBounds", "CourseBoundsError", "generate_course", "generate_segments"]


class CourseBoundsError(ValueError):
    """A bound is out of range or contradicts another; ``field`` names the bound."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"course bounds: {field} {message}")
        self.field = field


@dataclasses.dataclass(frozen=True)
class CourseBounds:
    """The bounds of a generated course; lengths in m, angles in degrees."""

    length_m: float = 1000.0
    min_radius_m: float = 300.0
    max_radius_m: float = 1000.0
    min_angle_deg: float = 5.0
    max_angle_deg: float = 45.0
    min_straight_m: float = 20.0
    max_straight_m: float = 150.0
    max_heading_deg: float = 60.0
    width_m: float = 12.0
    lead_in_m: float = 150.0
    lead_out_m: float = 150.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise CourseBoundsError(f.name, f"must be a finite number > 0, got {v!r}")
        self._order("min_radius_m", "max_radius_m")
        self._order("min_angle_deg", "max_angle_deg")
        self._order("min_straight_m", "max_straight_m")
        if self.min_radius_m <= self.width_m:
            raise CourseBoundsError("min_radius_m", f"must exceed width_m ({self.width_m}), got {self.min_radius_m}")
        if self.max_heading_deg >= 90.0:
            raise CourseBoundsError("max_heading_deg", f"must be < 90, got {self.max_heading_deg}")
        if self.max_angle_deg > self.max_heading_deg:
            raise CourseBoundsError("max_angle_deg", f"must be <= max_heading_deg ({self.max_heading_deg}), "
                                                    f"got {self.max_angle_deg}")
        if self.length_m < self.lead_in_m + self.lead_out_m:
            raise CourseBoundsError("length_m", f"must be >= lead_in_m + lead_out_m ({self.lead_in_m + self.lead_out_m}), "
                                               f"got {self.length_m}")
        least_arc = self.max_radius_m * math.radians(self.min_angle_deg)
        if self.length_m - self.lead_in_m - self.lead_out_m < least_arc:
            raise CourseBoundsError("length_m", f"leaves {self.length_m - self.lead_in_m - self.lead_out_m:g} m between the lead "
                                                f"straights, less than one arc of min_angle_deg at max_radius_m ({least_arc:.1f} m); "
                                                f"got {self.length_m}")

    def _order(self, lo: str, hi: str) -> None:
        if getattr(self, lo) > getattr(self, hi):
            raise CourseBoundsError(lo, f"must be <= {hi} ({getattr(self, hi)}), got {getattr(self, lo)}")


def _round_in(x: float, lo: float, hi: float, digits: int) -> float:
    return min(max(round(x, digits), lo), hi)


def generate_segments(seed: int, bounds: CourseBounds) -> list[dict]:
    """The segments of course ``seed`` as the track file's tables; the last straight's length
    is ``"fill"`` (the rest of ``bounds.length_m``)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    b = bounds
    rng = np.random.default_rng(int(seed))
    middle = b.length_m - b.lead_in_m - b.lead_out_m
    segs: list[dict] = [{"type": "straight", "length_m": round(b.lead_in_m, 1)}]
    used, heading = 0.0, 0.0
    while True:
        radius = _round_in(rng.uniform(b.min_radius_m, b.max_radius_m), b.min_radius_m, b.max_radius_m, 1)
        angle = _round_in(rng.uniform(b.min_angle_deg, b.max_angle_deg), b.min_angle_deg, b.max_angle_deg, 2)
        turn = 1.0 if rng.random() < 0.5 else -1.0
        if abs(heading + turn * angle) > b.max_heading_deg:
            turn = -turn  # |heading| <= max_heading and angle <= max_heading: the other way fits
        room_deg = math.floor(math.degrees((middle - used) / radius) * 100.0) / 100.0
        angle = min(angle, room_deg)
        if angle < b.min_angle_deg:
            break
        segs.append({"type": "arc", "direction": "left" if turn > 0 else "right", "radius_m": radius, "angle_deg": angle})
        used += radius * math.radians(angle)
        heading += turn * angle
        straight = _round_in(rng.uniform(b.min_straight_m, b.max_straight_m), b.min_straight_m, b.max_straight_m, 1)
        if used + straight >= middle:
            break
        segs.append({"type": "straight", "length_m": straight})
        used += straight
    if segs[-1]["type"] == "straight":
        segs.pop()  # the lead-out absorbs it (the bounds leave room for one arc: never the lead-in)
    segs.append({"type": "straight", "length_m": "fill"})
    return segs


def _num(x: float) -> str:
    return repr(float(x))


def generate_course(seed: int, *, name: str | None = None, **bounds: float) -> str:
    """The TOML text of random course ``seed`` within ``CourseBounds(**bounds)``.

    Raises ValueError naming the bound for bounds that contradict each other or a bad seed.
    """
    b = CourseBounds(**bounds)
    segs = generate_segments(seed, b)
    name = name or f"generated_seed{seed}"
    radii = [s["radius_m"] for s in segs if s["type"] == "arc"]
    lines = [
        f"# Generated by comfort_irl.sim.course_gen, seed {seed}; the same seed and bounds give this file again.",
        "# Bounds: " + ", ".join(f"{f.name} = {getattr(b, f.name):g}" for f in dataclasses.fields(b)),
        f"name = {json.dumps(name)}",  # a TOML basic string: JSON's escapes
        f'description = "random course, seed {seed}: {len(radii)} arcs, R = '
        + (f'{min(radii):g} to {max(radii):g} m' if radii else 'none') + f', {b.length_m:g} m"',
        f"width_m = {_num(b.width_m)}",
        f"total_length_m = {_num(b.length_m)}  # the last straight takes what is left",
    ]
    for s in segs:
        lines.append("")
        lines.append("[[segments]]")
        lines.append(f'type = "{s["type"]}"')
        if s["type"] == "straight":
            lines.append('length_m = "fill"' if s["length_m"] == "fill" else f"length_m = {_num(s['length_m'])}")
        else:
            lines.append(f'direction = "{s["direction"]}"')
            lines.append(f"radius_m = {_num(s['radius_m'])}")
            lines.append(f"angle_deg = {_num(s['angle_deg'])}")
    return "\n".join(lines) + "\n"
