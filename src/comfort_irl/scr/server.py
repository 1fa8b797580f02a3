"""Serve the built-in simulator over the SCR protocol, as TORCS patched with ``scr_server`` does.

Car i listens on UDP ``host:port + i`` (``host`` 127.0.0.1 unless told otherwise). A client
identifies with ``SCR(init a1 ... a19)`` (any 19 range-finder angles), gets
``***identified***`` and then one state message per control step; it answers each with its
controls. Timing is TORCS's: after sending a state the server waits up to ``reply_timeout_s``
(``scr_server``'s 10 ms by default) for the reply, then steps the car with the last controls
it received. ``(meta 1)`` restarts: the server answers ``***restart***`` and waits for a new
init. When the car has raced the whole course the race is over: the server sends the final
state, then ``***shutdown***``, and waits for a new init.

Beyond TORCS:

* **A new init at any time** from another address takes the car over and restarts the
  episode, so a crashed client can reconnect. An init from the car's own client while its race
  runs is ignored, as our TORCS robot ignores it: it is the client's identification retry, or
  its probe after a second of silence (``connection.GONE_AFTER_S``), and restarting on it would
  turn a server that was only slow (a long garbage collection) into a lost episode. That client
  restarts with ``(meta 1)`` first.
* **Seeds.** Car i draws its episode starts from ``numpy.random.default_rng(seed + i)``,
  continued over its episodes; an init carrying our ``(seed n)`` group (see ``codec``)
  restarts that generator from n, as ``reset(seed=n)`` of a Gymnasium env does.
* **A vanished client does not keep the car running**: with no valid datagram for
  ``client_timeout_s`` the car is parked (no steps) until its client speaks again.
* **Bad input is dropped, counted, and reported** by a warning at most every
  ``warn_interval_s`` per car: oversized (> 1000 bytes), binary, truncated or malformed
  datagrams, and controls from an address that does not own the car. None of them changes
  the car's state.

Sensors the 31-sensor state does not cover are sent as follows (:func:`car_state`):

=============  ==========================================================================
group          value
=============  ==========================================================================
curLapTime     time since the episode started [s] (control steps × control step)
lastLapTime    0 (the course is one point-to-point lap; the race ends when it is done)
distFromStart  arc length along the course from the start line [m] (the sim's distFromStart)
distRaced      distance raced along the course since the start [m] (the sim's distRaced)
damage         0 (the built-in car takes no damage, as TORCS run with ``-nodamage``)
fuel           94 l, constant (the figure TORCS reports at the start of a quick race; the
               built-in car burns no fuel, as TORCS run with ``-nofuel``)
racePos        1 + the number of other running cars with a larger distRaced
opponents      36 × 200 m: no opponent in range (cars of the built-in sim do not see or
               touch each other)
focus          5 × -1: no focus reading (TORCS's value when none is available)
=============  ==========================================================================
"""

from __future__ import annotations

import dataclasses
import logging
import math
import selectors
import socket
import threading
import time
from collections import Counter
from typing import Any, Callable

import numpy as np

from ..config import field
from . import codec
from .codec import CarControl, CarState, SCRProtocolError

__all__ = ["ServerConfig", "SCRServer", "serve", "car_state", "FUEL_L"]

log = logging.getLogger(__name__)

FUEL_L = 94.0
"""Fuel sent in every state [l]: what TORCS reports at the start of a quick race."""
GEAR_MIN, GEAR_MAX = -1, 6  # trb1 gearbox: reverse, neutral, 1..6
_RECV_BUF = 65536  # read whole datagrams so oversized ones can be recognised and dropped
_MAX_DATAGRAMS_PER_WAKE = 256  # bound the work per socket per loop turn


