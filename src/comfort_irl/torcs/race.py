"""A headless TORCS race with this project's robot: the race XML and a supervised ``torcs-bin -r``.

:func:`race_xml` writes a one-race file (TORCS 1.3.7's results-only mode, ``-r race.xml``):
N cars of the ``comfort_scr`` robot (car i on port BASE + i), one lap of the chosen track, one
grid row, the first car ``grid_distance_m`` behind the start line (standing; TORCS's
"initial speed" only coasts through the 2 s pre-start, so it is left at 0).

By default the robot gives a rolling start (``rolling_start_kmh``, 80 km/h as the built-in
env's flying start): it drives the car itself from the grid, on the axis, up to that speed and
hands it to the client at the start line (distRaced >= 0); the client's first state is there.
``rolling_start_kmh = 0``: the client gets the car standing on the grid, distRaced < 0.

:class:`TorcsServer` runs the race under a run directory: a per-race local dir (``-l``, where
TORCS writes its config copies and results), stdout/stderr to ``torcs.log``, the process in its
own process group. TORCS 1.3.7 has no in-race restart, so a client's ``(meta 1)`` makes the
robot answer ``***restart***`` and end the race; the server then starts the race again (as
it does after a race that ended), so the client's next identification finds a fresh race.
``stop()`` (and leaving the ``with`` block) kills the whole process group; no process is left.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path
from xml.sax.saxutils import quoteattr

from ..io import atomic_write_text
from .install import MAX_CARS, ROBOT, SYSTEM_DATA, SYSTEM_LIB, TorcsError, TorcsInstall
from .trackxml import CATEGORY

__all__ = ["race_xml", "TorcsServer", "TorcsServerGroup", "course_server"]


def race_xml(track: str, cars: int = 1, *, category: str = CATEGORY, laps: int = 1, grid_distance_m: float = 1.0,
             initial_speed_kmh: float = 0.0) -> str:
    """The race file: ``cars`` comfort_scr cars on ``tracks/category/track``."""
    if not 1 <= cars <= MAX_CARS:
        raise ValueError(f"cars must be in 1..{MAX_CARS}, got {cars}")
    drivers = "\n".join(
        f'      <section name="{i + 1}"><attnum name="idx" val="{i}"/><attstr name="module" val="{ROBOT}"/></section>'
        for i in range(cars))
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<!DOCTYPE params SYSTEM "params.dtd">
<params name="comfort-irl race" type="param" mode="mw">
  <section name="Header">
    <attstr name="name" val="comfort-irl race"/>
    <attstr name="description" val="comfort_scr cars driven over SCR"/>
    <attnum name="priority" val="10"/>
  </section>
  <section name="Tracks">
    <attnum name="maximum number" val="1"/>
    <section name="1">
      <attstr name="name" val={quoteattr(track)}/>
      <attstr name="category" val={quoteattr(category)}/>
    </section>
  </section>
  <section name="Races">
    <section name="1"><attstr name="name" val="Race"/></section>
  </section>
  <section name="Race">
    <attnum name="laps" val="{int(laps)}"/>
    <attstr name="type" val="race"/>
    <attstr name="starting order" val="drivers list"/>
    <attstr name="restart" val="yes"/>
    <attstr name="display mode" val="results only"/>
    <section name="Starting Grid">
      <attnum name="rows" val="1"/>
      <attnum name="distance to start" val="{grid_distance_m:.6g}"/>
      <attnum name="distance between columns" val="20"/>
      <attnum name="offset within a column" val="0"/>
      <attnum name="initial speed" val="{initial_speed_kmh / 3.6:.9g}"/>
      <attnum name="initial height" val="0.2"/>
    </section>
  </section>
  <section name="Drivers">
    <attnum name="maximum number" val="{MAX_CARS}"/>
    <attnum name="focused idx" val="0"/>
    <attstr name="focused module" val="{ROBOT}"/>
{drivers}
  </section>
</params>
"""


