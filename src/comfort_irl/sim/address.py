"""Where the driving task runs: the one parsed form of ``env.simulator`` / ``--simulator``.

    builtin                 this package's kernel
    scr://HOST:PORT         an SCR server (TORCS with scr_server, or ``comfort-irl serve``)
    scr://HOST              the same on the SCR default port, 3001
    scr://[IPv6]:PORT       an IPv6 host in brackets

Every layer that reads the setting asks ``SimulatorAddress.parse``: the config's check, the SCR
client's connection, the trainers' evaluation car (``shifted``), the command line's option.
"""

from __future__ import annotations

import dataclasses

__all__ = ["SimulatorAddress", "DEFAULT_SCR_PORT", "BUILTIN"]

DEFAULT_SCR_PORT = 3001  # scr_server's first car
BUILTIN = "builtin"
_FORM = "builtin or scr://HOST:PORT (e.g. scr://127.0.0.1:3001)"


@dataclasses.dataclass(frozen=True)
class SimulatorAddress:
    """``host``/``port`` of an SCR server, both None for the built-in simulator."""

    host: str | None = None
    port: int | None = None

    @classmethod
    def parse(cls, text: str) -> "SimulatorAddress":
        """The address ``text`` names; ValueError saying the expected form for anything else."""
        if text == BUILTIN:
            return cls()
        if not isinstance(text, str) or not text.startswith("scr://"):
            raise ValueError(f"simulator {text!r}: expected {_FORM}")
        rest = text[len("scr://"):].rstrip("/")
        if rest.startswith("["):  # [IPv6]:port
            host, _, tail = rest[1:].partition("]")
            port_s = tail[1:] if tail.startswith(":") else ""
        elif rest.count(":") > 1:
            raise ValueError(f"simulator {text!r}: write an IPv6 host in brackets, scr://[::1]:3001")
        else:
            host, _, port_s = rest.partition(":")
        if not host:
            raise ValueError(f"simulator {text!r}: no host; expected {_FORM}")
        if port_s == "":
            return cls(host, DEFAULT_SCR_PORT)
        if not port_s.isdigit() or not 0 < int(port_s) < 65536:
            raise ValueError(f"simulator {text!r}: port {port_s!r} is not a number in 1..65535")
        return cls(host, int(port_s))

    @property
    def builtin(self) -> bool:
        return self.host is None

    def shifted(self, cars: int) -> "SimulatorAddress":
        """The server's car ``cars`` places after this one (car i listens on PORT + i)."""
        if self.builtin:
            return self
        if self.port + cars > 65535:
            raise ValueError(f"simulator {self}: car {cars} after it would be on port {self.port + cars}, past 65535")
        return dataclasses.replace(self, port=self.port + cars)

    def __str__(self) -> str:
        if self.builtin:
            return BUILTIN
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"scr://{host}:{self.port}"
