"""Built-in simulator against real TORCS 1.3.7: the same expert policies, the same noise seeds.

A thin caller of ``comfort_irl.experiments.torcs_compare`` (the drive of ``comfort-irl torcs
compare``, which writes RUN/torcs/compare.json for the report): here the output goes to OUT and
the diagnostic ``--policy-z-shift`` is available (the policies read TORCS's z − shift; the
trajectories keep TORCS's z), which the command, feeding the report, does not offer. Prints one
JSON object; writes OUT/torcs_vs_builtin.json and the overlay figure OUT/torcs_vs_builtin.png.

Usage: .venv/bin/python benchmarks/torcs_vs_builtin.py --run runs/paper [--out runs/torcs-compare]
       [--dir LOCAL_TORCS_DIR] [--torcs-src SRC] [--experts 10] [--port 3601] [--seed 0] [--policy-z-shift 0.0923]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, help="run directory with experts/expert_XX.safetensors")
    ap.add_argument("--out", default="runs/torcs-compare")
    ap.add_argument("--dir", default=None)
    ap.add_argument("--torcs-src", default=None)
    ap.add_argument("--experts", type=int, default=10)
    ap.add_argument("--port", type=int, default=3601)
    ap.add_argument("--policy-z-shift", type=float, default=0.0,
                    help="diagnostic: subtract this from TORCS's z before the policy reads it (the trajectories keep "
                         "TORCS's z); tests whether the z difference between the simulators explains a failure")
    ap.add_argument("--seed", type=int, default=0, help="rollout seed of expert k: seed + k (both simulators)")
    args = ap.parse_args()

    from comfort_irl.io import write_json
    from comfort_irl.pipeline.config import load_run_config
    from comfort_irl.experiments.torcs_compare import drive_experts, expert_stems, plot_overlay, summarize_drive
    from comfort_irl.sim.track import load_track
    from comfort_irl.torcs.install import TorcsError, build_robot, load_install

    run, out = Path(args.run), Path(args.out)
    env_cfg = load_run_config(run).env
    track = load_track(env_cfg.track)
    stems = expert_stems(run, args.experts)
    out.mkdir(parents=True, exist_ok=True)
    try:
        inst = load_install(args.dir)
    except (TorcsError, FileNotFoundError):
        inst = build_robot(args.dir, args.torcs_src)
    rows, pairs = drive_experts(stems, env_cfg, inst, out / "torcs-run", port=args.port, seed=args.seed,
                                policy_z_shift=args.policy_z_shift)
    result = {"benchmark": "torcs_vs_builtin", "run": str(run), "track": env_cfg.track, "experts": len(stems),
              "policy_z_shift_m": args.policy_z_shift, "summary": summarize_drive(rows), "trajectories": rows}
    write_json(out / "torcs_vs_builtin.json", result)
    plot_overlay(pairs, stems[0].name, track.half_width_m, track.name, out / "torcs_vs_builtin.png")
    print(json.dumps({k: result[k] for k in ("benchmark", "run", "track", "experts", "policy_z_shift_m", "summary")},
                     indent=2))


if __name__ == "__main__":
    main()