class TorcsServer:
    """``torcs-bin -r RUN/race.xml`` for ``cars`` SCR cars on ports ``port``.., restarted after
    each race end until :meth:`stop`. Output: RUN/torcs.log (appended, one header per race)."""

    def __init__(self, install: TorcsInstall, run_dir: str | Path, track: str, *, port: int = 3001, cars: int = 1,
                 category: str = CATEGORY, reply_timeout_ms: float = 10.0, connect_timeout_s: float = 600.0,
                 grid_distance_m: float = 150.0, rolling_start_kmh: float = 80.0, laps: int = 1,
                 restart: bool = True) -> None:
        self.install = install
        self.run_dir = Path(run_dir)
        self.track, self.category, self.cars, self.port = track, category, int(cars), int(port)
        xml = install.data / "tracks" / category / track / f"{track}.xml"
        if not xml.is_file():
            raise TorcsError(f"no TORCS track {category}/{track} ({xml}); export it: comfort-irl torcs export-track {track}")
        self.reply_timeout_ms, self.connect_timeout_s = float(reply_timeout_ms), float(connect_timeout_s)
        self.restart = restart
        self.races = 0
        self.exit_codes: list[int] = []
        self.failed: str | None = None
        self._launched = 0.0
        self._proc: subprocess.Popen | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.local = self.run_dir / "local"
        self.race_file = self.run_dir / "race.xml"
        self.log_path = self.run_dir / "torcs.log"
        self.rolling_start_kmh = float(rolling_start_kmh)
        self._xml = race_xml(track, cars, category=category, laps=laps, grid_distance_m=grid_distance_m)

    def _prepare(self) -> None:
        (self.local / "config").mkdir(parents=True, exist_ok=True)
        shutil.copyfile(SYSTEM_DATA / "config" / "raceengine.xml", self.local / "config" / "raceengine.xml")
        atomic_write_text(self.race_file, self._xml)

    def _env(self) -> dict[str, str]:
        env = dict(os.environ)
        env["LD_LIBRARY_PATH"] = str(SYSTEM_LIB / "lib") + (":" + env["LD_LIBRARY_PATH"] if env.get("LD_LIBRARY_PATH") else "")
        env["COMFORT_SCR_PORT"] = str(self.port)
        env["COMFORT_SCR_TIMEOUT_MS"] = repr(self.reply_timeout_ms)
        env["COMFORT_SCR_CONNECT_TIMEOUT_S"] = repr(self.connect_timeout_s)
        env["COMFORT_SCR_ROLLING_START_KMH"] = repr(self.rolling_start_kmh)
        env.pop("DISPLAY", None)
        return env

    def _launch(self) -> subprocess.Popen:
        cmd = [str(self.install.binary), "-l", str(self.local.resolve()), "-L", str(self.install.lib.resolve()),
               "-D", str(self.install.data.resolve()), "-r", str(self.race_file.resolve())]
        with open(self.log_path, "a") as log:
            log.write(f"=== race {self.races + 1}: {' '.join(cmd)}\n")
            log.flush()
            proc = subprocess.Popen(cmd, cwd=self.install.data, env=self._env(), stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True)
        self.races += 1
        self._launched = time.monotonic()
        return proc

    def _supervise(self) -> None:
        while not self._stop.is_set():
            proc = self._proc
            if proc is None or proc.poll() is not None:
                if proc is not None:
                    self.exit_codes.append(proc.returncode)
                    with open(self.log_path, "a") as log:
                        log.write(f"=== race {self.races} ended: exit status {proc.returncode}\n")
                    if not self.restart or self._stop.is_set():
                        return
                    # a race that ends at once, again and again, is a broken setup, not a restart
                    if len(self.exit_codes) >= 5 and time.monotonic() - self._launched < 1.0 and \
                            all(c != 0 for c in self.exit_codes[-5:]):
                        self.failed = f"TORCS exited with {self.exit_codes[-5:]} five times in a row; see {self.log_path}"
                        return
                self._proc = self._launch()
                continue
            self._stop.wait(0.01)

    def start(self) -> "TorcsServer":
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._prepare()
        self._proc = self._launch()
        self._thread = threading.Thread(target=self._supervise, name="torcs-supervisor", daemon=True)
        self._thread.start()
        return self

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        proc = self._proc
        if proc is not None:
            _kill_group(proc)
        self._proc = None

    def __enter__(self) -> "TorcsServer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _kill_group(proc: subprocess.Popen) -> None:
    """SIGTERM the process group, SIGKILL it after 2 s, and reap the leader."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        pass
    deadline = time.monotonic() + 2.0
    while proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


class TorcsServerGroup:
    """``cars`` single-car races, one ``torcs-bin`` each, car i on ``port + i`` (RUN/car{i}/).

    What the pipeline's vector env needs: its clients reset one after the other, each waiting
    for its first state, which one race of several cars cannot give (the race only moves on when
    every identified car has answered, and a car's rolling start takes hundreds of steps); and
    a restart of one car must not end the others' episodes. Separate races also keep the cars
    from colliding. Same interface as :class:`TorcsServer`.
    """

    def __init__(self, install: TorcsInstall, run_dir: str | Path, track: str, *, port: int = 3001, cars: int = 1,
                 **kwargs: object) -> None:
        if not 1 <= cars <= MAX_CARS:
            raise ValueError(f"cars must be in 1..{MAX_CARS}, got {cars}")
        self.servers = [TorcsServer(install, Path(run_dir) / f"car{i}", track, port=port + i, cars=1, **kwargs)
                        for i in range(cars)]

    def start(self) -> "TorcsServerGroup":
        try:
            for s in self.servers:
                s.start()
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self) -> None:
        for s in self.servers:
            s.stop()

    @property
    def races(self) -> int:
        return sum(s.races for s in self.servers)

    @property
    def exit_codes(self) -> list[int]:
        return [c for s in self.servers for c in s.exit_codes]

    @property
    def failed(self) -> str | None:
        return next((s.failed for s in self.servers if s.failed), None)

    def __enter__(self) -> "TorcsServerGroup":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def course_server(install: TorcsInstall, track: str, run_dir: str | Path, *, port: int, reply_timeout_ms: float,
                  connect_timeout_s: float = 60.0) -> TorcsServer:
    """A single-car race on ``track`` (a name or TOML file, exported into the install first) on
    ``port``, output under ``run_dir``: enter it with ``with`` to drive one car at a time."""
    from ..sim.track import load_track
    from .trackxml import export_track

    export_track(track, install.data)
    return TorcsServer(install, run_dir, load_track(track).name, port=port, reply_timeout_ms=reply_timeout_ms,
                       connect_timeout_s=connect_timeout_s)
