"""``comfort-irl reproduce`` and the paper's stage commands (train-experts, generate, irl,
train-shaped, controls, grid, analyse): each runs its stage and the stages before it that are not
complete with the same configuration (``jobs.manifest``), under ``--simulator torcs`` inside the
TORCS races the command starts (``torcs_session``)."""

from __future__ import annotations

import argparse
import json
from contextlib import nullcontext
from pathlib import Path

from .options import Command, add_config_args, add_executor_args, executor_of, out_dir, resolve, run_dir, writes
from .torcs_session import torcs_port, torcs_simulator

STAGE_COMMANDS = (("train-experts", "stage 1: DDPG experts with the hand-written reward"),
                  ("generate", "stage 2: expert and baseline trajectories as Minari datasets"),
                  ("irl", "stage 3: LogReg-IRL networks F, q̃, Ṽ and the shaped reward"),
                  ("train-shaped", "stage 4: DDPG with the learned reward only"),
                  ("controls", "controls: hand-written, survival and permuted-label rewards; a plain DDPG"),
                  ("grid", "the 2 x 2 grid, actor bound x stop, of the learned reward and every control ([grid])"),
                  ("analyse", "stage 5: Tables II–III, Fig. 8, report"))
TRAINS_JOBS = ("train-experts", "train-shaped", "controls", "grid")  # stages whose independent jobs an executor runs


def _session(args: argparse.Namespace, run: Path, new_run: bool):
    """(config, the context the stages run in): with ``--simulator torcs[:PORT]`` the TORCS races
    (the config drives their ``scr://`` address), else nothing."""
    port = torcs_port(args.simulator)
    cfg = resolve(args, None if new_run else run)
    return cfg, (nullcontext() if port is None else torcs_simulator(cfg, run, port, torcs_dir=args.torcs_dir))


def _reproduce_arguments(p: argparse.ArgumentParser) -> None:
    add_config_args(p, needs_profile=True)
    add_executor_args(p)
    p.add_argument("--out", type=out_dir, required=True, help="run directory")


def _reproduce(args: argparse.Namespace) -> int:
    from ..pipeline.stages import reproduce

    run = Path(args.out)
    cfg, session = _session(args, run, new_run=True)
    with executor_of(args) as executor, session:
        res = reproduce(run, cfg, progress=not args.no_progress, executor=executor)
    print(f"done in {res['total_wall_s']:.1f} s; report: {run / 'report.md'} and {run / 'report.html'}")
    return 0


def _stage_arguments(name: str):
    def arguments(p: argparse.ArgumentParser) -> None:
        if name == "train-experts":  # the first stage starts a run: a profile, --out (or --run)
            add_config_args(p, needs_profile=True)
            p.add_argument("--out", "--run", dest="run", type=out_dir, required=True, help="run directory")
        else:
            add_config_args(p, needs_profile=False)
            p.add_argument("--run", type=run_dir, required=True, help="run directory written by the stages before")
        if name in TRAINS_JOBS:
            add_executor_args(p)

    return arguments


def _stage_body(name: str):
    def body(args: argparse.Namespace) -> int:
        from ..jobs.manifest import run_stages
        from ..pipeline.stages import STAGE_NAMES, pipeline_stages

        run = Path(args.run)
        cfg, session = _session(args, run, new_run=False)
        upto = STAGE_NAMES.index(name) + 1
        with executor_of(args) if name in TRAINS_JOBS else nullcontext() as executor, session:
            stages = [s for s in pipeline_stages(cfg, progress=not args.no_progress, run_dir=run, executor=executor)
                      if s.name in STAGE_NAMES[:upto]]
            report = run_stages(run, stages, targets=[name])
        print(json.dumps({name: report[name]}, indent=2, default=str))
        return 0

    return body


COMMANDS = (
    Command("reproduce", "run every stage of the paper into a run directory (resumable)", _reproduce_arguments, _reproduce,
            writes("out")),
    *(Command(name, text, _stage_arguments(name), _stage_body(name), writes("run"),
              aliases=("analyze",) if name == "analyse" else ()) for name, text in STAGE_COMMANDS),
)