@dataclasses.dataclass(frozen=True)
class ServerConfig:
    """How the SCR server runs (``comfort-irl serve`` options)."""

    track: str = field("zcourse", "track name (sim/tracks/NAME.toml) or path of a track file")
    host: str = field("127.0.0.1", "address to bind; 127.0.0.1 keeps the server on this machine")
    port: int = field(codec.DEFAULT_PORT, "UDP port of car 0; car i listens on port + i (0: the OS picks free ports)")
    num_cars: int = field(1, "number of cars, one client each")
    reply_timeout_s: float = field(
        0.01, "how long the server waits for a client's reply after each state before it steps "
              "with the last controls [s] (scr_server: 10 ms)")
    client_timeout_s: float = field(
        5.0, "a car whose client sent nothing valid for this long is parked (not stepped) [s]")
    max_episode_steps: int = field(0, "end an episode with ***shutdown*** after this many steps (0: no limit)")
    seed: int = field(
        0, "seed of the episode starts: car i draws them from numpy.random.default_rng(seed + i), "
           "continued over its episodes (as a Gymnasium vector env reset with this seed, then without)")
    warn_interval_s: float = field(10.0, "at most one dropped-datagram warning per car per this many seconds")

    def __post_init__(self) -> None:
        if not 0 <= self.port < 65536 or self.port + self.num_cars - 1 > 65535:
            raise ValueError(f"ServerConfig.port: {self.port} (+{self.num_cars} cars) is not a UDP port range")
        if self.num_cars < 1:
            raise ValueError(f"ServerConfig.num_cars must be >= 1, got {self.num_cars}")
        for name in ("reply_timeout_s", "client_timeout_s", "warn_interval_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"ServerConfig.{name} must be a number > 0, got {v!r}")
        if self.max_episode_steps < 0:
            raise ValueError(f"ServerConfig.max_episode_steps must be >= 0, got {self.max_episode_steps}")


class _Car:
    """One car: its socket, its owner, its simulator and its bookkeeping."""

    def __init__(self, index: int, sock: socket.socket, sim: Any) -> None:
        self.index = index
        self.sock = sock
        self.port = sock.getsockname()[1]
        self.sim = sim
        self.mode = "waiting"  # waiting (for an init) | running | parked
        self.addr: tuple[str, int] | None = None
        self.last = CarControl()
        self.rng: np.random.Generator | None = None
        self.deadline = math.inf
        self.last_heard = 0.0
        self.steps = 0
        self.total_steps = 0
        self.episodes = 0
        self.timeouts = 0
        self.replies = 0
        self.dropped: Counter[str] = Counter()
        self.ignored = 0
        self._pending_warn: Counter[str] = Counter()
        self._last_warn = -math.inf
        self._last_reason = ""


class SCRServer:
    """The built-in simulator behind ``scr_server``'s UDP protocol.

    Use as a context manager or call :meth:`start` / :meth:`close`::

        with SCRServer(ServerConfig(port=3001)) as srv:   # serves in a background thread
            ...                                            # clients connect to 127.0.0.1:3001

    ``serve_forever()`` runs the loop in the calling thread (the CLI). ``sim_factory(angles_deg)``
    builds one car's simulator (default: the built-in one, :class:`comfort_irl.scr.simcar.SimCar`
    with ``env_config``); it is called again when a client asks for other range-finder angles.
    Each episode starts with ``car.reset(rng)`` from the car's own generator (``seed + i``).
    """

    def __init__(self, config: ServerConfig | None = None, *, env_config: Any = None,
                 sim_factory: Callable[..., Any] | None = None) -> None:
        self.config = config or ServerConfig()
        if sim_factory is None:
            from .simcar import SimCar

            def sim_factory(angles_deg, _cfg=self.config, _env=env_config):
                return SimCar(_cfg.track, angles_deg, env_config=_env)
        self._factory = sim_factory
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._selector = selectors.DefaultSelector()
        self._cars: list[_Car] = []
        try:
            # build one simulator up front: compiles the kernel before any client waits on it
            from ..sim.observation import SCR_DEFAULT_TRACK_ANGLES_DEG

            warm = self._factory(SCR_DEFAULT_TRACK_ANGLES_DEG)
            for i in range(self.config.num_cars):
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                port = self.config.port + i if self.config.port else 0
                try:
                    sock.bind((self.config.host, port))
                except OSError as exc:
                    sock.close()
                    raise OSError(f"SCR server: cannot bind UDP {self.config.host}:{port}: {exc}") from exc
                sock.setblocking(False)
                car = _Car(i, sock, warm if i == 0 else None)
                self._cars.append(car)
                self._selector.register(sock, selectors.EVENT_READ, car)
        except BaseException:
            self._close_sockets()
            raise

    # ------------------------------------------------------------------ lifecycle

    @property
    def ports(self) -> list[int]:
        """The UDP ports the cars listen on (useful with ``port=0``: the OS picks them)."""
        return [c.port for c in self._cars]

    @property
    def host(self) -> str:
        return self.config.host

    def start(self) -> "SCRServer":
        """Serve in a background (daemon) thread; returns self."""
        if self._thread is not None:
            raise RuntimeError("SCRServer.start: already running")
        self._thread = threading.Thread(target=self.serve_forever, name=f"scr-server:{self.ports[0]}", daemon=True)
        self._thread.start()
        return self

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop serving, tell running clients ``***shutdown***``, close the sockets."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                log.warning("SCR server thread did not stop within %.1f s", timeout_s)
        self._thread = None
        self._close_sockets()

    def __enter__(self) -> "SCRServer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _close_sockets(self) -> None:
        for car in self._cars:
            if car.mode != "waiting" and car.addr is not None:
                self._send(car, codec.SHUTDOWN.encode() + b"\x00")
            try:
                self._selector.unregister(car.sock)
            except (KeyError, ValueError):
                pass
            car.sock.close()
        self._cars = []
        try:
            self._selector.close()
        except Exception:  # noqa: BLE001 - closing twice is fine
            pass

    def stats(self) -> list[dict[str, Any]]:
        """Per car: mode, port, steps, episodes, replies, timeouts, dropped (by reason), ignored."""
        with self._lock:
            return [dict(index=c.index, port=c.port, mode=c.mode, client=c.addr, steps=c.steps,
                         total_steps=c.total_steps,
                         episodes=c.episodes, replies=c.replies, timeouts=c.timeouts,
                         dropped=dict(c.dropped), dropped_total=sum(c.dropped.values()), ignored=c.ignored)
                    for c in self._cars]

    # ------------------------------------------------------------------ loop

    def serve_forever(self) -> None:
        """Run the server loop until :meth:`close` (or KeyboardInterrupt in the caller)."""
        while not self._stop.is_set():
            now = time.monotonic()
            wait = 0.1  # wake up regularly to notice close()
            for car in self._cars:
                if car.mode == "running":
                    wait = min(wait, max(0.0, car.deadline - now))
            try:
                events = self._selector.select(wait)
            except (OSError, ValueError):
                if self._stop.is_set():
                    break
                raise
            for key, _ in events:
                self._drain(key.data)
            now = time.monotonic()
            with self._lock:
                for car in self._cars:
                    if car.mode == "running" and now >= car.deadline:
                        if now - car.last_heard > self.config.client_timeout_s:
                            car.mode = "parked"
                            log.info("SCR port %d: no reply from %s for %.1f s, car parked",
                                     car.port, car.addr, now - car.last_heard)
                            continue
                        car.timeouts += 1  # TORCS: "Timeout for client answer", old controls reused
                        self._step(car, car.last, now)
                    self._flush_warning(car, now)

    def _drain(self, car: _Car) -> None:
        for _ in range(_MAX_DATAGRAMS_PER_WAKE):
            try:
                data, addr = car.sock.recvfrom(_RECV_BUF)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                # ICMP port unreachable from a vanished client surfaces here on Linux
                continue
            with self._lock:
                self._handle(car, data, addr, time.monotonic())

    def _drop(self, car: _Car, reason: str, detail: str) -> None:
        car.dropped[reason] += 1
        car._pending_warn[reason] += 1
        car._last_reason = detail

    def _flush_warning(self, car: _Car, now: float) -> None:
        if car._pending_warn and now - car._last_warn >= self.config.warn_interval_s:
            counts = ", ".join(f"{n} {r}" for r, n in sorted(car._pending_warn.items()))
            log.warning("SCR port %d: dropped %d datagram(s) (%s); last: %s", car.port,
                        sum(car._pending_warn.values()), counts, car._last_reason)
            car._pending_warn.clear()
            car._last_warn = now

    def _handle(self, car: _Car, data: bytes, addr: tuple[str, int], now: float) -> None:
        if len(data) > codec.UDP_MSGLEN:
            self._drop(car, "oversized", f"{len(data)} bytes from {addr[0]}:{addr[1]}")
            return
        if codec.is_init(data):
            try:
                req = codec.parse_init(data)
            except SCRProtocolError as exc:
                self._drop(car, "malformed init", f"{exc} (from {addr[0]}:{addr[1]})")
                return
            if car.mode == "running" and car.addr == addr:
                car.ignored += 1  # its own client's retry or probe (module docstring): alive
                car.last_heard = now
                log.debug("SCR port %d: init from the car's own client %s:%d mid-race ignored", car.port, *addr)
                return
            self._identify(car, req, addr, now)
            return
        try:
            ctrl = codec.parse_control(data)
        except SCRProtocolError as exc:
            reason = "oversized" if "oversized" in str(exc) else "binary" if "binary" in str(exc) else "malformed"
            self._drop(car, reason, f"{exc} (from {addr[0]}:{addr[1]})")
            return
        if car.mode == "waiting":
            car.ignored += 1  # TORCS ignores anything but an init before identification
            self._drop(car, "no race running (init expected)", f"{data[:40]!r} from {addr[0]}:{addr[1]}")
            return
        if car.addr != addr:
            car.ignored += 1
            self._drop(car, "not from the car's client", f"{data[:40]!r} from {addr[0]}:{addr[1]}")
            return
        car.last_heard = now
        car.replies += 1
        if ctrl.restart:
            self._send(car, codec.RESTART.encode() + b"\x00")
            car.mode = "waiting"
            car.deadline = math.inf
            return
        if car.mode == "parked":
            log.info("SCR port %d: client %s is back, car running again", car.port, car.addr)
        car.mode = "running"
        self._step(car, ctrl, now)

    def _identify(self, car: _Car, req: codec.InitRequest, addr: tuple[str, int], now: float) -> None:
        if car.mode != "waiting":
            log.info("SCR port %d: new init from %s:%d takes over the car (episode restarts)", car.port, *addr)
        if req.seed is not None:  # our (seed n) extension: a seeded reset, as Gymnasium's
            car.rng = np.random.default_rng(req.seed)
        elif car.rng is None:
            car.rng = np.random.default_rng(self.config.seed + car.index)
        if car.sim is None or tuple(car.sim.angles_deg) != tuple(req.angles_deg):
            car.sim = self._factory(req.angles_deg)
        car.sim.reset(car.rng)
        car.addr = addr
        car.mode = "running"
        car.last = CarControl()
        car.steps = 0
        car.episodes += 1
        car.last_heard = now
        self._send(car, codec.IDENTIFIED.encode() + b"\x00")
        self._send_state(car, now)

    def _step(self, car: _Car, ctrl: CarControl, now: float) -> None:
        gear = ctrl.gear
        if not GEAR_MIN <= gear <= GEAR_MAX:  # TORCS's gearbox ignores an impossible gear
            gear = car.sim.gear
        ctrl = dataclasses.replace(ctrl, gear=gear)
        car.sim.step(steer=ctrl.steer, accel=ctrl.accel, brake=ctrl.brake, gear=gear)
        car.last = ctrl
        car.steps += 1
        car.total_steps += 1
        self._send_state(car, now)
        limit = self.config.max_episode_steps
        if car.sim.finished or (limit and car.steps >= limit):
            self._send(car, codec.SHUTDOWN.encode() + b"\x00")
            car.mode = "waiting"
            car.deadline = math.inf

    def _send_state(self, car: _Car, now: float) -> None:
        others = [c.sim.dist_raced for c in self._cars if c is not car and c.mode != "waiting" and c.sim is not None]
        race_pos = 1 + sum(d > car.sim.dist_raced for d in others)
        self._send(car, codec.format_state(car_state(car.sim, race_pos)))
        car.deadline = now + self.config.reply_timeout_s

    def _send(self, car: _Car, payload: bytes) -> None:
        if car.addr is None:
            return
        try:
            car.sock.sendto(payload, car.addr)
        except OSError as exc:  # a client that went away must not take the server down
            log.debug("SCR port %d: send to %s failed: %s", car.port, car.addr, exc)


def car_state(sim: Any, race_pos: int = 1) -> CarState:
    """The SCR state message of one simulated car (see the module docstring for the groups
    beyond the 31 sensors)."""
    return CarState.from_observation(
        sim.observation(),
        curLapTime=float(sim.time_s),
        damage=0.0,
        distFromStart=float(sim.dist_from_start),
        distRaced=float(sim.dist_raced),
        fuel=FUEL_L,
        lastLapTime=0.0,
        racePos=int(race_pos),
    )


def serve(track: str = "zcourse", port: int = codec.DEFAULT_PORT, host: str = "127.0.0.1", num_cars: int = 1,
          *, max_steps: int | None = None, env_config: Any = None, **options: Any) -> list[dict[str, Any]]:
    """Run an SCR server in the foreground (``comfort-irl serve``) until interrupted, or until
    every car has made ``max_steps`` control steps (over all its episodes). Returns ``stats()``.

    options: the other :class:`ServerConfig` fields (reply_timeout_s, client_timeout_s,
    max_episode_steps, seed, warn_interval_s). env_config: a ``comfort_irl.sim.EnvConfig``
    for the vehicle, time steps and episode start (default: the built-in env's).
    """
    cfg = ServerConfig(track=track, port=port, host=host, num_cars=num_cars, **options)
    server = SCRServer(cfg, env_config=env_config)
    ports = server.ports
    log.warning("SCR server: track %s, %d car(s) on udp://%s:%s", cfg.track, cfg.num_cars, cfg.host,
                ports[0] if len(ports) == 1 else f"{ports[0]}-{ports[-1]}")
    try:
        if max_steps is None:
            server.serve_forever()
        else:
            server.start()
            while server._thread is not None and server._thread.is_alive():
                if all(c.total_steps >= max_steps for c in server._cars):
                    break
                time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        stats = server.stats()
        server.close()
    return stats


if __name__ == "__main__":
    # ``python -m comfort_irl.scr.server ARGS`` is ``comfort-irl serve ARGS`` (one parser). Only run as
    # a script, never on import: importing the server does not pull in the pipeline above it.
    import sys

    from comfort_irl.cli import main as cli_main

    raise SystemExit(cli_main(["serve", *sys.argv[1:]]))
