"""Track geometry as data: straight and arc segments and a width, loaded from TOML.

A track file (``sim/tracks/NAME.toml``, or any path)::

    name = "zcourse"
    width_m = 12.0
    total_length_m = 600.0      # optional; needed when one straight has length_m = "fill"

    [[segments]]
    type = "straight"           # "straight": length_m > 0 (or "fill")
    length_m = 150.0

    [[segments]]
    type = "arc"                # "arc": radius_m > 0, angle_deg in (0, 360), direction
    direction = "right"         # "left" (counter-clockwise) or "right"
    radius_m = 500.0
    angle_deg = 8.0

Coordinates: the centreline starts at (0, 0) heading along +x; y is to the left, headings are
counter-clockwise in radians. ``s`` is the arc length along the centreline from the start line,
``offset`` the signed lateral distance from it (left +, as SCR's trackPos).

The course is [0, length_m]. The road continues beyond both ends as straight run-off
(``RUNOFF_M`` long, the heading of the first/last segment): the range finders look up to 200 m
ahead, and on a real TORCS track the road does not end at a finish line either. These run-off
pieces are part of the precomputed geometry (``geometry``) but not of ``segments``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from .vehicle import GRAVITY

__all__ = [
    "TrackError",
    "Segment",
    "Track",
    "TrackGeometry",
    "load_track",
    "track_from_toml",
    "track_path",
    "available_tracks",
    "RUNOFF_M",
    "centripetal_floor_g",
]

TRACKS_DIR = Path(__file__).with_name("tracks")
RUNOFF_M = 300.0  # > the 200 m range of the range finders
ARC_PIECE_MAX_RAD = math.pi / 2  # edge arcs are split so the wedge test of the ray caster holds

# Geometry table columns, one row per segment (run-off included); see TrackGeometry.
SEG_KIND, SEG_S0, SEG_LEN, SEG_X0, SEG_Y0, SEG_H0, SEG_SIGMA, SEG_R, SEG_CX, SEG_CY = range(10)
SEG_NCOL = 10
KIND_STRAIGHT, KIND_ARC = 0, 1

# Edge piece table columns, one row per boundary piece; see TrackGeometry.
(PC_KIND, PC_AX, PC_AY, PC_BX, PC_BY, PC_CX, PC_CY, PC_R, PC_SIGMA,
 PC_U0X, PC_U0Y, PC_U1X, PC_U1Y, PC_S0, PC_S1) = range(15)
PC_NCOL = 15


class TrackError(ValueError):
    """A track file is wrong; the message names the file, the segment index and the field."""


@dataclasses.dataclass(frozen=True)
class Segment:
    """One piece of centreline. kind: "straight" or "arc"; length_m: arc length [m];
    radius_m and angle_deg for arcs (0 for straights); direction: "left", "right" or ""."""

    kind: str
    length_m: float
    radius_m: float = 0.0
    angle_deg: float = 0.0
    direction: str = ""

    @property
    def curvature(self) -> float:
        """Signed curvature [1/m], left turns positive."""
        if self.kind != "arc":
            return 0.0
        return (1.0 if self.direction == "left" else -1.0) / self.radius_m


@dataclasses.dataclass(frozen=True, eq=False)
class TrackGeometry:
    """Precomputed tables the kernel reads (float64).

    segments: (S, SEG_NCOL), rows in order of s, the first and last rows are run-off straights;
      columns kind, s0 [m], length [m], start pose x0, y0, h0, sigma (+1 left, -1 right arc, 0
      straight), radius R, arc centre cx, cy.
    pieces: (P, PC_NCOL) left and right boundary pieces (edge arcs split at <= 90 deg): kind,
      line endpoints A, B; arc centre C, radius, sigma, unit radials at the two ends U0, U1;
      the s-range [s0, s1] of the segment the piece belongs to.
    """

    segments: np.ndarray
    pieces: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class Track:
    """A track: name, width, segments and their precomputed geometry.

    name: track name; width_m: road width [m] (the edges are at offset +-width_m/2);
    segments: the course's segments; length_m: course length [m] (sum of segment lengths);
    geometry: tables for the kernel; source: the file it was read from.
    """

    name: str
    width_m: float
    segments: tuple[Segment, ...]
    length_m: float
    geometry: TrackGeometry
    source: str = ""
    description: str = ""

    @property
    def half_width_m(self) -> float:
        return 0.5 * self.width_m

    @property
    def min_radius_m(self) -> float | None:
        """Radius of the tightest arc [m]; None for a course without arcs."""
        radii = [s.radius_m for s in self.segments if s.kind == "arc"]
        return min(radii) if radii else None

    def centripetal_floor_g(self, speed_kmh: float) -> float:
        """v²/R_min at ``speed_kmh``, in g: the least max |a_y| (physical) a car that follows the
        road at that speed can have, since it must turn on the tightest arc (0 without arcs)."""
        r = self.min_radius_m
        if r is None:
            return 0.0
        v = speed_kmh / 3.6
        return v * v / r / GRAVITY

    def pose_at(self, s: Any, offset: Any = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World pose at arc length ``s`` [m] and lateral ``offset`` [m, left +], batched.

        Returns (x, y, heading) where heading is the track direction there [rad]. ``s`` outside
        [0, length_m] lies on the run-off straights.
        """
        s_arr, d_arr = np.broadcast_arrays(np.asarray(s, float), np.asarray(offset, float))
        seg = self.geometry.segments
        j = np.clip(np.searchsorted(seg[:, SEG_S0], s_arr, side="right") - 1, 0, len(seg) - 1)
        row = seg[j]
        u = s_arr - row[..., SEG_S0]
        h0 = row[..., SEG_H0]
        sigma = row[..., SEG_SIGMA]
        is_arc = row[..., SEG_KIND] == KIND_ARC
        radius = np.where(is_arc, row[..., SEG_R], 1.0)
        h = h0 + np.where(is_arc, sigma * u / radius, 0.0)
        # straight: p0 + u t0 ; arc: c - sigma R n(h) ; both + offset * n(h)
        xs = row[..., SEG_X0] + u * np.cos(h0)
        ys = row[..., SEG_Y0] + u * np.sin(h0)
        xa = row[..., SEG_CX] + sigma * radius * np.sin(h)
        ya = row[..., SEG_CY] - sigma * radius * np.cos(h)
        x = np.where(is_arc, xa, xs) - d_arr * np.sin(h)
        y = np.where(is_arc, ya, ys) + d_arr * np.cos(h)
        return x, y, h

    def frenet(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s, lateral offset, track heading) of world points, batched (NumPy).

        Each point is projected on every segment (run-off included); of the projections that
        fall inside their segment the one nearest to the centreline wins. The kernel uses the
        same formulas with a per-car segment index instead of this search.
        """
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        seg = self.geometry.segments
        best_abs = np.full(np.broadcast(x, y).shape, np.inf)
        s_out = np.zeros_like(best_abs)
        d_out = np.zeros_like(best_abs)
        h_out = np.zeros_like(best_abs)
        for row in seg:
            u, d, h = _project(row, x, y)
            inside = (u >= -1e-9) & (u <= row[SEG_LEN] + 1e-9)
            better = inside & (np.abs(d) < best_abs)
            best_abs = np.where(better, np.abs(d), best_abs)
            s_out = np.where(better, row[SEG_S0] + np.clip(u, 0.0, row[SEG_LEN]), s_out)
            d_out = np.where(better, d, d_out)
            h_out = np.where(better, h, h_out)
        return s_out, d_out, h_out

    def centreline(self, step_m: float = 1.0, runoff_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Sampled centreline (x, y) from -runoff_m to length_m + runoff_m."""
        n = int(math.ceil((self.length_m + 2 * runoff_m) / step_m)) + 1
        s = np.linspace(-runoff_m, self.length_m + runoff_m, n)
        x, y, _ = self.pose_at(s)
        return x, y

    def edges(self, step_m: float = 1.0, runoff_m: float = 0.0) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Sampled left and right edges {"left": (x, y), "right": (x, y)}."""
        n = int(math.ceil((self.length_m + 2 * runoff_m) / step_m)) + 1
        s = np.linspace(-runoff_m, self.length_m + runoff_m, n)
        xl, yl, _ = self.pose_at(s, self.half_width_m)
        xr, yr, _ = self.pose_at(s, -self.half_width_m)
        return {"left": (xl, yl), "right": (xr, yr)}


def _wrap_pi(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _project(row: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local (u along the segment, offset d, heading h) of points for one geometry row."""
    h0 = row[SEG_H0]
    if row[SEG_KIND] == KIND_STRAIGHT:
        dx = x - row[SEG_X0]
        dy = y - row[SEG_Y0]
        c, s = math.cos(h0), math.sin(h0)
        return dx * c + dy * s, -dx * s + dy * c, np.full(np.shape(dx), h0)
    sigma, radius = row[SEG_SIGMA], row[SEG_R]
    vx = x - row[SEG_CX]
    vy = y - row[SEG_CY]
    rho = np.hypot(vx, vy)
    d = sigma * (radius - rho)
    # n(h) = -sigma * v / |v| and n(h) = (-sin h, cos h)
    h = np.arctan2(sigma * vx, -sigma * vy)
    half = 0.5 * row[SEG_LEN] / radius
    theta = sigma * _wrap_pi(h - h0 - sigma * half) + half
    return radius * theta, d, h0 + sigma * theta


