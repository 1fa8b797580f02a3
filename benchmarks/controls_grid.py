"""Train-and-judge cells on one run's reward model, outside the pipeline: the measurements behind
the shaped stage's and the controls' settings (docs/decisions.md).

Each cell is what ``comfort-irl controls`` runs — ``pipeline.shaped.train_and_select`` (no oracle)
then the comfort test — for one reward, trainer, actor bound, stop patience and seed, with
optional DDPG overrides, on the run's own state (its K frames and encoding). A whole-budget cell
(``--patience -1``) also judges its first finished evaluation, so it reports both stops: ``first``
(what patience 0 gives) and ``whole``. Use seeds you will not report (the pipeline reports 100–109;
the decisions use 900–909). Prints one JSON object with per-cell metrics and, per trainer, bound,
stop and reward, a summary.

    python benchmarks/controls_grid.py --run runs/paper --rewards learned,kai,oracle --trainers plain \
        --seeds 900,901,902,903,904 --patience -1 --bounds 0.1,0.25 --set noise_sigma=0.1
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path


def _value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, help="a run directory with a trained reward model")
    ap.add_argument("--rewards", default="learned", help="comma-separated conditions (pipeline/rewards.py REWARDS)")
    ap.add_argument("--trainers", default="constrained", help="comma-separated: constrained, plain")
    ap.add_argument("--seeds", default="900,901,902,903,904")
    ap.add_argument("--patience", type=int, default=0, help="evaluations after the first finish (-1: whole budget)")
    ap.add_argument("--normalisation", default="learned_rms")
    ap.add_argument("--plain-action-scale", type=float, default=None, help="default: the controls config's")
    ap.add_argument("--bounds", default=None, help="comma-separated actor bounds (action_scale) to run every trainer at, "
                                                   "e.g. 0.1,0.25 (default: each trainer's own)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="DDPGConfig override applied to every trainer, e.g. total_env_steps=40000")
    ap.add_argument("--out", default=None, help="cell folder (default RUN/bench_cells/TAG)")
    ap.add_argument("--tag", default="grid")
    ap.add_argument("--workers", type=int, default=0)
    args = ap.parse_args()

    from comfort_irl.pipeline.config import load_run_config
    from comfort_irl.pipeline.rewards import scales_for_run
    from comfort_irl.pipeline.shaped import cell_job, run_cells, stop_metrics, trainer_config

    run = Path(args.run)
    cfg = load_run_config(run)
    rewards, trainers = args.rewards.split(","), args.trainers.split(",")
    seeds = [int(s) for s in args.seeds.split(",")]
    extra = dict(kv.split("=", 1) for kv in args.overrides)
    extra = {k: _value(v) for k, v in extra.items()}
    plain_scale = args.plain_action_scale if args.plain_action_scale is not None else cfg.shaped.plain_action_scale
    out = Path(args.out) if args.out else run / "bench_cells" / args.tag
    out.mkdir(parents=True, exist_ok=True)
    # the run's own state: a K-frame run's reward models read K frames
    env = cfg.env
    scales = scales_for_run(run, tuple(rewards), args.normalisation, cfg.shaped.ddpg.gamma, env.control_dt,
                            env.frames, env.frame_encoding)
    bounds = [float(b) for b in args.bounds.split(",")] if args.bounds else [None]
    jobs = []
    for trainer in trainers:
        for bound in bounds:
            ddpg = dataclasses.replace(trainer_config(trainer, cfg.shaped.ddpg, plain_scale), **extra)
            if bound is not None:
                ddpg = dataclasses.replace(ddpg, action_scale=bound)
            for reward in rewards:
                for s in seeds:
                    job = cell_job(run, cfg.shaped, env, comfort=cfg.comfort, reward=reward, trainer=trainer, seed=s,
                                   scale=scales[reward]["scale"], out=out, tag="pending", stage="grid", ddpg=ddpg,
                                   patience=args.patience, labels=(("bound", ddpg.action_scale),))
                    jobs.append(dataclasses.replace(job, tag=f"{reward}_{trainer}_{job.key[:8]}_seed{s:03d}"))
    t0 = time.perf_counter()
    done = run_cells(jobs, args.workers, log=lambda line: print(line, file=sys.stderr, flush=True))
    result = {"run": str(run), "patience": args.patience, "overrides": extra, "plain_action_scale": plain_scale,
              "frames": env.frames, "frame_encoding": env.frame_encoding,
              "normalisation": args.normalisation, "wall_s": round(time.perf_counter() - t0, 1), "conditions": []}
    stops = ("first", "whole") if args.patience < 0 else ("first" if args.patience == 0 else f"patience {args.patience}",)
    for trainer in trainers:
        for bound in sorted({j.label("bound") for j in jobs if j.trainer == trainer}):
            for stop in stops:
                for reward in rewards:
                    ms = [stop_metrics(done[j.tag], "first" if stop == "first" else "whole") for j in jobs
                          if j.trainer == trainer and j.reward == reward and j.label("bound") == bound]
                    result["conditions"].append(condition_row(trainer, bound, stop, reward, scales[reward]["scale"], ms))
    print(json.dumps(result, indent=1))


def condition_row(trainer: str, bound: float, stop: str, reward: str, scale: float, ms: list[dict]) -> dict:
    """One condition's counts and medians over its cells (and the cells' own numbers)."""
    return {
        "trainer": trainer, "bound": bound, "stop": stop, "reward": reward, "scale": scale,
        "finished": sum(m["success"] for m in ms), "comfortable": sum(m["comfortable"] for m in ms), "n": len(ms),
        "median_max_lat_acc_g": statistics.median(m["max_lat_acc_g"] for m in ms),
        "median_max_lat_acc_proxy_g": statistics.median(m["max_lat_acc_proxy_g"] for m in ms),
        "median_selected_env_steps": statistics.median(m["selected_env_steps"] for m in ms),
        "cells": [{k: m.get(k) for k in ("seed", "success", "comfortable", "max_lat_acc_g", "max_lat_acc_proxy_g",
                                          "max_lat_jerk_g_s", "selected_env_steps", "env_steps", "train_wall_s")}
                  for m in ms]}


if __name__ == "__main__":
    main()
