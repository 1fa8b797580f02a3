"""``comfort-irl tracks``: the course library with its centripetal floors, and ``tracks generate``,
a seeded random course (``sim.course_gen``) written as a track TOML file."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from .command import error
from .options import Command, nonnegative_int, positive_float, track

# tracks generate: option, CourseBounds field, help
_BOUND_OPTIONS = (
    ("--length", "length_m", "course length [m]"),
    ("--min-radius", "min_radius_m", "smallest arc radius [m]"),
    ("--max-radius", "max_radius_m", "largest arc radius [m]"),
    ("--min-angle", "min_angle_deg", "smallest arc angle [deg]"),
    ("--max-angle", "max_angle_deg", "largest arc angle [deg]"),
    ("--min-straight", "min_straight_m", "shortest straight between arcs [m]"),
    ("--max-straight", "max_straight_m", "longest straight between arcs [m]"),
    ("--max-heading", "max_heading_deg", "largest turn of the heading from the start's [deg], < 90"),
    ("--width", "width_m", "road width [m]"),
    ("--lead-in", "lead_in_m", "first straight [m]"),
    ("--lead-out", "lead_out_m", "last straight, at least [m]"),
)


def _new_file(text: str) -> str:
    p = Path(text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"expected a file to write, got {text!r}, which is a directory")
    return text


def _bound_default(name: str) -> float:
    from ..sim.course_gen import CourseBounds

    return getattr(CourseBounds(), name)


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--speed", type=positive_float, default=None,
                   help="speed of the floor v²/R_min [km/h] (default: env.target_speed_kmh's default, 80)")
    p.add_argument("--track", dest="tracks", action="append", type=track, default=None,
                   help="list this track name or TOML file instead of the shipped ones (repeatable)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    tsub = p.add_subparsers(dest="tracks_command")
    g = tsub.add_parser("generate", help="write a seeded random course within curvature and length bounds")
    g.add_argument("--seed", type=nonnegative_int, required=True, help="the course's seed (same seed, same file)")
    g.add_argument("--out", type=_new_file, required=True, help="track TOML file to write")
    g.add_argument("--name", default=None, help="track name in the file (default generated_seedN)")
    for opt, field_name, text in _BOUND_OPTIONS:
        g.add_argument(opt, dest=field_name, type=positive_float, default=None, metavar="DEG" if field_name.endswith("_deg") else "M",
                       help=f"{text} (default {_bound_default(field_name):g})")


def _run(args: argparse.Namespace) -> int:
    """``comfort-irl tracks``: the course table, or ``tracks generate``: one seeded course."""
    from ..io import atomic_write_text
    from ..sim.env import EnvConfig
    from ..sim.track import available_tracks, load_track, track_from_toml

    if args.tracks_command == "generate":
        from ..sim.course_gen import CourseBounds, CourseBoundsError, generate_course

        bounds = {f: getattr(args, f) for f in CourseBounds.__dataclass_fields__ if getattr(args, f) is not None}
        try:
            text = generate_course(args.seed, name=args.name, **bounds)
        except CourseBoundsError as exc:
            opt = next(o for o, f, _ in _BOUND_OPTIONS if f == exc.field)
            return error(f"argument {opt}: {exc}")
        track = track_from_toml(text, source=args.out)  # the loader's checks before anything is written
        atomic_write_text(args.out, text)
        tightest = "no arcs" if track.min_radius_m is None else f"tightest arc R = {track.min_radius_m:g} m"
        print(f"{args.out}: {track.name}, {track.length_m:.0f} m, {len(track.segments)} segments, {tightest}")
        return 0
    env = EnvConfig()
    speed = args.speed or env.target_speed_kmh
    rows = []
    for name in args.tracks or available_tracks():
        t = load_track(name)
        steps = math.ceil(t.length_m / (speed / 3.6) / env.control_dt)
        rows.append({"name": t.name, "length_m": round(t.length_m, 1), "width_m": t.width_m, "min_radius_m": t.min_radius_m,
                     "floor_g": round(t.centripetal_floor_g(speed), 4), "steps": steps, "file": name,
                     "description": t.description})
    if args.json:
        print(json.dumps({"speed_kmh": speed, "control_dt_s": env.control_dt, "tracks": rows}, indent=2))
        return 0
    print(f"centripetal floor v²/R_min at {speed:g} km/h; steps: control steps of {env.control_dt:g} s to drive the course "
          f"at that speed (env.max_episode_steps defaults to {env.max_episode_steps})")
    head = f"{'name':<18} {'length m':>9} {'width m':>8} {'R_min m':>8} {'floor g':>8} {'steps':>6}"
    print(head)
    for r in rows:
        rmin = "-" if r["min_radius_m"] is None else f"{r['min_radius_m']:g}"
        print(f"{r['name']:<18} {r['length_m']:>9.1f} {r['width_m']:>8g} {rmin:>8} {r['floor_g']:>8.3f} {r['steps']:>6}")
    return 0


COMMANDS = (Command("tracks", "list the shipped courses (length, width, tightest radius, centripetal floor), or generate "
                              "a random one", _arguments, _run),)