def track_path(name_or_path: str | Path) -> Path:
    """The file of a track: a name looks in the package folder, anything else is a path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists() or len(p.parts) > 1:
        return p
    return TRACKS_DIR / f"{name_or_path}.toml"


def centripetal_floor_g(track: str | Path | Track, speed_kmh: float) -> float:
    """``Track.centripetal_floor_g`` of a track given by name, path or as a Track."""
    t = track if isinstance(track, Track) else load_track(track)
    return t.centripetal_floor_g(speed_kmh)


def available_tracks() -> list[str]:
    """Names of the tracks shipped in the package."""
    return sorted(p.stem for p in TRACKS_DIR.glob("*.toml"))


def load_track(name_or_path: str | Path) -> Track:
    """Load a track by name (``sim/tracks/NAME.toml``) or from a TOML file path.

    Raises TrackError naming the file, the segment index and the field for an unknown segment
    type, a non-positive length, radius or angle, a missing width and similar mistakes.
    """
    path = track_path(name_or_path)
    if not path.exists():
        known = ", ".join(available_tracks())
        raise TrackError(f"{path}: no such track file (shipped tracks: {known})")
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise TrackError(f"{path}: invalid TOML: {exc}") from exc
    return _parse_track(data, str(path))


def track_from_toml(text: str, source: str = "<toml text>") -> Track:
    """A track from the text of a track file, with the checks of ``load_track``; ``source``
    names it in errors."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TrackError(f"{source}: invalid TOML: {exc}") from exc
    return _parse_track(data, source)


