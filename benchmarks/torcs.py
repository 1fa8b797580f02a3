"""Benchmark: one car through real TORCS 1.3.7 (our comfort_scr robot) against the built-in env.

Control steps per second of ``SCRClientEnv`` driving TORCS (``comfort-irl torcs serve``'s
server, results-only mode, reply timeout 1 s so that no step goes without our controls) and of
the built-in ``ZCourseEnv`` in this process, the same policy (the lane keeper) on zcourse, whole
episodes with resets between them (a TORCS reset is a race restart: the time it takes counts,
and is reported on its own too). Prints one JSON object.

Usage: .venv/bin/python benchmarks/torcs.py [--steps 5000] [--repeats 3] [--dir DIR] [--torcs-src SRC]
(the robot is built into DIR, default a temporary dir, unless DIR already holds it).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np


def bench(make, steps: int) -> tuple[float, list[float]]:
    from comfort_irl.sim import lane_keeping_steer

    env = make()
    resets = []
    t = time.perf_counter()
    obs, _ = env.reset()
    resets.append(time.perf_counter() - t)
    t0 = time.perf_counter()
    for _ in range(steps):
        obs, _, te, tr, _ = env.step(np.array([lane_keeping_steer(obs)], dtype=np.float32))
        if te or tr:
            t = time.perf_counter()
            obs, _ = env.reset()
            resets.append(time.perf_counter() - t)
    dt = time.perf_counter() - t0
    env.close()
    return steps / dt, resets


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dir", default=None, help="local TORCS dir (built there when it holds no robot)")
    ap.add_argument("--torcs-src", default=None)
    ap.add_argument("--port", type=int, default=3501)
    args = ap.parse_args()

    from comfort_irl.scr.client_env import SCRClientEnv
    from comfort_irl.sim import EnvConfig, make_env
    from comfort_irl.torcs.install import TorcsError, build_robot, load_install
    from comfort_irl.torcs.race import TorcsServer
    from comfort_irl.torcs.trackxml import export_track

    cfg = EnvConfig()
    with tempfile.TemporaryDirectory(prefix="torcs-bench-") as tmp:
        root = Path(args.dir) if args.dir else Path(tmp) / "local"
        try:
            inst = load_install(root)
        except (TorcsError, FileNotFoundError):
            inst = build_robot(root, args.torcs_src)
        export_track(cfg.track, inst.data)
        torcs, torcs_resets = [], []
        with TorcsServer(inst, Path(tmp) / "run", cfg.track, port=args.port, reply_timeout_ms=1000.0,
                         connect_timeout_s=60.0) as srv:
            for _ in range(args.repeats):
                sps, resets = bench(lambda: SCRClientEnv("127.0.0.1", args.port, cfg, connect_timeout_s=30.0), args.steps)
                torcs.append(sps)
                torcs_resets += resets
            races = srv.races
    builtin = [bench(lambda: make_env(cfg), args.steps)[0] for _ in range(args.repeats)]

    def summary(xs):
        return {"best": round(max(xs), 1), "median": round(float(np.median(xs)), 1)}

    print(json.dumps({
        "benchmark": "torcs_one_car_vs_builtin",
        "track": cfg.track,
        "policy": "lane keeper + built-in speed/gear controller",
        "steps": args.steps,
        "repeats": args.repeats,
        "control_steps_per_s": {"torcs_env": summary(torcs), "builtin_env": summary(builtin)},
        "torcs_reset_s": {"median": round(float(np.median(torcs_resets)), 3), "max": round(max(torcs_resets), 3),
                          "n": len(torcs_resets)},
        "torcs_races": races,
        "server": "torcs-bin 1.3.7 -r (results only) with comfort_scr, reply timeout 1 s, rolling start 80 km/h",
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "note": "shared 2-core machine: lower bounds; a TORCS reset is a race restart (process relaunch)",
    }, indent=2))


if __name__ == "__main__":
    main()
