"""Every error a command prints is one line; --debug (before or after the subcommand) or
COMFORT_IRL_DEBUG=1 adds the traceback (issue 23, item 6)."""

import pytest

from comfort_irl.pipeline import stages as stages_mod
from comfort_irl.cli import build_parser, main
from comfort_irl.cli.command import DEBUG_ENV
from comfort_irl.jobs.executor import LocalExecutor
from comfort_irl.scr.connection import SCRConnectionError


def _race(job):
    """An expert attempt in a spawned worker; attempt 3's TORCS race died (the issue's case)."""
    if job["tag"] == "attempt3":
        raise SCRConnectionError("car 2 on 127.0.0.1:3003: torcs-bin silent\nno state within 10 s")
    return job["tag"]


def _attempts_on_two_workers(run_dir, cfg, progress, executor=None):
    LocalExecutor(2).map(_race, [{"stage": "train-experts", "tag": f"attempt{i}"} for i in (2, 3)])
    raise AssertionError("unreachable: attempt3 fails")


JOB_LINE = ("comfort-irl: error: 1 job(s) failed on the local executor: train-experts attempt3: SCRConnectionError: "
            "no state within 10 s; the jobs that finished are kept, run the same command again to resume with the "
            "missing ones")


@pytest.fixture
def failing_experts(monkeypatch, tmp_path):
    monkeypatch.delenv(DEBUG_ENV, raising=False)
    monkeypatch.setitem(stages_mod.STAGE_FUNCTIONS, "train-experts", _attempts_on_two_workers)
    return ["train-experts", "--profile", "quick", "--out", str(tmp_path / "run"), "--no-progress"]


def test_a_failed_job_is_one_line_naming_the_job_and_its_cause(failing_experts, capfd):
    assert main(failing_experts) == 2
    err = capfd.readouterr().err  # the file descriptor: the workers' stderr too
    assert err.splitlines() == [JOB_LINE + " (run with --debug for the traceback)"]


@pytest.mark.parametrize("where", ["before", "after", "env"])
def test_debug_prints_the_tracebacks_then_the_line(failing_experts, capfd, monkeypatch, where):
    argv = {"before": ["--debug", *failing_experts], "after": [*failing_experts, "--debug"], "env": failing_experts}[where]
    if where == "env":
        monkeypatch.setenv(DEBUG_ENV, "1")
    assert main(argv) == 2
    err = capfd.readouterr().err
    assert err.splitlines()[-1] == JOB_LINE
    assert err.startswith("Traceback (most recent call last):")  # the command's own
    assert "--- traceback of train-experts attempt3 ---" in err and 'in _race' in err  # the worker's
    assert "SCRConnectionError: car 2 on 127.0.0.1:3003: torcs-bin silent" in err


def test_an_unexpected_exception_is_one_line_with_its_type(monkeypatch, tmp_path, capsys):
    def bug(run_dir, cfg, progress, executor=None):
        raise RuntimeError("something nobody foresaw\nin two lines")

    monkeypatch.delenv(DEBUG_ENV, raising=False)
    monkeypatch.setitem(stages_mod.STAGE_FUNCTIONS, "train-experts", bug)
    argv = ["train-experts", "--profile", "quick", "--out", str(tmp_path / "run"), "--no-progress"]
    assert main(argv) == 2
    out = capsys.readouterr()
    assert out.err.splitlines() == ["comfort-irl: error: RuntimeError: something nobody foresaw; in two lines "
                                    "(run with --debug for the traceback)"]
    assert main(["--debug", *argv]) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last):" in err and "in bug" in err
    assert err.splitlines()[-1] == "comfort-irl: error: RuntimeError: something nobody foresaw; in two lines"


def test_debug_is_in_the_help_of_every_command():
    parser = build_parser()
    assert "--debug" in parser.format_help()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():
        assert "--debug" in p.format_help(), name
    ns = parser.parse_args(["config"])
    assert ns.debug is False  # a subcommand's --debug default never resets the top-level one
    assert parser.parse_args(["--debug", "config"]).debug and parser.parse_args(["config", "--debug"]).debug
