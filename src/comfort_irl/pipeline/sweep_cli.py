"""``comfort-irl sweep`` and the executor options of the commands that train independent jobs.

The parser pieces and the handler live here to keep ``cli.py`` to the stage commands; ``cli``
adds them with its own option types and its one-line error.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Callable

__all__ = ["add_executor_args", "executor_from_args", "add_sweep_parser", "run_sweep_command"]


def add_executor_args(p: argparse.ArgumentParser, nonnegative_int: Callable[[str], int]) -> None:
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="where the independent jobs run: local processes (default) or Ray tasks (pip install 'comfort-irl[ray]')")
    p.add_argument("--ray-address", default=None, metavar="auto|HOST:PORT",
                   help="the Ray cluster to use (default: RAY_ADDRESS, else a Ray instance started for this command)")
    p.add_argument("--ray-max-retries", type=nonnegative_int, default=3,
                   help="times a Ray task whose worker died is retried (default 3)")


def executor_from_args(args: argparse.Namespace) -> Any:
    """The executor the options ask for; None for the local default (each stage's ``workers``)."""
    from .executor import make_executor

    if args.executor == "local":
        if args.ray_address:
            raise ValueError(f"--ray-address {args.ray_address}: only with --executor ray")
        return None
    return make_executor("ray", address=args.ray_address, max_retries=args.ray_max_retries)


def add_sweep_parser(sub: Any, run_dir: Callable[[str], str], nonnegative_int: Callable[[str], int]) -> None:
    p = sub.add_parser("sweep", help="a grid of settings x seeds over a run (sweep/results.csv, summary, figures)")
    p.add_argument("--run", type=run_dir, required=True, help="run directory whose completed stages the grid points start from")
    p.add_argument("--grid", required=True, help="grid TOML file (see benchmarks/grids/baseline_noise.toml)")
    p.add_argument("--points", default=None, metavar="I,J,...",
                   help="run only these points of the grid (numbers as in RUN/sweep/points/NN_...); default all")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_executor_args(p, nonnegative_int)


def run_sweep_command(args: argparse.Namespace, error: Callable[[str], int]) -> int:
    from .sweep import load_grid, run_sweep

    only = None
    if args.points is not None:
        try:
            only = [int(x) for x in args.points.split(",")]
        except ValueError:
            return error(f"argument --points: expected comma-separated point numbers, got {args.points!r}")
    grid = load_grid(args.grid)
    executor = executor_from_args(args)
    try:
        res = run_sweep(Path(args.run), grid, progress=not args.no_progress, executor=executor, only=only)
    finally:
        if executor is not None:
            executor.close()
    print(json.dumps({k: res[k] for k in ("points", "results_csv", "summary_json", "figures")}, indent=2, default=str))
    return 0
