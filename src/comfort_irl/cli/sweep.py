"""``comfort-irl sweep --run RUN --grid GRID.toml``: a grid of settings x seeds over a run
(``experiments.sweep``: RUN/sweep/results.csv, summary, figures)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .command import error
from .options import Command, add_executor_args, executor_of, run_dir, run_numerics, writes


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", type=run_dir, required=True, help="run directory whose completed stages the grid points start from")
    p.add_argument("--grid", required=True, help="grid TOML file (see benchmarks/grids/baseline_noise.toml)")
    p.add_argument("--points", default=None, metavar="I,J,...",
                   help="run only these points of the grid (numbers as in RUN/sweep/points/NN_...); default all")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_executor_args(p)


def _run(args: argparse.Namespace) -> int:
    from ..experiments.sweep import load_grid, run_sweep

    run_numerics(Path(args.run))  # its jobs train: in the run's numerics, as every stage
    only = None
    if args.points is not None:
        try:
            only = [int(x) for x in args.points.split(",")]
        except ValueError:
            return error(f"argument --points: expected comma-separated point numbers, got {args.points!r}")
    grid = load_grid(args.grid)
    with executor_of(args) as executor:
        res = run_sweep(Path(args.run), grid, progress=not args.no_progress, executor=executor, only=only)
    print(json.dumps({k: res[k] for k in ("points", "results_csv", "summary_json", "figures")}, indent=2, default=str))
    return 0


COMMANDS = (Command("sweep", "a grid of settings x seeds over a run (sweep/results.csv, summary, figures)", _arguments, _run,
                    writes("run")),)
