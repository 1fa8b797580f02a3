"""The course library driven by the lane keeper: does it finish, max |a_y|, and what the range
finders read, against zcourse's.

    PYTHONPATH=src .venv/bin/python benchmarks/course_sensors.py [--speed 80] [--generated 0,1,2] [--tracks a,b]

Each course (the shipped ones, or ``--tracks``, plus the generated courses of the seeds in
``--generated`` with the default bounds) is driven once by ``sim.demo.drive_episode``: the
built-in lane keeper told the course's half width, a flying start at ``--speed``, no noise,
and a time limit of 1.5 times the course's length at that speed; and once more with its
steering clipped to ``--steer-bound`` (the shaped trainer's actor bound). Prints one JSON
object: per course whether it finished, max |a_y| (physical and proxy) against the course's
centripetal floor, the largest steering command, and for the 19 range finders (track1..19, the 200 m maximum range) the minimum,
median and maximum of each finder over the drive and of all finders together; the share of
readings at the 200 m maximum; trackPos's range; and the share of (step, finder) readings
outside zcourse's per-finder [min, max] on the same drive, and the largest |z| of each finder
against zcourse's drive (its mean and standard deviation, 1 mm at least): what a reward model
normalised on zcourse's states meets that it never saw.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np


def _episode(track, speed: float, bound: float = 1.0) -> tuple[dict, np.ndarray]:
    """The lane keeper (told the course's half width), its steering clipped to ±bound."""
    from comfort_irl.sim.controller import LaneKeepingParams, lane_keeping_steer
    from comfort_irl.sim.demo import drive_episode
    from comfort_irl.sim.env import EnvConfig

    steps = math.ceil(1.5 * track.length_m / (speed / 3.6) / EnvConfig().control_dt)
    cfg = EnvConfig(track=track.source, target_speed_kmh=speed, max_episode_steps=steps)
    params = LaneKeepingParams(half_width_m=track.half_width_m)
    steer: list[float] = []

    def policy(obs):
        a = np.clip(lane_keeping_steer(obs, params), -bound, bound)
        steer.append(float(a))
        return a

    return drive_episode(cfg, seed=0, policy=policy), np.asarray(steer)


def _drive(track: str, speed: float, bound: float) -> dict:
    from comfort_irl.sim.observation import IDX_TRACK, IDX_TRACK_POS, TRACK_MAX_RANGE_M
    from comfort_irl.sim.track import load_track

    t = load_track(track)
    ep, steer = _episode(t, speed)
    obs = np.asarray(ep["obs"])
    rays = obs[:, IDX_TRACK]
    epb, _ = _episode(t, speed, bound)
    return {
        "track": t.name, "length_m": round(t.length_m, 1), "width_m": t.width_m, "min_radius_m": t.min_radius_m,
        "floor_g": round(t.centripetal_floor_g(speed), 4),
        "finished": bool(ep["success"]), "steps": int(len(obs)), "dist_raced_m": round(float(ep["distRaced"][-1]), 1),
        "max_abs_lat_acc_g": round(float(np.max(np.abs(ep["lat_acc_g"]))), 4),
        "max_abs_lat_acc_proxy_g": round(float(np.max(np.abs(ep["lat_acc_proxy_g"]))), 4),
        "max_abs_steer": round(float(np.max(np.abs(steer))), 4),
        f"steer_bounded_{bound:g}": {"finished": bool(epb["success"]),
                                     "max_abs_lat_acc_g": round(float(np.max(np.abs(epb["lat_acc_g"]))), 4),
                                     "max_abs_trackPos": round(float(np.max(np.abs(np.asarray(epb["obs"])[:, IDX_TRACK_POS]))), 4)},
        "_rays": rays,
        "rays": {
            "per_finder": {f"track{i + 1}": [round(float(v), 2) for v in (rays[:, i].min(), np.median(rays[:, i]), rays[:, i].max())]
                           for i in range(19)},
            "all": [round(float(v), 2) for v in (rays.min(), np.median(rays), rays.max())],
            "share_at_max_range": round(float(np.mean(rays >= TRACK_MAX_RANGE_M - 1e-3)), 4),
            "track10_min_m": round(float(rays[:, 9].min()), 2),
        },
        "trackPos": [round(float(obs[:, IDX_TRACK_POS].min()), 4), round(float(obs[:, IDX_TRACK_POS].max()), 4)],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=80.0, help="target speed [km/h] (the pipeline's default 80)")
    ap.add_argument("--tracks", default=None, help="comma-separated track names or files (default: every shipped track)")
    ap.add_argument("--steer-bound", type=float, default=0.05,
                    help="also drive with the steering clipped to this bound (the shaped trainer's actor bound, 0.05)")
    ap.add_argument("--generated", default="0,1,2", help="seeds of generated courses to drive too ('' for none)")
    args = ap.parse_args()

    import tempfile
    from pathlib import Path

    from comfort_irl.sim.course_gen import generate_course
    from comfort_irl.sim.track import available_tracks

    names = args.tracks.split(",") if args.tracks else available_tracks()
    tmp = Path(tempfile.mkdtemp(prefix="course_sensors_"))
    for seed in [int(s) for s in args.generated.split(",") if s.strip()]:
        p = tmp / f"generated_seed{seed}.toml"
        p.write_text(generate_course(seed))
        names.append(str(p))
    t0 = time.perf_counter()
    ref = _drive("zcourse", args.speed, args.steer_bound)
    lo, hi = ref["_rays"].min(axis=0), ref["_rays"].max(axis=0)
    mu, sd = ref["_rays"].mean(axis=0), np.maximum(ref["_rays"].std(axis=0), 1e-3)
    out = []
    for name in names:
        r = ref if name == "zcourse" else _drive(name, args.speed, args.steer_bound)
        rays = r.pop("_rays") if name != "zcourse" else r["_rays"]
        r["rays"]["share_outside_zcourse_range"] = round(float(np.mean((rays < lo - 1e-6) | (rays > hi + 1e-6))), 4)
        zmax = np.max(np.abs(rays - mu) / sd, axis=0)
        top = np.argsort(-zmax)[:3]
        r["rays"]["max_abs_z_vs_zcourse"] = {"max": round(float(zmax.max()), 1), "median_over_finders": round(float(np.median(zmax)), 1),
                                             "top": {f"track{i + 1}": round(float(zmax[i]), 1) for i in top}}
        out.append(r)
    ref.pop("_rays", None)
    print(json.dumps({"speed_kmh": args.speed, "policy": "lane_keeping_steer (pos_gain 0.5/s, the course's half width)",
                      "zcourse_per_finder_range_m": {f"track{i + 1}": [round(float(lo[i]), 2), round(float(hi[i]), 2)] for i in range(19)},
                      "courses": out, "wall_s": round(time.perf_counter() - t0, 1)}, indent=1))


if __name__ == "__main__":
    main()
