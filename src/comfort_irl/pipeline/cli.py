"""The ``comfort-irl`` command line.

    comfort-irl reproduce --profile quick --out runs/quick     # the whole paper, one command
    comfort-irl train-experts --profile paper --out RUN        # stage 1
    comfort-irl generate --run RUN                             # stage 2
    comfort-irl irl --run RUN                                  # stage 3
    comfort-irl train-shaped --run RUN                         # stage 4
    comfort-irl controls --run RUN                             # controls: other rewards, a plain trainer
    comfort-irl analyse --run RUN                              # stage 5: tables, figures, report
    comfort-irl sweep --run RUN --grid GRID.toml               # a grid of settings x seeds (sweep/)
    comfort-irl drive --out DIR [--track NAME]                 # the simulator with a built-in lane keeper
    comfort-irl serve --track zcourse --port 3001              # the simulator as an SCR server
    comfort-irl config --profile quick                         # print a resolved configuration
    comfort-irl tracks [--speed 80]                            # the courses, their floors v²/R_min
    comfort-irl tracks generate --seed 7 --out c.toml          # a seeded random course
    comfort-irl torcs build | export-track T | serve --track zcourse --port 3001   # real TORCS 1.3.7
    comfort-irl torcs compare --run RUN [--torcs-run TRUN] [--no-drive]            # built-in vs TORCS, for the report
    comfort-irl repair --run RUN                               # a corrupt manifest.json/config.json from its backup

Every stage command takes ``--set section.key=value`` overrides and ``--simulator
scr://HOST:PORT`` to drive a TORCS (or any SCR server) instead of the built-in simulator, or
``--simulator torcs[:PORT]`` to have the command start (and stop) its own TORCS races. The
commands that train independent jobs (reproduce, train-experts, train-shaped, controls, sweep, transfer)
take ``--executor local|ray`` and ``--ray-address auto|HOST:PORT`` (or ``RAY_ADDRESS``): the
same jobs, the same records, on this machine's cores or a Ray cluster.

A bad value ends the command with one line ``comfort-irl: error: ...`` on stderr, naming the
option and what was expected, and exit status 2: the option types below check what is cheap
to check before anything runs, and ``main`` (through ``command.guarded``) turns every error of
the layers below into that line too; ``--debug`` or COMFORT_IRL_DEBUG=1 adds the traceback.
A command that writes a run directory holds its lock (``runlock``, RUN/.lock) from start to end:
a second one on the same run exits at once naming the holder.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Callable, NoReturn, Sequence

from .command import PROG, add_debug_option, error as _error, guarded, one_line as _one_line
from .sweep_cli import add_executor_args, add_sweep_parser, executor_from_args, run_sweep_command
from .torcs_sim import command_session, torcs_port
from .tracks_cli import add_tracks_parser, run_tracks

__all__ = ["main", "build_parser"]

class _Parser(argparse.ArgumentParser):
    """argparse with its errors as the one ``comfort-irl: error: ...`` line (no usage block)."""

    def error(self, message: str) -> NoReturn:
        print(f"{PROG}: error: {_one_line(message)} (see `{self.prog} --help`)", file=sys.stderr)
        raise SystemExit(2)


# Option types: each returns the parsed value or raises ArgumentTypeError saying what was
# expected; argparse prefixes the option's name ("argument --port: ...").

def _number(kind: Callable[[str], float | int], what: str, ok: Callable[[float], bool]) -> Callable[[str], float | int]:
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not ok(v):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v

    parse.__name__ = what  # argparse names the type in some messages
    return parse


_port = _number(int, "a UDP port, an integer in 0..65535 (0: the OS picks)", lambda v: 0 <= v <= 65535)
_positive_int = _number(int, "an integer >= 1", lambda v: v >= 1)
_nonnegative_int = _number(int, "an integer >= 0", lambda v: v >= 0)
_positive_float = _number(float, "a finite number > 0", lambda v: math.isfinite(v) and v > 0)


def _track(text: str) -> str:
    from ..sim.track import TrackError, load_track

    try:
        load_track(text)
    except TrackError as exc:
        raise argparse.ArgumentTypeError(f"expected a track name or track TOML file: {exc}") from None
    return text


def _track_list(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"expected comma-separated track names or track TOML files, got {text!r}")
    return [_track(t) for t in names]


def _seed_list(text: str) -> list[int]:
    try:
        seeds = [int(t) for t in text.split(",")]
    except ValueError:
        seeds = []
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"expected distinct comma-separated integers >= 0, e.g. 100,101, got {text!r}")
    return seeds


def _bound_list(text: str) -> list[float]:
    try:
        bounds = [float(t) for t in text.split(",")]
    except ValueError:
        bounds = []
    if not bounds or any(not 0 < b <= 1 for b in bounds) or len(set(bounds)) != len(bounds):
        raise argparse.ArgumentTypeError(f"expected distinct comma-separated fractions in (0, 1], e.g. 0.1,0.25, got {text!r}")
    return bounds


def _profile(text: str) -> str:
    from importlib import resources

    shipped = sorted(p.name[:-5] for p in resources.files("comfort_irl.pipeline").joinpath("profiles").iterdir()
                     if p.name.endswith(".toml"))
    if text in shipped:
        return text
    if text.endswith(".toml"):
        if not Path(text).is_file():
            raise argparse.ArgumentTypeError(f"profile file {text!r} does not exist")
        return text
    raise argparse.ArgumentTypeError(f"expected {' | '.join(shipped)} or the path of a profile .toml file, got {text!r}")


def _override(text: str) -> str:
    key, eq, _ = text.partition("=")
    if not eq or not all(key.strip().split(".")):
        raise argparse.ArgumentTypeError(f"expected SECTION.KEY=VALUE (e.g. experts.k=3), got {text!r}")
    return text


def _simulator(text: str) -> str:
    if text == "builtin" or (text.startswith("scr://") and text[len("scr://"):].rpartition(":")[2].isdigit()):
        return text
    try:
        if torcs_port(text) is not None:
            return text
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    raise argparse.ArgumentTypeError(f"expected builtin, scr://HOST:PORT, torcs or torcs:PORT, got {text!r}")


def _out_dir(text: str) -> str:
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"expected a directory to write into, got {text!r}, which is a file")
    return text


def _run_dir(text: str) -> str:
    p = Path(text)
    start = "start one with `comfort-irl train-experts --out RUN` or `comfort-irl reproduce --out RUN`"
    if not p.is_dir():
        raise argparse.ArgumentTypeError(f"expected a run directory, got {text!r}, which does not exist; {start}")
    if not (p / "config.json").is_file():
        raise argparse.ArgumentTypeError(f"expected a run directory with config.json, found none in {text!r}; {start}")
    return text


def _add_config_args(p: argparse.ArgumentParser, *, needs_profile: bool) -> None:
    if needs_profile:
        p.add_argument("--profile", type=_profile, default="paper", help="paper | history | quick | path to a profile .toml (default: paper)")
    p.add_argument("--config", dest="config_file", default=None, help="a TOML file of overrides, applied after the profile")
    p.add_argument("--set", dest="overrides", action="append", default=[], type=_override, metavar="SECTION.KEY=VALUE",
                   help="override one setting, e.g. --set experts.k=3 (repeatable)")
    p.add_argument("--simulator", type=_simulator, default=None,
                   help="builtin (default), scr://HOST:PORT (an SCR server you run), or torcs[:PORT] (the command starts "
                        "TORCS races on 127.0.0.1:PORT.. itself, default port 3001; build it first: comfort-irl torcs build)")
    p.add_argument("--torcs-dir", default=None, help="local TORCS dir for --simulator torcs (default: comfort-irl torcs build's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog=PROG, description="Comfortable driving learned with LogReg-IRL, end to end.")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("reproduce", help="run every stage of the paper into a run directory (resumable)")
    _add_config_args(p, needs_profile=True)
    add_executor_args(p, _nonnegative_int)
    p.add_argument("--out", type=_out_dir, required=True, help="run directory")

    p = sub.add_parser("train-experts", help="stage 1: DDPG experts with the hand-written reward")
    _add_config_args(p, needs_profile=True)
    add_executor_args(p, _nonnegative_int)
    p.add_argument("--out", "--run", dest="run", type=_out_dir, required=True, help="run directory")

    for name, text in (("generate", "stage 2: expert and baseline trajectories as Minari datasets"),
                       ("irl", "stage 3: LogReg-IRL networks F, q̃, Ṽ and the shaped reward"),
                       ("train-shaped", "stage 4: DDPG with the learned reward only"),
                       ("controls", "controls: hand-written, survival and permuted-label rewards; a plain DDPG"),
                       ("analyse", "stage 5: Tables II–III, Fig. 8, report")):
        p = sub.add_parser(name, help=text, aliases=["analyze"] if name == "analyse" else [])
        _add_config_args(p, needs_profile=False)
        p.add_argument("--run", type=_run_dir, required=True, help="run directory written by the stages before")
        if name in ("train-shaped", "controls"):
            add_executor_args(p, _nonnegative_int)

    add_sweep_parser(sub, _run_dir, _nonnegative_int)

    p = sub.add_parser("transfer", help="the learned reward on other courses: one trainer's DDPG per course, "
                                        "beside a hand-reward control (no new IRL)")
    p.add_argument("--run", type=_run_dir, required=True, help="run directory with a trained reward model")
    p.add_argument("--tracks", type=_track_list, required=True, help="comma-separated track names or track TOML files")
    p.add_argument("--control", choices=["kai", "tutorial", "survival"], default="kai",
                   help="the hand-reward control trained beside the learned reward (default kai)")
    p.add_argument("--trainer", choices=["plain", "constrained"], default=None,
                   help="the DDPG of every cell: plain (the paper's) or constrained (CAPS, mirror); default: shaped.trainer")
    p.add_argument("--seeds", type=_seed_list, default=None, help="comma-separated seeds (default: the shaped stage's)")
    p.add_argument("--workers", type=_nonnegative_int, default=None, help="parallel processes (default: shaped.workers)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_executor_args(p, _nonnegative_int)

    p = sub.add_parser("robustness", help="the learned reward and a control under the plain trainer on a 2 x 2 grid: "
                                          "actor bound x stop rule (first finish, whole budget)")
    p.add_argument("--run", type=_run_dir, required=True, help="run directory with a trained reward model")
    p.add_argument("--bounds", type=_bound_list, default=None,
                   help="comma-separated actor bounds [fraction of the steering lock] (default: shaped.plain_action_scale,0.25)")
    p.add_argument("--control", choices=["kai", "tutorial", "survival"], default="kai", help="the control (default kai)")
    p.add_argument("--workers", type=_nonnegative_int, default=None, help="parallel processes (default: controls.workers)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_executor_args(p, _nonnegative_int)

    p = sub.add_parser("drive", help="drive a course with the built-in lane-keeping controller; write figures")
    p.add_argument("--out", type=_out_dir, default="runs/drive", help="output folder (default runs/drive)")
    p.add_argument("--track", type=_track, default="zcourse", help="track name or track TOML file (default zcourse)")

    p = sub.add_parser("serve", help="serve the built-in simulator over the SCR protocol (UDP)")
    p.add_argument("--track", type=_track, default="zcourse", help="track name or track TOML file (default zcourse)")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=_port, default=3001, help="base UDP port; car i listens on port + i")
    p.add_argument("--num-cars", type=_positive_int, default=1)
    p.add_argument("--target-speed", type=_positive_float, default=None, help="target speed of the built-in env [km/h] (episode start speed)")
    p.add_argument("--max-steps", type=_positive_int, default=None, help="stop after this many control steps per car (default: run until killed)")
    p.add_argument("--reply-timeout", type=_positive_float, default=None,
                   help="seconds the server waits for a client's reply before stepping with the last controls "
                        "(default 0.01 as TORCS's scr_server; use ~1 when a learning client pauses for updates)")
    p.add_argument("--client-timeout", type=_positive_float, default=None, help="seconds of silence after which a car is parked (default 5)")
    p.add_argument("--seed", type=_nonnegative_int, default=None, help="seed of the episode starts (car i uses seed + i)")

    add_tracks_parser(sub, positive_float=_positive_float, nonnegative_int=_nonnegative_int, track=_track)
    from ..torcs.commands import add_parser as add_torcs_parser

    add_torcs_parser(sub, _port, _track)

    p = sub.add_parser("config", help="print the resolved configuration of a profile (JSON) or the field reference")
    _add_config_args(p, needs_profile=True)
    p.add_argument("--describe", action="store_true", help="list every field with its default and help text")

    from .repair import add_repair_parser

    add_repair_parser(sub)
    add_debug_option(ap)  # after every subcommand exists: it is added to each of them too
    return ap


def _resolve(args: argparse.Namespace, run: Path | None):
    from ..config import ConfigError, apply_overrides, load_toml, parse_overrides, to_dict
    from ..sim.track import TrackError, load_track
    from .config import load_pipeline_config, load_run_config, pipeline_config_from_data, save_run_config

    port = torcs_port(getattr(args, "simulator", None))
    if port is not None:  # the stages drive the TORCS races torcs_sim starts
        args.simulator = f"scr://127.0.0.1:{port}"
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
        raise ConfigError(f"--run {run}: config.json not found: start the run with `comfort-irl train-experts --out {run}` "
                          "or `comfort-irl reproduce --out RUN`")
    else:
        cfg = load_pipeline_config(profile, config_file=args.config_file, overrides=args.overrides, simulator=args.simulator)
    try:  # a misspelt env.track fails here, not minutes into a stage
        load_track(cfg.env.track)
    except TrackError as exc:
        raise ConfigError(f"env.track = {cfg.env.track!r}: expected a track name or track TOML file: {exc}") from None
    if run is not None:
        save_run_config(run, cfg)
        _numerics_for(cfg)
    return cfg


# Set by main() when it is the process's entry point (argv from sys.argv): a command whose run asks
# for other numerics than this process applied restarts itself with COMFORT_IRL_NUMERICS set.
_REEXEC: list[str] | None = None


def _numerics_for(cfg) -> None:
    """Run ``cfg`` in its numerics mode: restart this command in that mode (the libraries read
    their pins when they load), or, called as a library, refuse with one line."""
    import os

    from .. import numerics
    from .config import check_numerics

    if _REEXEC is not None and cfg.numerics.mode != numerics.applied_mode():
        sys.stdout.flush()
        sys.stderr.flush()
        os.execve(sys.executable, [sys.executable, "-m", "comfort_irl.pipeline.cli", *_REEXEC],
                  {**os.environ, numerics.ENV_VAR: cfg.numerics.mode})
    check_numerics(cfg, "the run's configuration")


def _run_numerics(run: Path) -> None:
    """``_numerics_for`` the configuration of an existing run (none yet: the command reports it)."""
    from .config import load_run_config

    if (run / "config.json").exists():
        _numerics_for(load_run_config(run))


def _stage(args: argparse.Namespace, name: str) -> int:
    run, cfg, session = command_session(args, _resolve)
    with session:
        return _run_stage(args, name, run, cfg)


def _run_stage(args: argparse.Namespace, name: str, run: Path, cfg) -> int:
    from .manifest import run_stages
    from .stages import STAGE_NAMES, pipeline_stages

    upto = STAGE_NAMES.index(name) + 1
    executor = executor_from_args(args) if hasattr(args, "executor") else None
    try:
        stages = [s for s in pipeline_stages(cfg, progress=not args.no_progress, run_dir=run, executor=executor)
                  if s.name in STAGE_NAMES[:upto]]
        report = run_stages(run, stages, targets=[name])
    finally:
        if executor is not None:
            executor.close()
    print(json.dumps({name: report[name]}, indent=2, default=str))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    global _REEXEC
    _REEXEC = list(sys.argv[1:]) if argv is None else None
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # a bad option (the one line is printed) or --help
        return exc.code if isinstance(exc.code, int) else 2
    if args.command == "analyze":
        args.command = "analyse"
    return guarded(args, argv, lambda: _dispatch(args))


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "reproduce":
        from .stages import reproduce

        run, cfg, session = command_session(args, _resolve)
        executor = executor_from_args(args)
        try:
            with session:
                res = reproduce(run, cfg, progress=not args.no_progress, executor=executor)
        finally:
            if executor is not None:
                executor.close()
        print(f"done in {res['total_wall_s']:.1f} s; report: {run / 'report.md'} and {run / 'report.html'}")
        return 0
    if args.command in ("train-experts", "generate", "irl", "train-shaped", "controls", "analyse"):
        return _stage(args, args.command)
    if args.command in ("sweep", "transfer", "robustness"):
        _run_numerics(Path(args.run))  # their jobs train: in the run's numerics, as every stage
    if args.command == "sweep":
        return run_sweep_command(args, _error)
    if args.command == "transfer":
        from .transfer import run_transfer_command

        return run_transfer_command(args)
    if args.command == "robustness":
        from .robustness import run_robustness_command

        return run_robustness_command(args)
    if args.command == "repair":
        from .repair import run_repair_command

        return run_repair_command(args)
    if args.command == "drive":
        from ..sim.demo import run_demo
        from ..sim.env import EnvConfig
        from ..sim.track import load_track

        env = EnvConfig(track=args.track)
        need = math.ceil(1.5 * load_track(args.track).length_m / (env.target_speed_kmh / 3.6) / env.control_dt)
        env = EnvConfig(track=args.track, max_episode_steps=max(env.max_episode_steps, need))  # long courses
        summary = run_demo(Path(args.out), env)
        print(json.dumps(summary, indent=2, default=str))
        return 0
    if args.command == "serve":
        import logging

        from ..scr.server import serve

        if args.port and args.port + args.num_cars - 1 > 65535:
            return _error(f"argument --port/--num-cars: car i listens on port + i, so port + num-cars - 1 must be "
                          f"<= 65535; got --port {args.port} with --num-cars {args.num_cars}")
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
    if args.command == "tracks":
        return run_tracks(args, _error)
    if args.command == "torcs":
        if args.torcs_command == "compare":
            from .torcs_compare import run_compare_command

            return run_compare_command(args)
        from ..torcs.commands import run as run_torcs

        return run_torcs(args)
    if args.command == "config":
        from ..config import describe, to_dict
        from .config import PipelineConfig

        if args.describe:
            print("\n".join(describe(PipelineConfig)))
        else:
            print(json.dumps(to_dict(_resolve(args, None)), indent=2))
        return 0
    return 1


if __name__ == "__main__":
    raise SystemExit(main())
