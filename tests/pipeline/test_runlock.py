"""One writer per run directory (issue 23, item 4): RUN/.lock, held by every command that writes
the run; a second command is refused at once naming the holder; a SIGKILLed holder blocks nobody."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from comfort_irl.cli import build_parser, command_of, main
from comfort_irl.pipeline.config import load_pipeline_config, save_run_config
from comfort_irl.jobs.runlock import LOCK_ENV, LOCK_NAME, run_lock

SRC = Path(__file__).resolve().parents[2] / "src"

# a process that takes RUN's lock as a command would, says so, and holds it until killed
HOLDER = textwrap.dedent("""
    import sys, time
    from comfort_irl.jobs.runlock import run_lock
    with run_lock(sys.argv[1], "comfort-irl analyse --run " + sys.argv[1]):
        print("held", flush=True)
        time.sleep(600)
""")


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k != LOCK_ENV}
    return dict(env, PYTHONPATH=str(SRC), **extra)


def _start_holder(run: Path) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", HOLDER, str(run)], stdout=subprocess.PIPE, text=True, env=_env())
    assert p.stdout.readline().strip() == "held"
    return p


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.kill()
    p.wait(timeout=30)


@pytest.fixture
def run(tmp_path):
    run = tmp_path / "run"
    save_run_config(run, load_pipeline_config("quick"))
    return run


def _one_error_line(capsys) -> str:
    out = capsys.readouterr()
    lines = out.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("comfort-irl: error: "), out.err
    return lines[0]


def test_a_second_command_is_refused_naming_the_holder_and_a_killed_holder_blocks_nobody(run, capsys):
    holder = _start_holder(run)
    try:
        assert main(["analyse", "--run", str(run), "--no-progress"]) == 2
        line = _one_error_line(capsys)
        assert f"in use by PID {holder.pid} (`comfort-irl analyse --run {run}`, started " in line, line
        # the same from the shell: exit status 2, that one line, nothing on stdout
        res = subprocess.run([sys.executable, "-m", "comfort_irl.cli", "repair", "--run", str(run)],
                             capture_output=True, text=True, timeout=120, env=_env())
        assert res.returncode == 2 and res.stdout == ""
        assert len(res.stderr.splitlines()) == 1 and f"in use by PID {holder.pid}" in res.stderr, res.stderr
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=30)
        stale = json.loads((run / LOCK_NAME).read_text())
        assert stale["pid"] == holder.pid  # the dead holder's record is still there...
        assert main(["repair", "--run", str(run)]) == 0  # ...and blocks nobody: the kernel dropped its flock
        capsys.readouterr()
        assert json.loads((run / LOCK_NAME).read_text())["pid"] == os.getpid()  # overwritten by the new holder
    finally:
        _stop(holder)


def test_two_train_experts_at_once_the_second_exits_at_once(tmp_path, capsys):
    """The issue's reproduction: `train-experts --profile quick --out R` twice at once."""
    out = tmp_path / "R"
    first = subprocess.Popen([sys.executable, "-m", "comfort_irl.cli", "train-experts", "--profile", "quick",
                              "--out", str(out), "--no-progress"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             env=_env(), start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while True:  # until the first command has taken the lock and recorded itself
            try:
                if json.loads((out / LOCK_NAME).read_text()).get("pid") == first.pid:
                    break
            except (OSError, ValueError):
                pass
            assert first.poll() is None and time.monotonic() < deadline, "the first train-experts never took the lock"
            time.sleep(0.1)
        t0 = time.monotonic()
        assert main(["train-experts", "--profile", "quick", "--out", str(out), "--no-progress"]) == 2
        wall = time.monotonic() - t0
        line = _one_error_line(capsys)
        assert f"in use by PID {first.pid} (`comfort-irl train-experts --profile quick --out {out} --no-progress`" in line
        # refused before any work: parsing and one flock call (a training takes minutes)
        assert wall < 5, wall
        assert json.loads((out / LOCK_NAME).read_text())["pid"] == first.pid  # the holder's record untouched
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)  # the command and its spawned workers
        first.wait(timeout=30)


def test_every_command_that_writes_a_run_holds_its_lock(run, tmp_path, capsys):
    holder = _start_holder(run)
    commands = [["reproduce", "--profile", "quick", "--out", str(run)],
                ["train-experts", "--profile", "quick", "--out", str(run)],
                *[[c, "--run", str(run)] for c in ("generate", "irl", "train-shaped", "controls", "analyse")],
                ["sweep", "--run", str(run), "--grid", str(tmp_path / "grid.toml")],
                ["transfer", "--run", str(run), "--tracks", "zcourse"],
                ["torcs", "compare", "--run", str(run), "--no-drive"],
                ["repair", "--run", str(run)]]
    try:
        config = (run / "config.json").read_bytes()
        for argv in commands:
            assert main(argv) == 2, argv
            assert f"in use by PID {holder.pid}" in _one_error_line(capsys), argv
        assert (run / "config.json").read_bytes() == config  # none of them wrote
    finally:
        _stop(holder)


# the subcommands that write no run directory (serve, drive and tracks write elsewhere or nothing)
NOT_A_RUN = {"drive", "serve", "tracks", "config", "judge", "docs", "torcs build", "torcs export-track", "torcs serve",
             "torcs fidelity", "torcs fit"}  # fidelity and fit write their --out directory, not a run


def test_each_subcommand_is_either_locked_or_writes_no_run(tmp_path):
    """A new subcommand must be placed: its ``writes_run`` names the run it writes, or it is in NOT_A_RUN."""
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    names = []
    for name, p in sub.choices.items():
        tsub = [a for a in p._actions if a.dest == "torcs_command"]
        names += [f"{name} {t}" for t in tsub[0].choices] if tsub else [name]
    for name in names:
        if name == "analyze":
            continue
        argv = name.split()
        ns = type("Args", (), {"command": argv[0], "torcs_command": argv[1] if len(argv) > 1 else None,
                               "run": "R", "out": "R"})()
        assert (command_of(ns.command).writes_run(ns) is None) == (name in NOT_A_RUN), name


def test_the_lock_passes_through_for_the_holders_process_tree_only(run):
    probe = textwrap.dedent("""
        import sys
        from comfort_irl.jobs.runlock import RunLocked, run_lock
        try:
            with run_lock(sys.argv[1], "probe"):
                print("wrote under the lock")
        except RunLocked as exc:
            print("refused:", exc)
    """)
    with run_lock(run, "comfort-irl sweep --run R") as path:
        with run_lock(run, "nested") as again:  # lower code of the same command: passes through
            assert again == path
        child = dict(os.environ, PYTHONPATH=str(SRC))  # a worker inherits the command's environment
        assert LOCK_ENV in child
        res = subprocess.run([sys.executable, "-c", probe, str(run)], capture_output=True, text=True, timeout=120, env=child)
        assert res.stdout.strip() == "wrote under the lock", res.stdout + res.stderr
        res = subprocess.run([sys.executable, "-c", probe, str(run)], capture_output=True, text=True, timeout=120, env=_env())
        assert res.stdout.startswith("refused:") and "comfort-irl sweep --run R" in res.stdout, res.stdout + res.stderr
    assert LOCK_ENV not in os.environ  # restored on release
    with run_lock(run):  # and free again
        pass


def test_a_new_directory_of_a_failed_command_is_removed_with_its_lock(tmp_path, capsys):
    out = tmp_path / "fresh"
    assert main(["train-experts", "--profile", "quick", "--set", "experts.k=0", "--out", str(out)]) == 2
    capsys.readouterr()
    assert not out.exists()  # the lock made it; nothing else was written, so it went with the lock
    with run_lock(out):
        (out / "kept.txt").write_text("work")
    assert (out / "kept.txt").read_text() == "work"  # a directory with work in it stays
