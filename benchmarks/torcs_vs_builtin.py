"""Built-in simulator against real TORCS 1.3.7: the same expert policies, the same noise seeds.

Each expert of a run directory (RUN/experts/expert_XX) drives the course once per noise level
(the paper's +-0.01 expert and +-0.2 baseline steering noise, uniform) with the same rollout
seed in both simulators (``comfort_irl.rollout.rollout_course``: the same noise sequence per
control step), in the built-in env and through ``SCRClientEnv`` on TORCS (our comfort_scr
robot, the exported course, rolling start to 80 km/h at the line, reply timeout 1 s). Per
trajectory: finished, distance, max |a_y| proxy and physical (after the 1 s start transient),
and the RMS difference of the lateral position (trackPos x half width) along distRaced over
the distance both drove. Prints one JSON object; writes RUN_OUT/torcs_vs_builtin.json and the
overlay figure RUN_OUT/torcs_vs_builtin.png (lateral position along distRaced, one expert).

Usage: .venv/bin/python benchmarks/torcs_vs_builtin.py --run runs/paper [--out runs/torcs-compare]
       [--dir LOCAL_TORCS_DIR] [--torcs-src SRC] [--experts 10] [--port 3601]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

NOISE = {"expert": 0.01, "baseline": 0.2}


def metrics(t, half_width: float) -> dict:
    from comfort_irl.rollout.comfort import max_abs_after

    dt = float(t.meta.get("control_dt_s", 0.02))
    return {"finished": bool(t.success), "distance_m": round(float(t.dist_raced[-1]), 2), "steps": t.num_steps,
            "max_abs_ay_proxy_g": round(max_abs_after(t.lat_acc_proxy_g, dt), 4),
            "max_abs_ay_physical_g": round(max_abs_after(t.lat_acc_g, dt), 4)}


def lateral_rms(a, b, half_width: float) -> float:
    """RMS of the lateral-position difference [m] on a 0.5 m grid of distRaced both covered."""
    da, ya = np.asarray(a.dist_raced), a.observations[1:, 25] * half_width
    db, yb = np.asarray(b.dist_raced), b.observations[1:, 25] * half_width
    lo, hi = max(da[0], db[0], 0.0), min(da[-1], db[-1])
    if hi - lo < 1.0:
        return float("nan")
    grid = np.arange(lo, hi, 0.5)
    return float(np.sqrt(np.mean((np.interp(grid, da, ya) - np.interp(grid, db, yb)) ** 2)))


class _ZShifted:
    """A policy that reads z - shift (diagnostic only, see --policy-z-shift)."""

    def __init__(self, policy, shift: float) -> None:
        self.policy, self.shift = policy, shift

    def __call__(self, obs):
        o = np.array(obs, dtype=np.float32, copy=True)
        o[..., 30] -= self.shift
        return self.policy(o)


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

    import dataclasses

    from comfort_irl.agents.policy import Policy
    from comfort_irl.io import atomic_write_text
    from comfort_irl.pipeline.config import load_run_config
    from comfort_irl.rollout import rollout_course
    from comfort_irl.rollout.figures import pyplot, save_figure
    from comfort_irl.sim.track import load_track
    from comfort_irl.torcs.install import TorcsError, build_robot, load_install
    from comfort_irl.torcs.race import TorcsServer
    from comfort_irl.torcs.trackxml import export_track

    run = Path(args.run)
    env_cfg = load_run_config(run).env
    half = load_track(env_cfg.track).half_width_m
    stems = sorted(p.with_suffix("") for p in (run / "experts").glob("expert_*.safetensors"))[: args.experts]
    if not stems:
        raise SystemExit(f"{run}/experts: no expert_*.safetensors")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, pairs = [], {}
    with tempfile.TemporaryDirectory(prefix="torcs-cmp-") as tmp:
        root = Path(args.dir) if args.dir else Path(tmp) / "local"
        try:
            inst = load_install(root)
        except (TorcsError, FileNotFoundError):
            inst = build_robot(root, args.torcs_src)
        export_track(env_cfg.track, inst.data)
        torcs_cfg = dataclasses.replace(env_cfg, simulator=f"scr://127.0.0.1:{args.port}")
        with TorcsServer(inst, out / "torcs-run", load_track(env_cfg.track).name, port=args.port,
                         reply_timeout_ms=1000.0, connect_timeout_s=60.0):
            for k, stem in enumerate(stems):
                policy = Policy.load(stem)
                torcs_policy = policy if not args.policy_z_shift else _ZShifted(policy, args.policy_z_shift)
                for cls, w in NOISE.items():
                    seed = args.seed + k
                    tb = rollout_course(policy, env_cfg, seed=seed, steer_noise=w)[0]
                    tt = rollout_course(torcs_policy, torcs_cfg, seed=seed, steer_noise=w)[0]
                    pairs[(stem.name, cls)] = (tb, tt)
                    rows.append({"expert": stem.name, "class": cls, "noise": w, "seed": seed,
                                 "builtin": metrics(tb, half), "torcs": metrics(tt, half),
                                 "rms_lateral_diff_m": round(lateral_rms(tb, tt, half), 4)})

    def agg(cls: str, sim: str, key: str):
        v = np.array([r[sim][key] for r in rows if r["class"] == cls], dtype=float)
        return round(float(np.nanmedian(v)), 4)

    summary = {}
    for cls in NOISE:
        sel = [r for r in rows if r["class"] == cls]
        summary[cls] = {
            "n": len(sel),
            "finished": {s: sum(r[s]["finished"] for r in sel) for s in ("builtin", "torcs")},
            "median_distance_m": {s: agg(cls, s, "distance_m") for s in ("builtin", "torcs")},
            "median_max_abs_ay_proxy_g": {s: agg(cls, s, "max_abs_ay_proxy_g") for s in ("builtin", "torcs")},
            "median_max_abs_ay_physical_g": {s: agg(cls, s, "max_abs_ay_physical_g") for s in ("builtin", "torcs")},
            "median_rms_lateral_diff_m": round(float(np.nanmedian([r["rms_lateral_diff_m"] for r in sel])), 4),
        }
    result = {"benchmark": "torcs_vs_builtin", "run": str(run), "track": env_cfg.track, "experts": len(stems),
              "policy_z_shift_m": args.policy_z_shift,
              "summary": summary, "trajectories": rows}
    atomic_write_text(out / "torcs_vs_builtin.json", json.dumps(result, indent=2))

    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    name = stems[0].name
    for ax, cls in zip(axes, NOISE):
        tb, tt = pairs[(name, cls)]
        for t, label, style in ((tb, "built-in", "-"), (tt, "TORCS 1.3.7", "--")):
            ax.plot(t.dist_raced, t.observations[1:, 25] * half, style, label=label)
        ax.axhline(half, color="k", lw=0.5), ax.axhline(-half, color="k", lw=0.5)
        ax.set_ylabel(f"lateral position [m]\n{cls} (noise {NOISE[cls]})")
        ax.legend(loc="upper right")
    axes[-1].set_xlabel("distRaced [m]")
    fig.suptitle(f"{name}, same noise seed: built-in vs TORCS on {env_cfg.track}")
    save_figure(fig, out / "torcs_vs_builtin.png")
    print(json.dumps({k: result[k] for k in ("benchmark", "run", "track", "experts", "policy_z_shift_m", "summary")},
                     indent=2))


if __name__ == "__main__":
    main()
