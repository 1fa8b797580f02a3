"""The client side of the SCR protocol: one UDP socket to one car of an SCR server.

Used by :class:`comfort_irl.scr.client_env.SCRClientEnv`; works with TORCS + ``scr_server``
and with :class:`comfort_irl.scr.server.SCRServer`. Every wait is bounded.
"""

from __future__ import annotations

import errno
import logging
import math
import socket
import time
from typing import Sequence

from . import codec
from ..sim.address import SimulatorAddress
from .codec import CarControl, CarState, SCRProtocolError

__all__ = ["SCRConnectionError", "SCRServerSilent", "SCRConnection", "parse_simulator_uri", "free_udp_port"]

log = logging.getLogger(__name__)


GONE_AFTER_S = 1.0
"""Mid-race, silence this long after a port unreachable means the server is gone [s]: a live one
answers our controls within its reply timeout, and the ICMP says its port had no socket. Silence
this long without one makes the client send its identification again (``exchange``): a TORCS race
killed after our controls reached it is relaunched by its supervisor within ~0.05 s, so no ICMP
comes back and its port is open again, but the new race drops controls unread while it waits for
a client; it answers an init with ``***identified***``, which a live race of our robot ignores from
its own client."""


class SCRConnectionError(ConnectionError):
    """No (or no sensible) answer from an SCR server; the message names host:port."""


class SCRServerSilent(SCRConnectionError):
    """The server stopped answering mid-race (silent or port unreachable): it may have died and
    been restarted, so a client may identify again (``SCRClientEnv`` does)."""


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port on ``host`` that the OS reports free now (for starting a server process on a
    known port; an in-process ``SCRServer`` can take ``port=0`` instead)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def parse_simulator_uri(uri: str) -> tuple[str, int]:
    """``"scr://HOST:PORT"`` → (HOST, PORT); ``scr://HOST`` means port 3001 (``sim.address``).

    Raises ValueError with the expected form for anything else (``builtin`` included).
    """
    addr = SimulatorAddress.parse(uri)
    if addr.builtin:
        raise ValueError(f"simulator URI {uri!r}: expected scr://HOST:PORT (e.g. scr://127.0.0.1:3001)")
    return addr.host, addr.port


