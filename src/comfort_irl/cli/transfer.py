"""``comfort-irl transfer --run RUN --tracks A,B``: the learned reward on other courses, one
trainer's DDPG per course beside a hand-reward control (``experiments.transfer``); then the
report is refreshed when the analyse stage had run (it reads the transfer summary)."""

from __future__ import annotations

import argparse
import json

from .options import Command, add_executor_args, experiment_run, nonnegative_int, run_dir, seed_list, track_list, writes


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", type=run_dir, required=True, help="run directory with a trained reward model")
    p.add_argument("--tracks", type=track_list, required=True, help="comma-separated track names or track TOML files")
    p.add_argument("--control", choices=["kai", "tutorial", "survival"], default="kai",
                   help="the hand-reward control trained beside the learned reward (default kai)")
    p.add_argument("--trainer", choices=["plain", "constrained", "discriminating"], default=None,
                   help="the DDPG of every cell: plain (the paper's), constrained (CAPS, mirror) or discriminating (plain "
                        "with pink exploration noise); default: shaped.trainer")
    p.add_argument("--seeds", type=seed_list, default=None, help="comma-separated seeds (default: the shaped stage's)")
    p.add_argument("--workers", type=nonnegative_int, default=None, help="parallel processes (default: shaped.workers)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_executor_args(p)


def _run(args: argparse.Namespace) -> int:
    from ..experiments.transfer import TRANSFER_DIR, run_transfer

    with experiment_run(args) as (run, cfg, executor):
        res = run_transfer(run, args.tracks, cfg.env, cfg.shaped, comfort=cfg.comfort, control=args.control, normalisation=cfg.controls.normalisation,
                           seeds=args.seeds, workers=args.workers, progress=not args.no_progress, executor=executor,
                           trainer=args.trainer or cfg.shaped.trainer)
    rows = [{"track": c["track"], **{f"{r['reward']}_{k}": r["summary"][k] for r in c["conditions"]
                                     for k in ("success_rate", "comfort_rate")}} for c in res["courses"]]
    print(json.dumps({"transfer": rows, "summary": str(run / TRANSFER_DIR / "summary.json")}, indent=2))
    return 0


COMMANDS = (Command("transfer", "the learned reward on other courses: one trainer's DDPG per course, beside a hand-reward "
                                "control (no new IRL)", _arguments, _run, writes("run")),)
