"""The executor interface: results in job order, lazy job reading, one report of the jobs that
failed, the Ray option's message without Ray, and the CLI's executor options."""

import math
import sys

import pytest

from comfort_irl.jobs.executor import RAY_HINT, ExecutorUnavailable, JobFailed, LocalExecutor, make_executor


@pytest.mark.parametrize("workers", [1, 2])
def test_map_returns_results_in_job_order(workers):
    seen = []
    out = LocalExecutor(workers).map(math.factorial, [6, 0, 3, 5, 1], on_result=lambda job, r: seen.append((job, r)))
    assert out == [720, 1, 6, 120, 1]
    assert sorted(seen) == [(0, 1), (1, 1), (3, 6), (5, 120), (6, 720)]


def test_a_failed_job_is_reported_by_name_after_the_others_finish():
    ex = LocalExecutor(2)
    done = []
    jobs = [{"stage": "train-shaped", "tag": "seed100", "n": 4}, {"stage": "train-shaped", "tag": "seed101", "n": -1}]
    with pytest.raises(JobFailed) as info:
        for _, job, res in ex.stream(_factorial_of_n, jobs):
            done.append((job["tag"], res))
    assert done == [("seed100", 24)]  # the job beside the failed one is handed on, not lost
    assert info.value.failures == [("train-shaped seed101", "ValueError: factorial() not defined for negative values")]
    assert "run the same command again to resume" in str(info.value)


def _factorial_of_n(job):
    return math.factorial(job["n"])


def test_jobs_are_read_lazily_at_most_the_slots_ahead():
    """The expert search relies on it: it decides whether to hand out the next seed after each result."""
    pulled = []

    def jobs():
        for k in range(5):
            pulled.append(k)
            yield k

    ex = LocalExecutor(1)
    it = ex.stream(math.factorial, jobs())
    assert next(it) == (0, 0, 1) and pulled == [0]
    assert next(it) == (1, 1, 1) and pulled == [0, 1]
    it.close()
    assert pulled == [0, 1]


def test_ray_option_without_ray_says_how_to_get_it(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(ExecutorUnavailable, match=r"pip install 'comfort-irl\[ray\]'"):
        make_executor("ray")
    from comfort_irl.cli import main

    assert main(["reproduce", "--profile", "quick", "--out", "unused", "--executor", "ray"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"comfort-irl: error: {RAY_HINT}"]


def test_executor_options_are_checked():
    from comfort_irl.cli import build_parser

    args = build_parser().parse_args(["train-experts", "--out", "x", "--executor", "ray", "--ray-address", "auto"])
    assert (args.executor, args.ray_address, args.ray_max_retries) == ("ray", "auto", 3)
    with pytest.raises(ValueError, match="only with --executor ray"):
        make_executor("local", address="127.0.0.1:6379")
    with pytest.raises(ValueError, match="expected one of"):
        make_executor("dask")
    with pytest.raises(ValueError, match="expected >= 0"):
        LocalExecutor(-1)


def test_a_worker_that_dies_is_reported_not_lost():
    """A pool worker killed mid-job (os._exit: no exception, no result) ends the call with JobFailed."""
    import os

    with pytest.raises(JobFailed) as info:
        LocalExecutor(2).map(os._exit, [3, 3])
    assert [label for label, _ in info.value.failures] == ["3", "3"]
    assert all("BrokenProcessPool" in err for _, err in info.value.failures)


_ORPHAN_SCRIPT = '''
import os, sys, time
from comfort_irl.jobs.executor import LocalExecutor

def job(path):
    with open(path, "a") as f:
        f.write(f"{os.getpid()}\\n")
    time.sleep(60)

if __name__ == "__main__":
    out = sys.argv[1]
    LocalExecutor(2).map(job, [f"{out}/pids_{i}" for i in range(2)])
'''


def test_workers_do_not_outlive_a_killed_parent(tmp_path):
    """SIGKILL the process that owns the pool while its jobs run: the workers go with it."""
    import os
    import signal
    import subprocess
    import time

    script = tmp_path / "orphans.py"
    script.write_text(_ORPHAN_SCRIPT)
    proc = subprocess.Popen([sys.executable, str(script), str(tmp_path)])
    try:
        deadline = time.time() + 60
        while len(list(tmp_path.glob("pids_*"))) < 2 and time.time() < deadline:
            time.sleep(0.2)
        pids = [int(p.read_text()) for p in tmp_path.glob("pids_*")]
        assert len(pids) == 2
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()

    def alive(pid):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        with open(f"/proc/{pid}/stat") as f:  # a zombie waiting for init to reap it is gone too
            return f.read().split(") ")[1][0] != "Z"

    deadline = time.time() + 10
    while any(alive(p) for p in pids) and time.time() < deadline:
        time.sleep(0.1)
    left = [p for p in pids if alive(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert not left
