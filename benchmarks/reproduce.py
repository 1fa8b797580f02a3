"""Whole-pipeline benchmark: run ``comfort-irl reproduce`` for one or more profiles and print
per-stage wall times (JSON).

    python benchmarks/reproduce.py --profile paper,history [--out-root runs]

Targets on a quiet 2-core machine (issue 22, item 8): the paper and the history profiles, each with
its 10-seed controls, in <= 15 minutes (quick profile <= 5). Shaped policies finishing with max
|a_y| <= 0.3 g in >= 90 % of seeds; median max proxy a_y <= 0.01 g (the paper's number); median
max physical a_y within 1.5x the course's centripetal floor. The output sets each measured value
beside its target, and says what the cells that never finished the course cost (they train the
whole step budget). A fresh run directory is used unless --resume is given (then completed
stages are skipped and their times are the recorded ones).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="paper", help="comma-separated profiles, run one after the other")
    ap.add_argument("--out", default=None, help="run directory of a single profile (default runs/bench-PROFILE)")
    ap.add_argument("--out-root", default="runs", help="folder of the runs bench-PROFILE")
    ap.add_argument("--resume", action="store_true", help="keep an existing run directory")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args()
    profiles = args.profile.split(",")
    if args.out and len(profiles) > 1:
        ap.error("--out names one run; with several profiles use --out-root")
    rows = [bench(p, Path(args.out or Path(args.out_root) / f"bench-{p}"), args.resume, args.overrides) for p in profiles]
    print(json.dumps(rows[0] if len(rows) == 1 else {"benchmark": "reproduce", "profiles": rows}, indent=2))
    return 0


def never_finished(res: dict) -> dict:
    """What the cells that never finished the course (so trained the whole budget) cost."""
    cells = [dict(s, where=f"shaped/{s['seed']}") for s in res["shaped"]["seeds"]]
    for c in res.get("controls", {}).get("conditions", []):
        cells += [dict(s, where=f"{c['trainer']}/{c['reward']}/{s['seed']}") for s in c["seeds"]]
    total = sum(float(c.get("train_wall_s") or 0) for c in cells)
    unfinished = [c for c in cells if c.get("stop_reason") != "finished the course"]
    cost = sum(float(c.get("train_wall_s") or 0) for c in unfinished)
    return {"cells": len(cells), "never_finished": len(unfinished), "train_wall_s_all": round(total, 1),
            "train_wall_s_never_finished": round(cost, 1), "share": round(cost / total, 3) if total else None}


def bench(profile: str, out: Path, resume: bool, overrides: list[str]) -> dict:
    from comfort_irl.pipeline.config import load_pipeline_config
    from comfort_irl.pipeline.stages import reproduce

    if out.exists() and not resume:
        shutil.rmtree(out)
    cfg = load_pipeline_config(profile, overrides=overrides)
    t0 = time.perf_counter()
    rep = reproduce(out, cfg, progress=False, log=lambda s: print(s, file=sys.stderr, flush=True))
    wall = time.perf_counter() - t0
    res = json.loads((out / "results.json").read_text())
    sm = res["shaped"]["summary"]
    floor = res["course"]["centripetal_floor_g"]
    out_json = {
        "benchmark": "reproduce",
        "profile": profile,
        "run_dir": str(out),
        "total_wall_s": round(wall, 1),
        "stage_wall_s": {k: (round(v["wall_s"], 1) if v["wall_s"] is not None else None) for k, v in rep["stages"].items()},
        "skipped": [k for k, v in rep["stages"].items() if v["skipped"]],
        "experts": {"count": res["experts"]["count"], "k_target": res["experts"]["k_target"], "attempts": res["experts"]["attempts"]},
        "shaped": {
            "seeds": len(res["shaped"]["seeds"]),
            "comfort_rate": sm["comfort_rate"],
            "median_max_lat_acc_proxy_g": sm["max_lat_acc_proxy_g"]["median"],
            # diagnostic, not the target's measure: the flying start's hand-over step left out
            "median_max_lat_acc_proxy_after_first_s_g": (sm.get("max_lat_acc_proxy_after_start_g") or {}).get("median"),
            "median_max_lat_acc_g": sm["max_lat_acc_g"]["median"],
            "centripetal_floor_g": floor,
            "physical_over_floor": sm["max_lat_acc_g"]["median"] / floor if floor else None,
        },
        "controls": {f"{c['trainer']}/{c['reward']}": {
            "finished": f"{round(c['summary']['success_rate'] * c['n'])}/{c['n']}",
            "comfortable": f"{round(c['summary']['comfort_rate'] * c['n'])}/{c['n']}",
            "median_max_lat_acc_g": c["summary"]["max_lat_acc_g"]["median"],
            "ci95_max_lat_acc_g": c["summary"]["max_lat_acc_g"]["ci95"],
            "median_max_lat_acc_proxy_g": c["summary"]["max_lat_acc_proxy_g"]["median"],
            "median_train_wall_s": c["summary"]["train_wall_s"]["median"]}
            for c in res.get("controls", {}).get("conditions", [])},
        "controls_verdict": res.get("controls", {}).get("verdict"),
        "cells_never_finished": never_finished(res),
        "machines": res.get("machines"),
        "targets": {
            "total_wall_s<=900": wall <= 900 if profile != "quick" else None,
            "total_wall_s<=300": wall <= 300 if profile == "quick" else None,
            "comfort_rate>=0.9": sm["comfort_rate"] >= 0.9,
            "median_proxy<=0.01g": sm["max_lat_acc_proxy_g"]["median"] <= 0.01,
            "median_physical<=1.5*floor": sm["max_lat_acc_g"]["median"] <= 1.5 * floor,
        },
    }
    return out_json


if __name__ == "__main__":
    raise SystemExit(main())
