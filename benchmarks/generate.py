"""Trajectory generation speed: transitions generated (vector rollouts) and written (Minari
hdf5 + sidecar + table) per second; prints JSON.

    .venv/bin/python benchmarks/generate.py                    # K=10 stand-in policies, M=1
    .venv/bin/python benchmarks/generate.py --run RUN          # the accepted experts of RUN
    .venv/bin/python benchmarks/generate.py --k 10 --m 10      # 200 episodes
    .venv/bin/python benchmarks/generate.py --write-only 275012  # Minari write of N transitions

Without ``--run`` the policies are the simulator's lane-keeping demo controller
(``comfort_irl.sim.controller.lane_keeping_steer``) K times, so the rollout cost is the
simulator's, not a DDPG actor's; with ``--run`` each car's actor MLP runs too.
``--write-only N`` skips the simulator and writes N synthetic transitions (episodes of 1500
steps, the course at 80 km/h and 50 Hz is about 1350) to measure the Minari write alone.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from comfort_irl.data.generate import GenerateConfig, generate_trajectories, find_expert_models, load_expert_policies
from comfort_irl.data.minari_io import write_datasets
from comfort_irl.rollout import Trajectory
from comfort_irl.sim.observation import OBS_DIM


def synthetic_trajectories(n_transitions: int, steps: int, seed: int = 0) -> list[Trajectory]:
    rng = np.random.default_rng(seed)
    out = []
    left = n_transitions
    while left > 0:
        T = min(steps, left)
        left -= T
        a = rng.uniform(-0.2, 0.2, (T, 1)).astype(np.float32)
        out.append(Trajectory(
            observations=rng.normal(size=(T + 1, OBS_DIM)).astype(np.float32), actions_policy=a, actions=a,
            rewards=np.zeros(T, np.float32), terminated=np.zeros(T, bool), truncated=np.r_[np.zeros(T - 1, bool), True],
            dist_raced=np.cumsum(np.full(T, 0.44)), lat_acc_g=rng.normal(0, 0.05, T), lat_acc_proxy_g=rng.normal(0, 0.01, T),
            success=True, meta={"id": f"synthetic{len(out)}", "steer_noise": 0.2, "seed": seed},
        ))
    return out


def write_only(n: int, steps: int) -> dict:
    trajs = synthetic_trajectories(n, steps)
    half = len(trajs) // 2 or 1
    tmp = Path(tempfile.mkdtemp(prefix="bench-generate-"))
    try:
        t0 = time.perf_counter()
        write_datasets(tmp, {"expert": [(t, "m", 0) for t in trajs[:half]],
                             "baseline": [(t, "m", 0) for t in trajs[half:]] or [(trajs[0], "m", 0)]},
                       track="synthetic", models=["m"])
        dt = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in tmp.rglob("*") if p.is_file())
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"mode": "write_only", "transitions": n, "episodes": len(trajs), "write_s": dt,
            "transitions_written_per_s": n / dt, "bytes_on_disk": size}


def full(args) -> dict:
    from comfort_irl.rollout.comfort import ComfortConfig
    from comfort_irl.sim import EnvConfig

    env_config = EnvConfig()  # with the default comfort criterion
    if args.run:
        stems = find_expert_models(args.run)[: args.k]
        policies = load_expert_policies(stems)
        source = f"experts of {args.run}"
    else:
        from comfort_irl.sim.controller import lane_keeping_steer

        policies = {f"expert_{i:02d}": lane_keeping_steer for i in range(args.k)}
        source = "lane_keeping_steer stand-in"
    cfg = GenerateConfig(episodes_per_model=args.m, seed=args.seed, figures=not args.no_figures)
    tmp = Path(tempfile.mkdtemp(prefix="bench-generate-"))
    try:
        t0 = time.perf_counter()
        s = generate_trajectories(tmp, cfg, env_config, comfort=ComfortConfig(), progress=False, policies=policies)
        total = time.perf_counter() - t0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    n = sum(s["transitions"].values())
    t = s["timings"]
    return {
        "mode": "full", "policies": source, "k": len(policies), "m": args.m,
        "episodes": s["episodes"], "transitions": s["transitions"],
        "rollout_s": t["rollout_expert_s"] + t["rollout_baseline_s"], "write_s": t["write_s"],
        "table_s": t["table_s"], "figures_s": t["figures_s"], "total_s": total,
        "transitions_generated_per_s": t["transitions_generated_per_s"],
        "transitions_written_per_s": t["transitions_written_per_s"],
        "end_to_end_transitions_per_s": n / total,
        "comfort_satisfied_rate": s["comfort_satisfied_rate"], "success_rate": s["success_rate"],
    }


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", help="run folder whose accepted experts to roll out")
    p.add_argument("--k", type=int, default=10, help="models (stand-ins without --run)")
    p.add_argument("--m", type=int, default=1, help="episodes per model and class")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-figures", action="store_true", help="skip the figures (timed in total_s)")
    p.add_argument("--write-only", type=int, metavar="N", help="only write N synthetic transitions")
    p.add_argument("--steps", type=int, default=1500, help="episode length of --write-only")
    args = p.parse_args(argv)
    os.environ.setdefault("TQDM_DISABLE", "1")
    res = write_only(args.write_only, args.steps) if args.write_only else full(args)
    res.update(python=sys.version.split()[0], machine=platform.machine(), cpus=os.cpu_count(),
               note="shared 2-core machine: lower bounds")
    print(json.dumps(res, indent=2, default=float))


if __name__ == "__main__":
    main()
