"""The ``comfort-irl`` command line.

    comfort-irl reproduce --profile quick --out runs/quick     # the whole paper, one command
    comfort-irl train-experts --profile paper --out RUN        # stage 1
    comfort-irl generate --run RUN                             # stage 2
    comfort-irl irl --run RUN                                  # stage 3
    comfort-irl train-shaped --run RUN                         # stage 4
    comfort-irl controls --run RUN                             # controls: other rewards, a plain trainer
    comfort-irl analyse --run RUN                              # stage 5: tables, figures, report
    comfort-irl drive --out DIR                                # the simulator with a built-in lane keeper
    comfort-irl serve --track zcourse --port 3001              # the simulator as an SCR server
    comfort-irl config --profile quick                         # print a resolved configuration

Every stage command takes ``--set section.key=value`` overrides and ``--simulator
scr://HOST:PORT`` to drive a TORCS (or any SCR server) instead of the built-in simulator.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

__all__ = ["main", "build_parser"]


def _add_config_args(p: argparse.ArgumentParser, *, needs_profile: bool) -> None:
    if needs_profile:
        p.add_argument("--profile", default="paper", help="paper | quick | path to a profile .toml (default: paper)")
    p.add_argument("--config", dest="config_file", default=None, help="a TOML file of overrides, applied after the profile")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one setting, e.g. --set experts.k=3 (repeatable)")
    p.add_argument("--simulator", default=None, help="builtin (default) or scr://HOST:PORT")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="comfort-irl", description="Comfortable driving learned with LogReg-IRL, end to end.")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("reproduce", help="run every stage of the paper into a run directory (resumable)")
    _add_config_args(p, needs_profile=True)
    p.add_argument("--out", required=True, help="run directory")

    p = sub.add_parser("train-experts", help="stage 1: DDPG experts with the hand-written reward")
    _add_config_args(p, needs_profile=True)
    p.add_argument("--out", "--run", dest="run", required=True, help="run directory")

    for name, text in (("generate", "stage 2: expert and baseline trajectories as Minari datasets"),
                       ("irl", "stage 3: LogReg-IRL networks F, q̃, Ṽ and the shaped reward"),
                       ("train-shaped", "stage 4: DDPG with the learned reward only"),
                       ("controls", "controls: hand-written, survival and permuted-label rewards; a plain DDPG"),
                       ("analyse", "stage 5: Tables II–III, Fig. 8, report")):
        p = sub.add_parser(name, help=text, aliases=["analyze"] if name == "analyse" else [])
        _add_config_args(p, needs_profile=False)
        p.add_argument("--run", required=True, help="run directory written by the stages before")

    p = sub.add_parser("drive", help="drive a course with the built-in lane-keeping controller; write figures")
    p.add_argument("--out", default="runs/drive", help="output folder (default runs/drive)")

    p = sub.add_parser("serve", help="serve the built-in simulator over the SCR protocol (UDP)")
    p.add_argument("--track", default="zcourse")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=3001, help="base UDP port; car i listens on port + i")
    p.add_argument("--num-cars", type=int, default=1)
    p.add_argument("--target-speed", type=float, default=None, help="target speed of the built-in env [km/h] (episode start speed)")
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many control steps per car (default: run until killed)")
    p.add_argument("--reply-timeout", type=float, default=None,
                   help="seconds the server waits for a client's reply before stepping with the last controls "
                        "(default 0.01 as TORCS's scr_server; use ~1 when a learning client pauses for updates)")
    p.add_argument("--client-timeout", type=float, default=None, help="seconds of silence after which a car is parked (default 5)")
    p.add_argument("--seed", type=int, default=None, help="seed of the episode starts (car i uses seed + i)")

    p = sub.add_parser("config", help="print the resolved configuration of a profile (JSON) or the field reference")
    _add_config_args(p, needs_profile=True)
    p.add_argument("--describe", action="store_true", help="list every field with its default and help text")
    return ap


def _resolve(args: argparse.Namespace, run: Path | None):
    from ..config import apply_overrides, load_toml, parse_overrides, to_dict
    from .config import load_pipeline_config, load_run_config, pipeline_config_from_data, save_run_config

    profile = getattr(args, "profile", None)
    if run is not None and (run / "config.json").exists() and profile is None:
        cfg = load_run_config(run)
        data = to_dict(cfg)
        data["experts"].pop("env", None)  # derived from [env]: an override of env must not clash with the old copy
        if args.config_file:
            data = apply_overrides(data, load_toml(args.config_file))
        if args.overrides:
            data = apply_overrides(data, parse_overrides(args.overrides))
        if args.simulator:
            data = apply_overrides(data, {"env": {"simulator": args.simulator}})
        cfg = pipeline_config_from_data(data, source=f"{run / 'config.json'} + overrides")
    elif profile is None:
        raise SystemExit(f"comfort-irl: {run}/config.json not found: start the run with `comfort-irl train-experts --out {run}` "
                         "or `comfort-irl reproduce --out RUN`")
    else:
        cfg = load_pipeline_config(profile, config_file=args.config_file, overrides=args.overrides, simulator=args.simulator)
    if run is not None:
        save_run_config(run, cfg)
    return cfg


def _stage(args: argparse.Namespace, name: str) -> int:
    from .manifest import run_stages
    from .stages import STAGE_NAMES, pipeline_stages

    run = Path(args.run)
    cfg = _resolve(args, run)
    upto = STAGE_NAMES.index(name) + 1
    stages = [s for s in pipeline_stages(cfg, progress=not args.no_progress) if s.name in STAGE_NAMES[:upto]]
    report = run_stages(run, stages, targets=[name])
    print(json.dumps({name: report[name]}, indent=2, default=str))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "analyze":
        args.command = "analyse"
    from ..config import ConfigError
    from ..io import ArtifactError
    from .manifest import StageNotComplete

    try:
        if args.command == "reproduce":
            from .stages import reproduce

            run = Path(args.out)
            cfg = _resolve(args, None)
            res = reproduce(run, cfg, progress=not args.no_progress)
            print(f"done in {res['total_wall_s']:.1f} s; report: {run / 'report.md'} and {run / 'report.html'}")
            return 0
        if args.command in ("train-experts", "generate", "irl", "train-shaped", "controls", "analyse"):
            return _stage(args, args.command)
        if args.command == "drive":
            from ..sim.demo import run_demo

            summary = run_demo(Path(args.out))
            print(json.dumps(summary, indent=2, default=str))
            return 0
        if args.command == "serve":
            import logging

            from ..scr.server import serve

            logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
            kwargs = {"track": args.track, "port": args.port, "host": args.host, "num_cars": args.num_cars}
            for arg, key in (("max_steps", "max_steps"), ("reply_timeout", "reply_timeout_s"),
                             ("client_timeout", "client_timeout_s"), ("seed", "seed")):
                if getattr(args, arg) is not None:
                    kwargs[key] = getattr(args, arg)
            if args.target_speed is not None:
                from ..sim.env import EnvConfig

                kwargs["env_config"] = EnvConfig(track=args.track, target_speed_kmh=args.target_speed)
            serve(**kwargs)
            return 0
        if args.command == "config":
            from ..config import describe, to_dict
            from .config import PipelineConfig

            if args.describe:
                print("\n".join(describe(PipelineConfig)))
            else:
                print(json.dumps(to_dict(_resolve(args, None)), indent=2))
            return 0
    except (ConfigError, ArtifactError, StageNotComplete) as exc:
        print(f"comfort-irl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("comfort-irl: interrupted; completed stages are kept, run the same command again to resume", file=sys.stderr)
        return 130
    return 1


if __name__ == "__main__":
    raise SystemExit(main())
