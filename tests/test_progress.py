"""comfort_irl.progress: a tqdm bar on a terminal, plain readable lines anywhere else (issue 31,
item 10: `make quick > log 2>&1` had one line of several KB per stage, carriage returns and all)."""

from __future__ import annotations

import io
import re
import sys

import pytest

from comfort_irl.progress import Progress, duration


class Clock:
    def __init__(self, t: float = 1000.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


class FakeTTY(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_log_gets_one_plain_line_per_unit_with_the_count_and_the_time_left():
    out, clock = io.StringIO(), Clock()
    p = Progress(4, "experts", "expert", stream=out, clock=clock)
    assert p.tqdm is None and p.plain
    for k in range(4):
        clock.t += 10.0
        p.set_postfix(tried=k + 1)
        p.update()
    p.close()
    text = out.getvalue()
    assert "\r" not in text
    assert text.splitlines() == [
        "experts: 1/4 experts, 10 s elapsed, about 30 s left (tried=1)",
        "experts: 2/4 experts, 20 s elapsed, about 20 s left (tried=2)",
        "experts: 3/4 experts, 30 s elapsed, about 10 s left (tried=3)",
        "experts: 4/4 experts, done in 40 s (tried=4)",
    ]


def test_the_estimate_is_this_calls_pace_and_an_early_stop_says_so():
    """Resumed at 2 of 10 (initial): the pace is the units done here; a run that may stop early
    gives an upper bound, and one closed before the total says it stopped."""
    out, clock = io.StringIO(), Clock()
    p = Progress(10, "irl f", "epoch", initial=2, stream=out, clock=clock, early_stop=True)
    clock.t += 30.0
    p.update(3)
    clock.t += 5.0
    p.close()
    assert out.getvalue().splitlines() == [
        "irl f: 5/10 epochs, 30 s elapsed, up to about 50 s left",
        "irl f: 5/10 epochs, stopped early after 35 s",
    ]


def test_fine_units_give_a_bounded_number_of_lines():
    """120000 DDPG env steps in vector steps of 64 cars: a line at each tenth, plus at most one a
    minute (here 20 minutes in all), never one per step."""
    out, clock = io.StringIO(), Clock()
    total, n = 120_000, 64
    p = Progress(total, "ddpg seed 100", "step", stream=out, clock=clock, early_stop=True)
    for _ in range(total // n):
        clock.t += 0.64  # 1875 vector steps in 20 minutes
        p.set_postfix(ret="-1.0", ok=0, refresh=False)
        p.update(n)
    p.close()
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert 10 <= len(lines) <= 10 + 20 + 1, lines
    pcts = [int(m.group(1)) for line in lines if (m := re.search(r"\((\d+)%\)", line))]
    assert pcts == sorted(pcts) and pcts[-1] == 100
    assert all(re.match(r"ddpg seed 100: \d+/120000 steps \(\d+%\), ", line) for line in lines)
    assert "about" in lines[0] and "left" in lines[0] and lines[-1].startswith("ddpg seed 100: 120000/120000")


def test_fine_units_without_time_passing_give_a_line_per_tenth_only():
    out, clock = io.StringIO(), Clock()
    p = Progress(1000, "work", "step", stream=out, clock=clock)
    for _ in range(1000):
        p.update(1)
    p.close()
    assert len(out.getvalue().splitlines()) == 10


def test_set_and_line_give_a_line_per_finished_attempt_without_repeats():
    """The experts' count is the experts found; line() writes the attempt that failed too, once."""
    out, clock = io.StringIO(), Clock()
    p = Progress(2, "experts", "expert", stream=out, clock=clock)
    p.set_postfix(tried=0, running=1)
    p.set(0)
    clock.t += 60
    p.set_postfix(tried=1, running=1)  # a failed attempt: the count stays
    p.set(0)
    p.line()
    p.line()  # nothing changed: no second line
    clock.t += 60
    p.set_postfix(tried=2, running=1)
    p.set(1)  # an expert: the count grew, a line
    p.line()
    p.close()
    assert out.getvalue().splitlines() == [
        "experts: 0/2 experts, 1 min 00 s elapsed (tried=1 running=1)",
        "experts: 1/2 experts, 2 min 00 s elapsed, about 2 min 00 s left (tried=2 running=1)",
        "experts: 1/2 experts, stopped after 2 min 00 s (tried=2 running=1)",
    ]


def test_after_done_a_changed_note_alone_writes_nothing():
    """K experts found, then the attempt still running is cancelled: one "done" line, not two."""
    out, clock = io.StringIO(), Clock()
    p = Progress(2, "experts", "expert", stream=out, clock=clock)
    clock.t += 6
    p.set_postfix(tried=2, running=1)
    p.set(2)
    p.line()
    p.set_postfix(tried=2, running=0)
    p.set(2)
    p.line()
    p.close()
    assert out.getvalue().splitlines() == ["experts: 2/2 experts, done in 6 s (tried=2 running=1)"]


def test_past_the_total_no_more_lines():
    """A count that runs past the total (the last vector step of several cars) says "done" once."""
    out, clock = io.StringIO(), Clock()
    p = Progress(100, "ddpg seed 1", "step", stream=out, clock=clock)
    for _ in range(30):
        clock.t += 120
        p.update(8)
    p.close()
    lines = out.getvalue().splitlines()
    assert sum("done in" in ln for ln in lines) == 1 and lines[-1].startswith("ddpg seed 1: 104/100 steps")


def test_disabled_writes_nothing_and_write_still_prints():
    out = io.StringIO()
    p = Progress(5, "generate", "part", enabled=False, stream=out)
    p.update(5)
    p.line()
    p.close()
    assert out.getvalue() == ""
    Progress(1, "x", stream=out, bar=False).write("a message")
    assert out.getvalue() == "a message\n"


def test_a_terminal_gets_a_tqdm_bar(monkeypatch):
    made = []

    class FakeBar:
        def __init__(self, **kw):
            self.kw, self.calls = kw, []
            made.append(self)

        def __getattr__(self, name):
            return lambda *a, **k: self.calls.append((name, a, k))

    import tqdm.auto

    monkeypatch.setattr(tqdm.auto, "tqdm", FakeBar)
    tty = FakeTTY()
    p = Progress(7, "generate", "part", stream=tty, leave=False)
    assert not p.plain and made and made[0].kw["total"] == 7 and made[0].kw["file"] is tty
    assert made[0].kw["desc"] == "generate" and made[0].kw["leave"] is False
    p.update(2)
    p.set_postfix(ok=1)
    p.write("above the bar")
    p.close()
    assert [c[0] for c in made[0].calls] == ["update", "set_postfix", "write", "close"]
    assert tty.getvalue() == ""  # every byte went through tqdm


def test_the_stream_is_stderr_looked_up_late(monkeypatch):
    """A stderr redirected to a file (or captured) is not a terminal: plain lines go there."""
    buf = io.StringIO()
    monkeypatch.setattr(sys, "stderr", buf)
    p = Progress(2, "stage", "cell")
    p.update()
    p.update()
    p.close()
    assert buf.getvalue().splitlines()[-1].startswith("stage: 2/2 cells, done in")


def test_real_tqdm_on_a_terminal_and_none_of_its_bytes_in_a_log():
    """With the real tqdm: a terminal gets carriage returns (a bar), a log none."""
    tty, log = FakeTTY(), io.StringIO()
    for stream in (tty, log):
        p = Progress(200, "ddpg seed 1", "step", stream=stream)
        for _ in range(200):
            p.update()
        p.close()
    assert "\r" in tty.getvalue()
    assert "\r" not in log.getvalue() and len(log.getvalue().splitlines()) == 10


def test_training_logs_plain_lines_to_a_redirected_stderr(monkeypatch):
    """A real stage: a short DDPG training with stderr a file writes a few plain lines, no '\\r'."""
    from comfort_irl.agents.ddpg import DDPGConfig, train_ddpg
    from comfort_irl.sim.env import EnvConfig

    buf = io.StringIO()
    monkeypatch.setattr(sys, "stderr", buf)
    cfg = DDPGConfig(total_env_steps=2048, num_envs=8, warmup_steps=256, batch_size=64, eval_interval=512,
                     hidden_sizes=(16, 16), checkpoint_interval=10**6)
    # an evaluator that measures no a_y (the oracle-free one): its note has no "eval_ay=nang"
    train_ddpg(EnvConfig(), cfg, progress=True, evaluator=lambda policy: {"passed": False, "success": False})
    text = buf.getvalue()
    lines = [ln for ln in text.splitlines() if ln.startswith("ddpg seed")]
    assert "\r" not in text and "nan" not in text
    assert 2 <= len(lines) <= 12, lines
    assert "left" in lines[0] and lines[-1].startswith("ddpg seed 0: 2048/2048 steps (100%), done in")


@pytest.mark.parametrize("s, text", [(59, "59 s"), (61, "1 min 01 s"), (3725, "1 h 02 min")])
def test_duration(s, text):
    assert duration(s) == text
