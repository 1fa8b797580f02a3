"""A bare SCR client on a UDP socket, written with the codec, for protocol tests."""

from __future__ import annotations

import socket

from comfort_irl.scr import codec
from comfort_irl.scr.codec import CarControl
from comfort_irl.sim.observation import SCR_DEFAULT_TRACK_ANGLES_DEG


class RawClient:
    def __init__(self, port: int, host: str = "127.0.0.1", timeout_s: float = 5.0):
        self.addr = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(timeout_s)

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def recv(self, timeout_s: float | None = None) -> bytes:
        if timeout_s is not None:
            old = self.sock.gettimeout()
            self.sock.settimeout(timeout_s)
        try:
            return self.sock.recvfrom(65536)[0]
        finally:
            if timeout_s is not None:
                self.sock.settimeout(old)

    def pending(self, wait_s: float = 0.05) -> list[bytes]:
        """Everything that arrives within ``wait_s`` of the last datagram."""
        out = []
        while True:
            try:
                out.append(self.recv(wait_s))
            except socket.timeout:
                return out

    def init(self, angles=SCR_DEFAULT_TRACK_ANGLES_DEG, raw: bytes | None = None) -> codec.CarState:
        self.send(raw if raw is not None else codec.format_init(angles))
        assert codec.server_event(self.recv()) == "identified"
        return codec.parse_state(self.recv())

    def restart(self) -> None:
        """(meta 1), answered by ***restart***: the race waits for a new init (as TORCS's)."""
        self.send(codec.format_control(CarControl(meta=1)))
        assert codec.server_event(self.recv()) == "restart"

    def control(self, ctrl: CarControl = CarControl()) -> bytes:
        self.send(codec.format_control(ctrl))
        return self.recv()

    def close(self) -> None:
        self.sock.close()
