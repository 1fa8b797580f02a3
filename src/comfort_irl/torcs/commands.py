"""What ``comfort-irl torcs build | export-track | serve`` do, as functions of their parameters
(the command line, ``cli/torcs.py``, parses the options and calls them).

``serve`` exports the track, writes RUN/race.xml and runs ``torcs-bin -r`` (no display) with
everything it prints or writes under RUN (torcs.log, local/; with N > 1 cars one single-car
race per car under RUN/carI/, or ``one_race`` for all cars on one road), starting a new race after each
race end (a client's ``(meta 1)``, or the end of the lap); it returns when interrupted
(Ctrl-C, SIGTERM) or after ``duration`` seconds, and then no TORCS process is left.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Any

__all__ = ["build", "export", "serve"]


def build(local_dir: str | None, torcs_src: str | None, fetch_source: bool = True) -> dict[str, str]:
    """Compile the robot into the local TORCS dir; what was laid out where."""
    from .install import build_robot

    inst = build_robot(local_dir, torcs_src, fetch_source=fetch_source)
    return {"dir": str(inst.root), "robot": str(inst.robot_so), "lib": str(inst.lib), "data": str(inst.data)}


def export(track: str, local_dir: str | None) -> dict[str, Any]:
    """Write ``track`` as a TORCS track into the local TORCS dir."""
    from .install import load_install
    from .trackxml import export_track

    path, layout = export_track(track, load_install(local_dir).data)
    return {"track": str(path), "course_m": layout.course_length_m, "loop_m": layout.loop_length_m,
            "segments": [s.name for s in layout.segments]}


def serve(track: str, *, port: int, cars: int, out: str, local_dir: str | None, reply_timeout_ms: float,
          rolling_start_kmh: float, one_race: bool, duration_s: float | None, log=print) -> dict[str, Any]:
    """Headless TORCS races with ``cars`` SCR cars on port, port + 1, ... until interrupted or
    ``duration_s``; the races run and each TORCS's exit codes."""
    from .install import TorcsError, load_install
    from .race import TorcsServer, TorcsServerGroup
    from .trackxml import export_track

    if not 1 <= cars <= 10:
        raise ValueError(f"argument --cars: expected 1..10 (the robot has 10 instances), got {cars}")
    if port + cars - 1 > 65535:
        raise ValueError(f"argument --port/--cars: port + cars - 1 must be <= 65535, got {port} + {cars}")
    inst = load_install(local_dir)
    _, layout = export_track(track, inst.data)
    kind = TorcsServer if one_race or cars == 1 else TorcsServerGroup
    srv = kind(inst, Path(out), layout.name, port=port, cars=cars, reply_timeout_ms=reply_timeout_ms,
               rolling_start_kmh=rolling_start_kmh)

    def _term(signum, frame):  # SIGTERM ends the command as Ctrl-C does
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, _term)
    try:
        srv.start()
        log(f"TORCS race on {layout.name}: cars on 127.0.0.1:{port}..{port + cars - 1}; output under {out}")
        deadline = None if duration_s is None else time.monotonic() + duration_s
        while deadline is None or time.monotonic() < deadline:
            if srv.failed:
                raise TorcsError(srv.failed)
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        srv.stop()
        signal.signal(signal.SIGTERM, old)
    return {"races": srv.races, "exit_codes": srv.exit_codes}
