"""Cost of ``comfort-irl transfer``: the learned reward and the control on four courses, the run's
shaped seeds on each; prints one JSON object (wall time, per-course rates and a_y, what the reward
model sees there). Target (issue 14): four courses, 5 seeds each, within 10 minutes on 2 cores.

    python benchmarks/transfer.py --run runs/paper            # a finished paper-profile run
    python benchmarks/transfer.py --run runs/paper --tracks zcourse,arc --fresh   # the own course: cells copied

It writes into RUN/transfer like the command (``--fresh`` first removes the cells and checkpoints of
the listed courses other than the run's own, so the time is that of training them, not of reading
them back or resuming from a finished checkpoint).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

DEFAULT_TRACKS = "multibend,lane_change,bend_r150_left,bend_r300_right"  # none of them the training course
TARGET_S = 600.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, help="a finished run directory (paper profile for the issue's target)")
    ap.add_argument("--tracks", default=DEFAULT_TRACKS, help=f"comma-separated courses (default {DEFAULT_TRACKS})")
    ap.add_argument("--control", default="kai")
    ap.add_argument("--fresh", action="store_true", help="remove the listed courses' transfer cells first")
    args = ap.parse_args()

    from comfort_irl.pipeline.config import load_run_config
    from comfort_irl.experiments.transfer import TRANSFER_DIR, run_transfer
    from comfort_irl.sim.track import load_track

    run = Path(args.run)
    cfg = load_run_config(run)
    tracks = args.tracks.split(",")
    if args.fresh:
        own = load_track(cfg.env.track).name
        for t in tracks:
            name = load_track(t).name
            if name != own:
                # the cell records, policies and figures, and the checkpoints a cell would resume from
                for pattern in (f"{name}_*", f"policy_{name}_*", f"fig7_{name}_*", f"checkpoint_{name}_*"):
                    for f in (run / TRANSFER_DIR).glob(pattern):
                        if f.is_file():
                            f.unlink()
    t0 = time.perf_counter()
    res = run_transfer(run, tracks, cfg.env, cfg.shaped, comfort=cfg.comfort, control=args.control, normalisation=cfg.controls.normalisation,
                       progress=False)
    wall = time.perf_counter() - t0
    rows = []
    for c in res["courses"]:
        for r in c["conditions"]:
            sm = r["summary"]
            rows.append({"track": c["track"], "reward": r["reward"], "floor_g": c["centripetal_floor_g"], "n": r["n"],
                         "finished": sm["success_rate"], "comfortable": sm["comfort_rate"],
                         "max_lat_acc_g_median": sm["max_lat_acc_g"]["median"], "max_lat_acc_g_ci95": sm["max_lat_acc_g"]["ci95"],
                         "floor_ratio_median": (r.get("floor_ratio") or {}).get("median"),
                         "steps_outside_training_range": c["sensors"]["steps_outside_frac"]})
    print(json.dumps({"benchmark": "transfer", "run": str(run), "tracks": tracks, "seeds": res["seeds"],
                      "wall_s": round(wall, 1), "target_s": TARGET_S, "met": wall <= TARGET_S, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
