"""Does a trained policy drive where the learned reward extrapolates?

For each policy given, one deterministic course run; prints JSON with, for F(s) and q̃(s), the
share of the run's states outside the [1 %, 99 %] range of the same quantity over the run's
expert and baseline dataset states, and the medians on both.

    python benchmarks/reward_extrapolation.py --run RUN POLICY_STEM [POLICY_STEM ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True)
    ap.add_argument("policies", nargs="+", help="policy stems (path without .json / .safetensors)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from comfort_irl.agents.policy import Policy
    from comfort_irl.rollout import rollout_course
    from comfort_irl.data.loader import load_irl_arrays
    from comfort_irl.irl import RewardModel
    from comfort_irl.pipeline.config import load_run_config

    run = Path(args.run)
    cfg = load_run_config(run)
    model = RewardModel.load(run / "irl" / "reward_model")
    data = load_irl_arrays(run).s
    ref = {"F": model.density_ratio(data), "q": model.state_cost(data)}
    bounds = {k: np.quantile(v, [0.01, 0.99]) for k, v in ref.items()}
    out = {"run": str(run), "dataset_states": int(len(data)),
           "dataset_median": {k: float(np.median(v)) for k, v in ref.items()},
           "dataset_q01_q99": {k: [float(b[0]), float(b[1])] for k, b in bounds.items()}, "policies": []}
    for stem in args.policies:
        pol = Policy.load(stem)
        traj = rollout_course(pol, cfg.env, num_cars=1, seed=args.seed)[0]
        s = traj.observations[:-1]
        vals = {"F": model.density_ratio(s), "q": model.state_cost(s)}
        out["policies"].append({
            "policy": stem, "steps": int(traj.num_steps), "finished": bool(traj.success),
            "max_lat_acc_g": float(np.max(np.abs(traj.lat_acc_g))),
            "median": {k: float(np.median(v)) for k, v in vals.items()},
            "share_outside_dataset_range": {k: float(np.mean((v < bounds[k][0]) | (v > bounds[k][1]))) for k, v in vals.items()},
            "share_below_q01": {k: float(np.mean(v < bounds[k][0])) for k, v in vals.items()},
            "share_above_q99": {k: float(np.mean(v > bounds[k][1])) for k, v in vals.items()},
        })
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