def _number(value: Any, where: str, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TrackError(f"{where}: field '{field}' must be a number, got {value!r}")
    if not math.isfinite(value) or value <= 0:
        raise TrackError(f"{where}: field '{field}' must be > 0, got {value!r}")
    return float(value)


def _parse_track(data: dict[str, Any], src: str) -> Track:
    known_top = {"name", "description", "width_m", "total_length_m", "segments"}
    unknown = sorted(set(data) - known_top)
    if unknown:
        raise TrackError(f"{src}: unknown field(s) {unknown}; known: {sorted(known_top)}")
    if "width_m" not in data:
        raise TrackError(f"{src}: field 'width_m' is missing")
    width = _number(data["width_m"], src, "width_m")
    raw = data.get("segments")
    if not isinstance(raw, list) or not raw:
        raise TrackError(f"{src}: field 'segments' is missing or empty (use [[segments]] tables)")

    parsed: list[dict[str, Any]] = []
    fill_index = None
    for i, seg in enumerate(raw):
        where = f"{src}: segment {i}"
        if not isinstance(seg, dict):
            raise TrackError(f"{where}: expected a table, got {seg!r}")
        kind = seg.get("type")
        if kind == "straight":
            allowed = {"type", "length_m"}
            if "length_m" not in seg:
                raise TrackError(f"{where}: field 'length_m' is missing")
            if seg["length_m"] == "fill":
                if fill_index is not None:
                    raise TrackError(f"{where}: field 'length_m': only one straight may be \"fill\"")
                fill_index = i
                parsed.append({"kind": "straight", "length_m": None})
            else:
                parsed.append({"kind": "straight", "length_m": _number(seg["length_m"], where, "length_m")})
        elif kind == "arc":
            allowed = {"type", "radius_m", "angle_deg", "direction"}
            for f in ("radius_m", "angle_deg", "direction"):
                if f not in seg:
                    raise TrackError(f"{where}: field '{f}' is missing")
            radius = _number(seg["radius_m"], where, "radius_m")
            angle = _number(seg["angle_deg"], where, "angle_deg")
            if angle >= 360.0:
                raise TrackError(f"{where}: field 'angle_deg' must be < 360, got {angle!r}")
            direction = seg["direction"]
            if direction not in ("left", "right"):
                raise TrackError(f"{where}: field 'direction' must be \"left\" or \"right\", got {direction!r}")
            if radius <= width / 2:
                raise TrackError(
                    f"{where}: field 'radius_m' must exceed half the width ({width / 2} m), got {radius!r}"
                )
            parsed.append({"kind": "arc", "length_m": radius * math.radians(angle), "radius_m": radius,
                           "angle_deg": angle, "direction": direction})
        else:
            raise TrackError(f"{where}: field 'type' must be \"straight\" or \"arc\", got {kind!r}")
        extra = sorted(set(seg) - allowed)
        if extra:
            raise TrackError(f"{where}: unknown field(s) {extra} for a {kind}; known: {sorted(allowed)}")

    total = data.get("total_length_m")
    if fill_index is not None:
        if total is None:
            raise TrackError(f"{src}: segment {fill_index}: field 'length_m' is \"fill\" but 'total_length_m' is missing")
        total = _number(total, src, "total_length_m")
        rest = total - sum(p["length_m"] for p in parsed if p["length_m"] is not None)
        if rest <= 0:
            raise TrackError(f"{src}: segment {fill_index}: field 'length_m': nothing left to fill ({rest:.3f} m)")
        parsed[fill_index]["length_m"] = rest
    segments = tuple(Segment(**p) for p in parsed)
    length = sum(s.length_m for s in segments)
    if total is not None:
        total = _number(total, src, "total_length_m")
        if abs(total - length) > 1e-6:
            raise TrackError(f"{src}: field 'total_length_m' = {total} but the segments add up to {length:.6f} m")
    name = data.get("name", Path(src).stem)
    return Track(name=str(name), width_m=width, segments=segments, length_m=length,
                 geometry=_build_geometry(segments, width), source=src,
                 description=str(data.get("description", "")))


def _build_geometry(segments: tuple[Segment, ...], width: float) -> TrackGeometry:
    rows = []
    x, y, h, s = -RUNOFF_M, 0.0, 0.0, -RUNOFF_M
    chain = [Segment("straight", RUNOFF_M), *segments, Segment("straight", RUNOFF_M)]
    for seg in chain:
        row = np.zeros(SEG_NCOL)
        row[SEG_S0], row[SEG_LEN], row[SEG_X0], row[SEG_Y0], row[SEG_H0] = s, seg.length_m, x, y, h
        if seg.kind == "straight":
            row[SEG_KIND] = KIND_STRAIGHT
            x, y = x + seg.length_m * math.cos(h), y + seg.length_m * math.sin(h)
        else:
            sigma = 1.0 if seg.direction == "left" else -1.0
            r = seg.radius_m
            cx, cy = x - sigma * r * math.sin(h), y + sigma * r * math.cos(h)
            row[SEG_KIND], row[SEG_SIGMA], row[SEG_R], row[SEG_CX], row[SEG_CY] = KIND_ARC, sigma, r, cx, cy
            h = h + sigma * seg.length_m / r
            x, y = cx + sigma * r * math.sin(h), cy - sigma * r * math.cos(h)
        s += seg.length_m
        rows.append(row)
    seg_table = np.array(rows)

    half = 0.5 * width
    pieces = []
    for row in seg_table:
        s0, s1 = row[SEG_S0], row[SEG_S0] + row[SEG_LEN]
        for side in (+1.0, -1.0):
            d = side * half
            if row[SEG_KIND] == KIND_STRAIGHT:
                h0 = row[SEG_H0]
                nx, ny = -math.sin(h0), math.cos(h0)
                ax, ay = row[SEG_X0] + d * nx, row[SEG_Y0] + d * ny
                bx, by = ax + row[SEG_LEN] * math.cos(h0), ay + row[SEG_LEN] * math.sin(h0)
                p = np.zeros(PC_NCOL)
                p[PC_KIND], p[PC_AX], p[PC_AY], p[PC_BX], p[PC_BY] = KIND_STRAIGHT, ax, ay, bx, by
                p[PC_S0], p[PC_S1] = s0, s1
                pieces.append(p)
            else:
                sigma, r = row[SEG_SIGMA], row[SEG_R]
                total_angle = row[SEG_LEN] / r
                n_sub = max(1, int(math.ceil(total_angle / ARC_PIECE_MAX_RAD - 1e-12)))
                for k in range(n_sub):
                    ha = row[SEG_H0] + sigma * total_angle * k / n_sub
                    hb = row[SEG_H0] + sigma * total_angle * (k + 1) / n_sub
                    # radial unit vector from the centre to the road: -sigma n(h)
                    p = np.zeros(PC_NCOL)
                    p[PC_KIND], p[PC_CX], p[PC_CY] = KIND_ARC, row[SEG_CX], row[SEG_CY]
                    p[PC_R] = r - sigma * d
                    p[PC_SIGMA] = sigma
                    p[PC_U0X], p[PC_U0Y] = sigma * math.sin(ha), -sigma * math.cos(ha)
                    p[PC_U1X], p[PC_U1Y] = sigma * math.sin(hb), -sigma * math.cos(hb)
                    p[PC_S0], p[PC_S1] = s0, s1
                    pieces.append(p)
    return TrackGeometry(segments=np.ascontiguousarray(seg_table), pieces=np.ascontiguousarray(np.array(pieces)))
