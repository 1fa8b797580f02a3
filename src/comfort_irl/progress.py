"""Progress of a long piece of work: a tqdm bar on a terminal, plain lines in a log.

Where the stream (stderr unless told) is a terminal, ``Progress`` is a tqdm bar. Anywhere else
(``make quick > log 2>&1``, a pipe, CI) a carriage-return bar would pile up into one line of
several KB, so it writes plain lines instead, never a ``\\r``::

    experts: 1/2 experts, 41 s elapsed, about 41 s left (tried=3 running=1)
    ddpg seed 100: 12032/120000 steps (10%), 38 s elapsed, up to about 5 min 41 s left (ret=-3.2 ok=0 ay=0.31g)
    ddpg seed 100: 30080/120000 steps (25%), stopped early after 1 min 35 s (eval_ok=1 eval_ay=0.12g)

One line per unit of work when the units are coarse (``total <= 50``: experts, cells, steps of
a stage); for fine units (env steps, epochs) one line at each tenth of the total, and between
those at most one every ``every_s`` seconds, so a stage writes a bounded number of lines. The
time left is this call's pace (units done here per second) times the units left; ``early_stop``
says the work may end before ``total`` (a training that stops on a pass), and the estimate is
then an upper bound ("up to about").
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any, Callable, TextIO

__all__ = ["Progress", "duration", "is_terminal"]

COARSE_MAX = 50  # up to this many units: a line per unit; above it, a line per tenth


def duration(seconds: float) -> str:
    """``seconds`` for a reader: "59 s", "1 min 01 s", "1 h 02 min"."""
    s = int(round(seconds))
    return f"{s} s" if s < 60 else f"{s // 60} min {s % 60:02d} s" if s < 3600 else f"{s // 3600} h {s % 3600 // 60:02d} min"


def is_terminal(stream: Any) -> bool:
    """True when ``stream`` is a terminal (a closed or odd stream is not)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class Progress:
    """``total`` units of work named ``desc``: a tqdm bar when ``stream`` is a terminal (or ``bar``
    says so), else plain lines (see the module). ``enabled=False``: nothing at all (``--no-progress``).

    ``update(n)`` adds units, ``set(n)`` sets the count (``bar.n`` of tqdm), ``set_postfix`` and
    ``set_postfix_str`` attach a note (on a bar as tqdm does, in a line at its end), ``line()``
    writes a line now if anything changed since the last, ``write`` prints a message above the
    bar (or as a line), ``close`` ends it (in a log, a last line unless one said "done": after
    that line, none)."""

    def __init__(self, total: int, desc: str, unit: str = "unit", *, initial: int = 0, enabled: bool = True,
                 stream: TextIO | None = None, bar: bool | None = None, leave: bool = True, early_stop: bool = False,
                 every_s: float = 60.0, clock: Callable[[], float] = time.monotonic):
        self.total, self.desc, self.unit = max(0, int(total)), desc, unit
        self.n = self.initial = max(0, int(initial))
        self.enabled, self.early_stop, self.every_s, self.clock = enabled, early_stop, every_s, clock
        self.stream = stream
        self.note = ""
        self.closed = False
        self.t0 = self.last_t = clock()
        self.last: tuple[int, str] | None = None  # (count, note) of the last plain line
        self.step = 1 if self.total <= COARSE_MAX else math.ceil(self.total / 10)
        self.next_mark = (self.n // self.step + 1) * self.step
        self.tqdm: Any = None
        if enabled and (bar if bar is not None else is_terminal(self._stream())):
            from tqdm.auto import tqdm

            self.tqdm = tqdm(total=self.total, initial=self.n, desc=desc, unit=unit, dynamic_ncols=True, leave=leave,
                             file=self._stream())

    def _stream(self) -> TextIO:
        return self.stream if self.stream is not None else sys.stderr  # looked up late: a redirected stderr counts

    @property
    def plain(self) -> bool:
        """True when this writes plain lines (enabled, no bar)."""
        return self.enabled and self.tqdm is None and not self.closed

    # the count
    def update(self, n: int = 1) -> None:
        if self.tqdm is not None:
            self.tqdm.update(n)
            return
        self.n += n
        if self.plain and n > 0 and not self._said_done() and (self.n >= self.next_mark or self.n >= self.total
                                                               or self.clock() - self.last_t >= self.every_s):
            self._line()

    def set(self, n: int) -> None:
        """Set the count to ``n`` (a line when it grew)."""
        if self.tqdm is not None:
            self.tqdm.n = n
            self.tqdm.refresh()
            return
        grew = n > self.n
        self.n = n
        if self.plain and grew and not self._said_done():
            self._line()

    # the note
    def set_postfix(self, refresh: bool = False, **fields: Any) -> None:
        if self.tqdm is not None:
            self.tqdm.set_postfix(refresh=refresh, **fields)
        else:
            self.note = " ".join(f"{k}={v}" for k, v in fields.items())

    def set_postfix_str(self, text: str, refresh: bool = False) -> None:
        if self.tqdm is not None:
            self.tqdm.set_postfix_str(text, refresh=refresh)
        else:
            self.note = text

    # lines
    def line(self) -> None:
        """A plain line now, if the count or the note changed since the last line (nothing on a bar,
        nor after a line that said "done")."""
        if self.plain and self.last != (self.n, self.note) and not self._said_done():
            self._line()

    def write(self, message: str) -> None:
        """``message`` on a line of its own: above the bar, or plain (also when closed or disabled)."""
        if self.tqdm is not None and not self.closed:
            self.tqdm.write(message, file=self._stream())
        else:
            print(message, file=self._stream(), flush=True)

    def close(self) -> None:
        if self.closed:
            return
        if self.tqdm is not None:
            self.tqdm.close()
        elif self.plain and not self._said_done():
            self._line(closing=True)  # the end, unless a line said "done"
        self.closed = True

    def text(self, closing: bool = False) -> str:
        """The plain line for the count as it is now."""
        elapsed = self.clock() - self.t0
        units = self.unit if self.unit.endswith("s") else self.unit + "s"
        count = f"{self.n}/{self.total} {units}"
        if self.total > COARSE_MAX:
            count += f" ({100 * self.n // max(1, self.total)}%)"
        if self.n >= self.total:
            when = f"done in {duration(elapsed)}"
        elif closing:
            when = f"{'stopped early' if self.early_stop else 'stopped'} after {duration(elapsed)}"
        else:
            when = f"{duration(elapsed)} elapsed"
            ran = self.n - self.initial
            if ran > 0:
                left = elapsed / ran * (self.total - self.n)
                when += f", {'up to about' if self.early_stop else 'about'} {duration(left)} left"
        return f"{self.desc}: {count}, {when}" + (f" ({self.note})" if self.note else "")

    def _said_done(self) -> bool:
        return self.last is not None and self.last[0] >= self.total

    def _line(self, closing: bool = False) -> None:
        print(self.text(closing), file=self._stream(), flush=True)
        self.last = (self.n, self.note)
        self.last_t = self.clock()
        self.next_mark = (self.n // self.step + 1) * self.step

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
