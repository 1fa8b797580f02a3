"""How every ``comfort-irl`` command runs: under its run directory's lock, its errors one line.

``guarded`` takes the lock of the run the command writes (``jobs.runlock``), runs the command and
turns whatever it raises into the one line ``comfort-irl: error: ...`` with exit status 2:

- the errors of the layers below whose message already names the file, field or value
  (ValueError and its kin ConfigError, ArtifactError...; OSError; KeyError; StageNotComplete;
  RunLocked): that message;
- ``JobFailed`` from an executor: the job that failed and the last line of its cause;
- anything else: its type and message, with "(run with --debug for the traceback)".

``--debug`` (anywhere on the command line) or ``COMFORT_IRL_DEBUG=1`` prints the traceback
(for JobFailed, each worker's too) on stderr before that line.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import traceback
from contextlib import nullcontext
from pathlib import Path
from typing import Callable, Sequence

__all__ = ["PROG", "one_line", "error", "add_debug_option", "debug_wanted", "guarded", "DEBUG_ENV"]

PROG = "comfort-irl"
DEBUG_ENV = "COMFORT_IRL_DEBUG"
DEBUG_HELP = f"on an error, print the traceback too (also: {DEBUG_ENV}=1)"


def one_line(message: object) -> str:
    return "; ".join(part.strip() for part in str(message).splitlines() if part.strip())


def error(message: object) -> int:
    print(f"{PROG}: error: {one_line(message)}", file=sys.stderr)
    return 2


def add_debug_option(parser: argparse.ArgumentParser) -> None:
    """``--debug`` on ``parser`` and on every subcommand's parser below it, so it may stand before
    or after the subcommand (the subcommands' default is SUPPRESS: it never resets the top's)."""
    parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS if parser.prog != PROG else False,
                        help=DEBUG_HELP)
    for action in parser._actions:  # argparse keeps subparsers only here
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):  # an alias maps to the same parser
                add_debug_option(sub)


def debug_wanted(args: argparse.Namespace | None) -> bool:
    return bool(getattr(args, "debug", False)) or os.environ.get(DEBUG_ENV, "") not in ("", "0")


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in str(text).splitlines() if ln.strip()]
    return lines[-1] if lines else ""


def guarded(args: argparse.Namespace, argv: Sequence[str], body: Callable[[], int], run_dir: Path | None = None) -> int:
    """``body()`` under the lock of ``run_dir`` (the run the command writes; None: no lock), every
    error as one line (exit 2)."""
    from ..jobs.executor import JobFailed
    from ..jobs.manifest import StageNotComplete
    from ..jobs.runlock import RunLocked, run_lock

    debug = debug_wanted(args)
    try:
        with run_lock(run_dir, shlex.join([PROG, *argv])) if run_dir is not None else nullcontext():
            status = body()
            sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
            return status
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; completed stages are kept, run the same command again to resume", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader closed stdout (`comfort-irl tracks | head`): stop quietly, as a Unix tool
        # killed by SIGPIPE would (status 128 + 13), and keep the exit-time flush from failing again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except JobFailed as exc:
        if debug:
            traceback.print_exc()
            for label, tb in exc.tracebacks:
                print(f"--- traceback of {label} ---\n{tb}", file=sys.stderr)
        jobs = "; ".join(f"{label}: {_last_line(err)}" for label, err in exc.failures)
        return error(f"{len(exc.failures)} job(s) failed on the {exc.executor} executor: {jobs}; the jobs that finished "
                     "are kept, run the same command again to resume with the missing ones"
                     + ("" if debug else " (run with --debug for the traceback)"))
    except (ValueError, StageNotComplete, OSError, RunLocked) as exc:
        # ConfigError, ArtifactError, DatasetError, TrackError and the configs' own checks are
        # ValueErrors whose message names the file, field or value; OSError: a path or a port
        if debug:
            traceback.print_exc()
        return error(exc)
    except KeyError as exc:
        if debug:
            traceback.print_exc()
        return error(f"unknown key {exc.args[0]!r}" if exc.args else "unknown key")
    except Exception as exc:  # a bug or a failure nothing below names: still one line, the traceback on request
        if debug:
            traceback.print_exc()
        return error(f"{type(exc).__name__}: {one_line(exc) or '(no message)'}"
                     + ("" if debug else " (run with --debug for the traceback)"))
