"""One writer per run directory: an OS lock on ``RUN/.lock`` held for a whole command.

Every command that writes into a run (reproduce, the stage commands, sweep, transfer, robustness, torcs
compare, repair) takes the lock once, in ``cli.main``, before it reads or writes anything there;
a second command on the same run gets ``RunLocked``, whose one line names the holder. The lock
is ``fcntl.flock`` on the file, so the kernel releases it when the holder's last descriptor
closes: a SIGKILLed command leaves a file whose content is stale but that blocks nobody (the
next holder overwrites it).

The file's content is one JSON object describing the holder, rewritten by each new holder::

    {"pid": 1234, "command": "comfort-irl train-experts --profile quick --out R",
     "started": "2025-01-01T10:00:00+00:00", "host": "node1"}

Work that runs inside the command — sweep points, the executor's spawned workers, Ray tasks —
writes under the command's lock. They never take it themselves; should lower code call
``run_lock`` on a run its process tree already holds (``COMFORT_IRL_RUN_LOCK``, inherited by
child processes, lists the held lock files), it passes through instead of deadlocking.
"""

from __future__ import annotations

import datetime as _dt
import fcntl
import json
import os
import socket
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

__all__ = ["LOCK_NAME", "LOCK_ENV", "RunLocked", "run_lock", "lock_holder"]

LOCK_NAME = ".lock"
LOCK_ENV = "COMFORT_IRL_RUN_LOCK"


class RunLocked(RuntimeError):
    """Another command holds the run directory's lock."""


def lock_holder(lock_file: str | Path) -> str:
    """The holder recorded in ``lock_file`` as "PID 1234 (`command`, started TIME on HOST)"."""
    try:
        info = json.loads(Path(lock_file).read_text(encoding="utf-8") or "{}")
    except (OSError, ValueError):
        info = {}
    if not isinstance(info, dict) or "pid" not in info:  # a holder between its flock and its write
        return "a process that has not recorded itself yet"
    return (f"PID {info.get('pid')} (`{info.get('command', '?')}`, started {info.get('started', '?')} "
            f"on {info.get('host', '?')})")


def _held() -> list[str]:
    return [p for p in os.environ.get(LOCK_ENV, "").split(os.pathsep) if p]


@contextmanager
def run_lock(run_dir: str | Path, command: str = "?") -> Iterator[Path]:
    """Hold ``RUN/.lock`` for the ``with`` block, or raise ``RunLocked`` at once naming its holder.

    ``command`` is the command line recorded for others to read. A directory this call creates
    is removed again on exit if nothing but the lock was written there (a command that failed
    before writing leaves no empty run behind)."""
    run = Path(run_dir)
    created = not run.exists()
    run.mkdir(parents=True, exist_ok=True)
    path = run.resolve() / LOCK_NAME
    held = _held()
    if str(path) in held:  # this process tree's command holds it: its work writes under it
        yield path
        return
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise RunLocked(f"{run}: in use by {lock_holder(path)}; one command writes a run directory at a time: "
                            f"wait for it to end (or stop it) and run this command again") from None
        except BaseException:
            os.close(fd)
            raise
        try:  # the file we locked may have been removed by a holder that cleaned up: lock the current one
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
        run.mkdir(parents=True, exist_ok=True)
    try:
        record = {"pid": os.getpid(), "command": command,
                  "started": _dt.datetime.now(_dt.timezone.utc).astimezone().isoformat(timespec="seconds"),
                  "host": socket.gethostname()}
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(record) + "\n").encode("utf-8"), 0)
        except OSError as exc:  # a full disk: one line naming the lock file, not a bare "[Errno 28]"
            from ..io import ArtifactWriteError

            raise ArtifactWriteError(path, exc) from exc
        previous = os.environ.get(LOCK_ENV)
        os.environ[LOCK_ENV] = os.pathsep.join([*held, str(path)])
        try:
            yield path
        finally:
            if previous is None:
                os.environ.pop(LOCK_ENV, None)
            else:
                os.environ[LOCK_ENV] = previous
            if created and [p.name for p in run.iterdir()] == [LOCK_NAME]:
                path.unlink()  # still locked: a command that opened this inode re-checks and retries
                try:
                    run.rmdir()
                except OSError:  # something else appeared there meanwhile: keep it
                    pass
    finally:
        os.close(fd)  # releases the flock
