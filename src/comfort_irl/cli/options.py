"""What every ``comfort-irl`` command shares: the parser class, the option types, the config and
executor options, the resolved configuration of a run, its numerics mode, and ``Command``, the
entry of the one command table (``cli/__init__.py``).

Option types return the parsed value or raise ``ArgumentTypeError`` saying what was expected;
argparse prefixes the option's name ("argument --port: ...").
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator, NoReturn

from .command import PROG, one_line
from .torcs_session import torcs_port

__all__ = ["Command", "Parser", "number", "port", "positive_int", "nonnegative_int", "positive_float", "track", "track_list",
           "seed_list", "bound_list", "profile", "override", "simulator", "out_dir", "run_dir", "add_config_args",
           "add_executor_args", "executor_of", "experiment_run", "resolve", "numerics_for", "run_numerics", "set_reexec"]


@dataclasses.dataclass(frozen=True)
class Command:
    """One command: its parser's arguments, its body (which reads only its own arguments) and the
    run directory it writes (None: it writes none; the run lock is held on the one it names)."""

    name: str
    help: str
    arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    writes_run: Callable[[argparse.Namespace], Path | None] = lambda args: None
    aliases: tuple[str, ...] = ()


def writes(option: str) -> Callable[[argparse.Namespace], Path]:
    """``Command.writes_run`` of a command whose option ``option`` names the run it writes."""
    return lambda args: Path(getattr(args, option))


class Parser(argparse.ArgumentParser):
    """argparse with its errors as the one ``comfort-irl: error: ...`` line (no usage block)."""

    def error(self, message: str) -> NoReturn:
        print(f"{PROG}: error: {one_line(message)} (see `{self.prog} --help`)", file=sys.stderr)
        raise SystemExit(2)


# Option types: each returns the parsed value or raises ArgumentTypeError saying what was
# expected; argparse prefixes the option's name ("argument --port: ...").

def number(kind: Callable[[str], float | int], what: str, ok: Callable[[float], bool]) -> Callable[[str], float | int]:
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


port = number(int, "a UDP port, an integer in 0..65535 (0: the OS picks)", lambda v: 0 <= v <= 65535)
positive_int = number(int, "an integer >= 1", lambda v: v >= 1)
nonnegative_int = number(int, "an integer >= 0", lambda v: v >= 0)
positive_float = number(float, "a finite number > 0", lambda v: math.isfinite(v) and v > 0)


def track(text: str) -> str:
    from ..sim.track import TrackError, load_track

    try:
        load_track(text)
    except TrackError as exc:
        raise argparse.ArgumentTypeError(f"expected a track name or track TOML file: {exc}") from None
    return text


def track_list(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"expected comma-separated track names or track TOML files, got {text!r}")
    return [track(t) for t in names]


def seed_list(text: str) -> list[int]:
    try:
        seeds = [int(t) for t in text.split(",")]
    except ValueError:
        seeds = []
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"expected distinct comma-separated integers >= 0, e.g. 100,101, got {text!r}")
    return seeds


def bound_list(text: str) -> list[float]:
    try:
        bounds = [float(t) for t in text.split(",")]
    except ValueError:
        bounds = []
    if not bounds or any(not 0 < b <= 1 for b in bounds) or len(set(bounds)) != len(bounds):
        raise argparse.ArgumentTypeError(f"expected distinct comma-separated fractions in (0, 1], e.g. 0.1,0.25, got {text!r}")
    return bounds


def profile(text: str) -> str:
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


def override(text: str) -> str:
    key, eq, _ = text.partition("=")
    if not eq or not all(key.strip().split(".")):
        raise argparse.ArgumentTypeError(f"expected SECTION.KEY=VALUE (e.g. experts.k=3), got {text!r}")
    return text


def simulator(text: str) -> str:
    from ..sim.address import SimulatorAddress

    if text == "builtin" or text.startswith("scr://"):
        try:
            return str(SimulatorAddress.parse(text))  # the one parser says what is wrong with the address
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    try:
        if torcs_port(text) is not None:
            return text
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    raise argparse.ArgumentTypeError(f"expected builtin, scr://HOST:PORT, torcs or torcs:PORT, got {text!r}")


def out_dir(text: str) -> str:
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"expected a directory to write into, got {text!r}, which is a file")
    return text


def run_dir(text: str) -> str:
    p = Path(text)
    start = "start one with `comfort-irl train-experts --out RUN` or `comfort-irl reproduce --out RUN`"
    if not p.is_dir():
        raise argparse.ArgumentTypeError(f"expected a run directory, got {text!r}, which does not exist; {start}")
    if not (p / "config.json").is_file():
        raise argparse.ArgumentTypeError(f"expected a run directory with config.json, found none in {text!r}; {start}")
    return text


def add_config_args(p: argparse.ArgumentParser, *, needs_profile: bool) -> None:
    if needs_profile:
        p.add_argument("--profile", type=profile, default="paper", help="paper | history | quick | path to a profile .toml (default: paper)")
    p.add_argument("--config", dest="config_file", default=None, help="a TOML file of overrides, applied after the profile")
    p.add_argument("--set", dest="overrides", action="append", default=[], type=override, metavar="SECTION.KEY=VALUE",
                   help="override one setting, e.g. --set experts.k=3 (repeatable)")
    p.add_argument("--simulator", type=simulator, default=None,
                   help="builtin (default), scr://HOST:PORT (an SCR server you run), or torcs[:PORT] (the command starts "
                        "TORCS races on 127.0.0.1:PORT.. itself, default port 3001; build it first: comfort-irl torcs build)")
    p.add_argument("--torcs-dir", default=None, help="local TORCS dir for --simulator torcs (default: comfort-irl torcs build's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def add_executor_args(p: argparse.ArgumentParser) -> None:
    """``--executor local|ray`` and its Ray options, on a command that trains independent jobs."""
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="where the independent jobs run: local processes (default) or Ray tasks (pip install 'comfort-irl[ray]')")
    p.add_argument("--ray-address", default=None, metavar="auto|HOST:PORT",
                   help="the Ray cluster to use (default: RAY_ADDRESS, else a Ray instance started for this command)")
    p.add_argument("--ray-max-retries", type=nonnegative_int, default=3,
                   help="times a Ray task whose worker died is retried (default 3)")


@contextmanager
def executor_of(args: argparse.Namespace) -> Iterator[Any]:
    """The executor the options ask for while the block runs, closed after; None for the local
    default (each stage's ``workers``)."""
    from ..jobs.executor import make_executor

    if args.executor == "local":
        if args.ray_address:
            raise ValueError(f"--ray-address {args.ray_address}: only with --executor ray")
        yield None
        return
    executor = make_executor("ray", address=args.ray_address, max_retries=args.ray_max_retries)
    try:
        yield executor
    finally:
        executor.close()


@contextmanager
def experiment_run(args: argparse.Namespace) -> Iterator[tuple[Path, Any, Any]]:
    """(run, its configuration, the executor) of a command that trains over a finished run
    (transfer, robustness): in the run's numerics; the report is refreshed afterwards (when the
    analyse stage had run), since it reads what the command wrote."""
    from ..pipeline.config import load_run_config
    from ..pipeline.stages import refresh_report

    run = Path(args.run)
    run_numerics(run)
    cfg = load_run_config(run)
    with executor_of(args) as executor:
        yield run, cfg, executor
    refresh_report(run, cfg)


# Set by main() when it is the process's entry point (argv from sys.argv): a command whose run asks
# for other numerics than this process applied restarts itself with COMFORT_IRL_NUMERICS set.
_REEXEC: list[str] | None = None


def set_reexec(argv: list[str] | None) -> None:
    global _REEXEC
    _REEXEC = argv


def resolve(args: argparse.Namespace, run: Path | None, simulator: str | None = None):
    """The configuration a command runs: RUN/config.json with the command's overrides when the run
    exists and no profile is named, else the profile with them; ``simulator`` (default the
    ``--simulator`` option; torcs[:PORT] is the scr:// address of the races the command starts)
    replaces env.simulator. Written back to RUN, whose numerics it sets."""
    from ..config import ConfigError, apply_overrides, load_toml, parse_overrides, to_dict
    from ..sim.track import TrackError, load_track
    from ..pipeline.config import load_pipeline_config, load_run_config, pipeline_config_from_data, save_run_config

    simulator = simulator if simulator is not None else getattr(args, "simulator", None)
    port = torcs_port(simulator)
    if port is not None:  # --simulator torcs[:PORT]: the stages drive the races the command starts there
        simulator = f"scr://127.0.0.1:{port}"
    profile = getattr(args, "profile", None)
    if run is not None and (run / "config.json").exists() and profile is None:
        cfg = load_run_config(run)
        data = to_dict(cfg)
        data["experts"].pop("env", None)  # derived from [env]: an override of env must not clash with the old copy
        if args.config_file:
            data = apply_overrides(data, load_toml(args.config_file))
        if args.overrides:
            data = apply_overrides(data, parse_overrides(args.overrides))
        if simulator:
            data = apply_overrides(data, {"env": {"simulator": simulator}})
        cfg = pipeline_config_from_data(data, source=f"{run / 'config.json'} + overrides")
    elif profile is None:
        raise ConfigError(f"--run {run}: config.json not found: start the run with `comfort-irl train-experts --out {run}` "
                          "or `comfort-irl reproduce --out RUN`")
    else:
        cfg = load_pipeline_config(profile, config_file=args.config_file, overrides=args.overrides, simulator=simulator)
    try:  # a misspelt env.track fails here, not minutes into a stage
        load_track(cfg.env.track)
    except TrackError as exc:
        raise ConfigError(f"env.track = {cfg.env.track!r}: expected a track name or track TOML file: {exc}") from None
    if run is not None:
        save_run_config(run, cfg)
        numerics_for(cfg)
    return cfg


def numerics_for(cfg) -> None:
    """Run ``cfg`` in its numerics mode: restart this command in that mode (the libraries read
    their pins when they load), or, called as a library, refuse with one line."""
    import os

    from .. import numerics
    from ..pipeline.config import check_numerics

    if _REEXEC is not None and cfg.numerics.mode != numerics.applied_mode():
        sys.stdout.flush()
        sys.stderr.flush()
        os.execve(sys.executable, [sys.executable, "-m", "comfort_irl.cli", *_REEXEC],
                  {**os.environ, numerics.ENV_VAR: cfg.numerics.mode})
    check_numerics(cfg, "the run's configuration")


def run_numerics(run: Path) -> None:
    """``numerics_for`` the configuration of an existing run (none yet: the command reports it)."""
    from ..pipeline.config import load_run_config

    if (run / "config.json").exists():
        numerics_for(load_run_config(run))
