"""The ``comfort-irl`` command line.

    comfort-irl reproduce --profile quick --out runs/quick     # the whole paper, one command
    comfort-irl train-experts --profile paper --out RUN        # stage 1
    comfort-irl generate --run RUN                             # stage 2
    comfort-irl irl --run RUN                                  # stage 3
    comfort-irl train-shaped --run RUN                         # stage 4
    comfort-irl controls --run RUN                             # controls: other rewards, a plain trainer
    comfort-irl analyse --run RUN                              # stage 5: tables, figures, report
    comfort-irl sweep --run RUN --grid GRID.toml               # a grid of settings x seeds (sweep/)
    comfort-irl transfer --run RUN --tracks A,B                # the learned reward on other courses
    comfort-irl robustness --run RUN                           # actor bound x stop rule, learned vs a control
    comfort-irl judge --policy RUN/shaped/policy_seed100 [--track T]   # any saved policy's comfort
    comfort-irl drive --out DIR [--track NAME]                 # the simulator with a built-in lane keeper
    comfort-irl serve --track zcourse --port 3001              # the simulator as an SCR server
    comfort-irl config --profile quick                         # print a resolved configuration
    comfort-irl tracks [--speed 80]                            # the courses, their floors v²/R_min
    comfort-irl tracks generate --seed 7 --out c.toml          # a seeded random course
    comfort-irl torcs build | export-track T | serve --track zcourse --port 3001   # real TORCS 1.3.7
    comfort-irl torcs compare --run RUN [--torcs-run TRUN] [--no-drive]            # built-in vs TORCS, for the report
    comfort-irl repair --run RUN                               # a corrupt manifest.json/config.json from its backup
    comfort-irl docs --run RUN [--check]                       # the README's and docs/'s tables from runs

Every stage command takes ``--set section.key=value`` overrides and ``--simulator
scr://HOST:PORT`` to drive a TORCS (or any SCR server) instead of the built-in simulator, or
``--simulator torcs[:PORT]`` to have the command start (and stop) its own TORCS races. The
commands that train independent jobs (reproduce, train-experts, train-shaped, controls, sweep, transfer,
robustness)
take ``--executor local|ray`` and ``--ray-address auto|HOST:PORT`` (or ``RAY_ADDRESS``): the
same jobs, the same records, on this machine's cores or a Ray cluster.

A bad value ends the command with one line ``comfort-irl: error: ...`` on stderr, naming the
option and what was expected, and exit status 2: the option types (``options``) check what is cheap
to check before anything runs, and ``main`` (through ``command.guarded``) turns every error of
the layers below into that line too; ``--debug`` or COMFORT_IRL_DEBUG=1 adds the traceback.
A command that writes a run directory holds its lock (``jobs.runlock``, RUN/.lock) from start to
end: a second one on the same run exits at once naming the holder.

Each command (or command group) is one module of this package holding its arguments and its
body, listed once in ``COMMANDS``; ``main`` looks the command up there. Shared option types,
the config and executor options and the run's resolved configuration are ``options``.
"""

from __future__ import annotations

import sys
from typing import Sequence

from . import config, docs, judge, repair, robustness, simulator, stages, sweep, torcs, tracks, transfer
from .command import PROG, add_debug_option, guarded
from .options import Command, Parser, set_reexec

__all__ = ["main", "build_parser", "COMMANDS"]

# the command table: name (and alias) -> Command, in the order of ``--help``
COMMANDS: dict[str, Command] = {c.name: c for module in (stages, sweep, transfer, robustness, judge, simulator, tracks,
                                                          torcs, config, repair, docs) for c in module.COMMANDS}
ALIASES: dict[str, str] = {alias: c.name for c in COMMANDS.values() for alias in c.aliases}


def build_parser() -> Parser:
    ap = Parser(prog=PROG, description="Comfortable driving learned with LogReg-IRL, end to end.")
    sub = ap.add_subparsers(dest="command", required=True)
    for c in COMMANDS.values():
        c.arguments(sub.add_parser(c.name, help=c.help, aliases=list(c.aliases)))
    add_debug_option(ap)  # after every subcommand exists: it is added to each of them too
    return ap


def command_of(name: str) -> Command:
    """The command ``name`` (or an alias of it) names."""
    return COMMANDS[ALIASES.get(name, name)]


def main(argv: Sequence[str] | None = None) -> int:
    set_reexec(list(sys.argv[1:]) if argv is None else None)
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # a bad option (the one line is printed) or --help
        return exc.code if isinstance(exc.code, int) else 2
    command = command_of(args.command)
    return guarded(args, argv, lambda: command.run(args), run_dir=command.writes_run(args))


if __name__ == "__main__":
    raise SystemExit(main())