class SCRConnection:
    """A UDP conversation with one car of an SCR server.

    identify(): send ``ID(init angles)`` every ``retry_s`` until ``***identified***`` (at most
      ``connect_timeout_s``), then read the first state.
    exchange(ctrl): send controls, return (next state, event "shutdown"/"restart" or None).
    restart(): ``(meta 1)`` and wait (bounded) for ``***restart***``.
    """

    def __init__(self, host: str, port: int, *, angles_deg: Sequence[float], client_id: str = codec.CLIENT_ID,
                 connect_timeout_s: float = 10.0, step_timeout_s: float = 10.0, retry_s: float = 1.0) -> None:
        self.host, self.port = host, int(port)
        self.angles_deg = tuple(float(a) for a in angles_deg)
        self.client_id = client_id
        codec.format_init(self.angles_deg, client_id)  # validates angles and id now
        self.connect_timeout_s = float(connect_timeout_s)
        self.step_timeout_s = float(step_timeout_s)
        self.retry_s = float(retry_s)
        try:
            infos = socket.getaddrinfo(host, self.port, type=socket.SOCK_DGRAM)
        except socket.gaierror as exc:
            raise SCRConnectionError(f"SCR server {host}:{port}: cannot resolve host ({exc})") from exc
        self._family, _, _, _, self._addr = infos[0]
        self._sock = self._open()
        self.identified = False
        self._probed = False  # our init was sent again mid-race (GONE_AFTER_S) since the last identify()
        self.refused = False  # an ICMP port unreachable came back since the last check
        self.skipped = 0  # stale or unparsable datagrams read past
        self.last_skipped = 0  # states the last exchange() read past (the server stepped on its own)

    @property
    def where(self) -> str:
        return f"{self.host}:{self.port}"

    def _open(self) -> socket.socket:
        sock = socket.socket(self._family, socket.SOCK_DGRAM)
        # connect(): only the server's datagrams are received, and an unreachable port is reported
        sock.connect(self._addr)
        return sock

    def close(self) -> None:
        self._sock.close()
        self.identified = False

    def reconnect(self, seed: int | None = None) -> CarState:
        """identify() again from a fresh socket, after the server went silent mid-race: a new source
        port, because TORCS's robot ignores a repeated init from its client's address (it takes a
        car over from another one), and the old socket's queued ICMP errors go with it."""
        self._sock.close()
        self._sock = self._open()
        self.identified = False
        return self.identify(seed)

    def _send(self, data: bytes) -> bool:
        try:
            self._sock.send(data)
            return True
        except ConnectionRefusedError:
            return False

    def _recv(self, timeout_s: float, gone_after_s: float = math.inf) -> bytes | None:
        """One datagram, or None when nothing came within ``timeout_s``.

        An ICMP "port unreachable" (nobody listens, or the server went away) is reported by
        Linux on the next read, even when datagrams are queued behind it: note it in
        ``self.refused`` and keep reading until the deadline, or ``gone_after_s`` after it."""
        deadline = time.monotonic() + max(timeout_s, 0.0)
        while True:
            left = deadline - time.monotonic()
            # timeout 0: a non-blocking read (a socket timeout is rounded up to whole milliseconds)
            self._sock.settimeout(left if left > 0 else 0.0)
            try:
                return self._sock.recv(65536)
            except (socket.timeout, BlockingIOError):
                return None
            except ConnectionRefusedError:
                self.refused = True
                deadline = min(deadline, time.monotonic() + gone_after_s)
                if deadline - time.monotonic() <= 0:
                    return None
                time.sleep(min(0.01, max(deadline - time.monotonic(), 0.0)))
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                    return None
                raise

    def drain(self) -> list[bytes]:
        """Read and return everything already queued, without waiting."""
        out = []
        while (d := self._recv(0.0)) is not None:
            out.append(d)
            if len(out) > 10000:
                break
        return out

    def identify(self, seed: int | None = None) -> CarState:
        """Handshake and first state; raises :class:`SCRConnectionError` on no answer.

        seed: sent as our ``(seed n)`` init group (TORCS ignores it; our server seeds the
        car's episode starts with it)."""
        init_msg = codec.format_init(self.angles_deg, self.client_id, seed)
        self._probed = False
        self.drain()
        deadline = time.monotonic() + self.connect_timeout_s
        while True:
            now = time.monotonic()
            if now >= deadline:
                raise SCRConnectionError(
                    f"no SCR server answered at {self.where} within {self.connect_timeout_s:g} s "
                    f"(start one with `comfort-irl serve --port {self.port}`, or TORCS with scr_server)")
            self._send(init_msg)
            wait_until = min(deadline, now + self.retry_s)
            while (left := wait_until - time.monotonic()) > 0:
                data = self._recv(left)
                if data is None:
                    continue
                if codec.server_event(data) == "identified":
                    self.identified = True
                    state = self._next_state_after_identify(deadline, init_msg)
                    if state is not None:
                        return state
                    self.identified = False  # the server died in the handshake: look for its restart
                    log.warning("SCR server %s died between ***identified*** and the first state; identifying again",
                                self.where)
                    break
                self.skipped += 1  # a state of an earlier episode, still in flight

    def _port_closed(self) -> bool:
        """Whether nobody listens on the server's port: an empty datagram from a throwaway socket
        comes back as port unreachable (a server drops it as malformed)."""
        with socket.socket(self._family, socket.SOCK_DGRAM) as probe:
            probe.connect(self._addr)
            probe.settimeout(0.2)
            try:
                probe.send(b"")
                probe.recv(1)
            except ConnectionRefusedError:
                return True
            except OSError:  # the timeout: nothing came back
                pass
        return False

    def _next_state_after_identify(self, deadline: float, init_msg: bytes) -> CarState | None:
        """The first state; None when the server's process died in between (TORCS killed during
        its rolling start): after each GONE_AFTER_S of waiting its port is probed, and, open, sent
        ``init_msg`` again: a race relaunched that fast answers it (GONE_AFTER_S), a live one of
        our robot ignores it."""
        limit = max(deadline, time.monotonic() + self.step_timeout_s)
        reinit = False
        while (left := limit - time.monotonic()) > 0:
            data = self._recv(min(left, GONE_AFTER_S))
            if data is None:
                if self._port_closed():
                    return None
                reinit = self._send(init_msg) or reinit
                continue
            ev = codec.server_event(data)
            if ev == "identified":
                if reinit:  # the relaunched race's answer: its first state comes next
                    reinit = False
                    log.warning("SCR server %s died between ***identified*** and the first state and is back: "
                                "identified again", self.where)
                continue
            if ev is not None:
                raise SCRConnectionError(f"SCR server {self.where}: got ***{ev}*** instead of the first state")
            return self._parse(data)
        raise SCRConnectionError(f"SCR server {self.where}: identified, but no state came within "
                                 f"{self.step_timeout_s:g} s")

    def _parse(self, data: bytes) -> CarState:
        try:
            return codec.parse_state(data)
        except SCRProtocolError as exc:
            raise SCRConnectionError(f"SCR server {self.where}: unreadable state message: {exc}") from exc

    def exchange(self, ctrl: CarControl) -> tuple[CarState | None, str | None]:
        """Send controls; return (newest state, event). The event is "shutdown" or "restart"
        when the server ended the race (the state may then be the race's last one, or None).
        When states queued up (the server stepped on without us, TORCS timing) the newest is
        returned. Raises :class:`SCRServerSilent` after ``step_timeout_s`` of silence,
        ``GONE_AFTER_S`` after a port unreachable (the server's process is gone), or once the
        server answers the identification sent again after each GONE_AFTER_S of silence (a race
        relaunched on the port: GONE_AFTER_S)."""
        self.refused = False
        if not self._send(codec.format_control(ctrl)):
            raise SCRServerSilent(f"SCR server {self.where} is gone (port unreachable)")
        deadline = time.monotonic() + self.step_timeout_s
        while (data := self._recv(min(GONE_AFTER_S, deadline - time.monotonic()), GONE_AFTER_S)) is None:
            if self.refused or time.monotonic() >= deadline:
                break
            # silent without a port unreachable: a relaunched race would be waiting for an init
            self._probed = True
            if not self._send(codec.format_init(self.angles_deg, self.client_id)):
                self.refused = True
                break
        if data is None:
            if self.refused:
                raise SCRServerSilent(f"SCR server {self.where} is gone (port unreachable, no state after our controls)")
            raise SCRServerSilent(f"SCR server {self.where}: no state within {self.step_timeout_s:g} s of our controls")
        state_msg, event = None, None
        self.last_skipped = 0
        for m in (data, *self.drain()):
            ev = codec.server_event(m)
            if ev == "identified" and self._probed:  # the answer to our init: a new race, not ours
                self.identified = False
                raise SCRServerSilent(f"SCR server {self.where} was restarted (it answered our identification, "
                                      f"sent after {GONE_AFTER_S:g} s of silence)")
            if ev in ("shutdown", "restart"):
                event = ev
                self.identified = False
                break
            if ev is None:
                if state_msg is not None:
                    self.skipped += 1
                    self.last_skipped += 1
                state_msg = m
        return (self._parse(state_msg) if state_msg is not None else None), event

    def peek_event(self, timeout_s: float) -> str | None:
        """Wait up to ``timeout_s`` for the next datagram; if it is ``***shutdown***`` or
        ``***restart***`` consume it and return "shutdown"/"restart", else leave it queued and
        return None."""
        self._sock.settimeout(timeout_s if timeout_s > 0 else 0.0)
        try:
            data = self._sock.recv(65536, socket.MSG_PEEK)
        except (socket.timeout, BlockingIOError, ConnectionRefusedError):
            return None
        ev = codec.server_event(data)
        if ev in ("shutdown", "restart"):
            self._recv(0.0)
            self.identified = False
            return ev
        return None

    def restart(self, timeout_s: float = 5.0) -> bool:
        """Ask for a restart with ``(meta 1)``; True once ``***restart***`` (or ``***shutdown***``)
        came back within ``timeout_s``."""
        if not self.identified:
            return False
        self._send(codec.format_control(CarControl(meta=codec.META_RESTART)))
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            data = self._recv(left)
            if data is not None and codec.server_event(data) in ("restart", "shutdown"):
                self.identified = False
                return True
        self.identified = False
        return False
