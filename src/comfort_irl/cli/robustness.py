"""``comfort-irl robustness --run RUN``: the learned reward and a control under the plain trainer on
the 2 x 2 grid actor bound x stop rule (``experiments.robustness``); then the report is refreshed
when the analyse stage had run."""

from __future__ import annotations

import argparse
import json

from .options import Command, add_executor_args, bound_list, experiment_run, nonnegative_int, run_dir, writes


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", type=run_dir, required=True, help="run directory with a trained reward model")
    p.add_argument("--bounds", type=bound_list, default=None,
                   help="comma-separated actor bounds [fraction of the steering lock] (default: shaped.plain_action_scale,0.25)")
    p.add_argument("--controls", type=_controls, default=None,
                   help="comma-separated controls beside the learned reward, any of kai, tutorial, survival, permuted, "
                        "oracle (default: all of them: the hand rewards, the lower bounds and the upper bound)")
    p.add_argument("--control", choices=["kai", "tutorial", "survival", "permuted", "oracle"], default=None,
                   help="one control only (the older form of --controls)")
    p.add_argument("--trainer", choices=["plain", "discriminating"], default=None,
                   help="the trainer (default: the shaped stage's when it is plain or discriminating, else plain)")
    p.add_argument("--workers", type=nonnegative_int, default=None, help="parallel processes (default: controls.workers)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_executor_args(p)


def _controls(text: str) -> tuple[str, ...]:
    from ..experiments.robustness import DEFAULT_CONTROLS

    names = tuple(t.strip() for t in text.split(",") if t.strip())
    bad = [n for n in names if n not in DEFAULT_CONTROLS]
    if bad or not names or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"{text!r}: expected distinct controls among {', '.join(DEFAULT_CONTROLS)}")
    return names


def _run(args: argparse.Namespace) -> int:
    from ..experiments.robustness import DEFAULT_CONTROLS, ROBUSTNESS_DIR, run_robustness

    if args.control and args.controls:
        raise SystemExit("comfort-irl robustness: give --controls or --control, not both")
    controls = (args.control,) if args.control else (args.controls or DEFAULT_CONTROLS)
    with experiment_run(args) as (run, cfg, executor):
        res = run_robustness(run, cfg.shaped, cfg.controls, cfg.env, comfort=cfg.comfort, bounds=args.bounds, control=controls, trainer=args.trainer,
                             workers=args.workers, progress=not args.no_progress, executor=executor)
    print(json.dumps({"robustness": [{k: r[k] for k in ("bound", "stop", "reward", "n", "comfortable", "finished")}
                                     for r in res["rows"]], "summary": str(run / ROBUSTNESS_DIR / "summary.json")}, indent=2))
    return 0


COMMANDS = (Command("robustness", "the learned reward and its controls under the plain trainer on a 2 x 2 grid: actor bound x "
                                  "stop rule (first finish, whole budget)", _arguments, _run, writes("run")),)
