"""On a real Ray cluster (``make test-ray``: a head and a worker on 127.0.0.1, RAY_ADDRESS set):
the quick profile's shaped stage and a 2-point sweep with ``--executor ray`` give the local
executor's results, and a stage started on one executor finishes on the other; Ray workers killed mid-sweep are
retried and the sweep's results are still the local executor's."""

import csv
import json
import os
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

from comfort_irl.cli import main
from comfort_irl.pipeline.config import load_pipeline_config, save_run_config
from comfort_irl.jobs.manifest import run_stages
from comfort_irl.pipeline.stages import STAGE_NAMES, pipeline_stages

pytestmark = pytest.mark.ray
WALL = ("train_wall_s", "selected_wall_s")


@pytest.fixture(scope="module")
def cluster():
    address = os.environ.get("RAY_ADDRESS", "")
    if not address.startswith("127.0.0.1:"):
        pytest.fail("these tests need a Ray cluster on 127.0.0.1 in RAY_ADDRESS: run `make test-ray`")
    import ray

    ray.init(address=address, log_to_driver=False)
    nodes = [n for n in ray.nodes() if n["Alive"]]
    ray.shutdown()
    assert len(nodes) == 2 and {n["NodeManagerAddress"] for n in nodes} == {"127.0.0.1"}
    return address


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory, cluster):
    """The quick profile's experts, datasets and reward model, trained locally."""
    run = tmp_path_factory.mktemp("ray") / "quick"
    cfg = load_pipeline_config("quick")
    save_run_config(run, cfg)
    run_stages(run, pipeline_stages(cfg, progress=False, only=STAGE_NAMES[:3]), log=lambda s: None)
    return run


def _metrics(folder: Path) -> dict:
    out = {}
    for p in sorted(folder.glob("seed*.json")):
        out[p.stem] = {k: v for k, v in json.loads(p.read_text())["metrics"].items() if k not in WALL}
    return out


def test_shaped_stage_on_ray_equals_local_and_finishes_a_local_start(quick_run, tmp_path, capfd):
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    shutil.copytree(quick_run, local)
    shutil.copytree(quick_run, on_ray)
    assert main(["train-shaped", "--run", str(local), "--no-progress"]) == 0
    seeds = sorted(_metrics(local / "shaped"))
    assert seeds == ["seed100", "seed101"]
    # started locally: the first seed's record is there; Ray trains only the other one
    (on_ray / "shaped").mkdir()
    shutil.copy2(local / "shaped" / "seed100.json", on_ray / "shaped" / "seed100.json")
    capfd.readouterr()
    assert main(["train-shaped", "--run", str(on_ray), "--no-progress", "--executor", "ray"]) == 0
    err = capfd.readouterr().err
    assert "seed101: finished=" in err and "seed100: finished=" not in err
    assert _metrics(on_ray / "shaped") == _metrics(local / "shaped")
    assert (on_ray / "shaped" / "tb" / "seed101").is_dir()  # its TensorBoard curves, written on a Ray worker


GRID = """
name = "budget"
seeds = [100]
[axes]
"shaped.ddpg.total_env_steps" = [4000, 8000]
[set]
"controls.rewards" = ["learned"]
"controls.trainers" = ["constrained"]
"""


def test_two_point_sweep_on_ray_equals_local(quick_run, tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(GRID)
    tables = {}
    for name, extra in (("local", []), ("ray", ["--executor", "ray"])):
        run = tmp_path / name
        shutil.copytree(quick_run, run)
        assert main(["sweep", "--run", str(run), "--grid", str(grid), "--no-progress", *extra]) == 0
        rows = list(csv.DictReader((run / "sweep" / "results.csv").open()))
        tables[name] = [{k: v for k, v in r.items() if k not in WALL} for r in rows]
    assert [r["shaped.ddpg.total_env_steps"] for r in tables["local"]] == ["4000", "8000"]
    assert tables["ray"] == tables["local"]


def test_expert_search_on_ray_accepts_the_local_experts(quick_run, tmp_path):
    """The quick profile's expert search as Ray tasks: the same accepted seeds and metrics as the
    fixture's local search (attempts above the K-th passing seed are stopped through STOP files)."""
    run = tmp_path / "experts"
    assert main(["train-experts", "--profile", "quick", "--out", str(run), "--no-progress", "--executor", "ray"]) == 0
    mine, local = (json.loads((d / "experts" / "summary.json").read_text()) for d in (run, quick_run))
    keep = ("seed", "max_abs_lat_acc_g", "max_abs_lat_acc_proxy_g", "distance_m", "time_s", "env_steps")
    assert [{k: e[k] for k in keep} for e in mine["accepted"]] == [{k: e[k] for k in keep} for e in local["accepted"]]
    assert mine["reached_k"] and mine["workers"] == 2


FAULTS = 2
KILL_AFTER_S = 2.0  # a task seen running this long is past its start: the cell is training
TASK_TITLE = "ray::_call"  # a Ray worker's process title while it runs RayExecutor's task body


def _running_tasks() -> dict[int, str]:
    out = subprocess.run(["ps", "-eo", "pid=,args="], capture_output=True, text=True).stdout
    return {int(pid): args for pid, _, args in (line.strip().partition(" ") for line in out.splitlines())
            if args.strip() == TASK_TITLE}


class WorkerKiller(threading.Thread):
    """SIGKILL FAULTS distinct Ray worker processes, each once it has been running a sweep task
    (titled TASK_TITLE) for KILL_AFTER_S; every such process seen is recorded."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.kills: list[dict] = []
        self.seen: set[int] = set()
        self.error: str | None = None
        self.stop = threading.Event()

    def run(self) -> None:
        try:
            first_seen: dict[int, float] = {}
            while not self.stop.is_set() and len(self.kills) < FAULTS:
                now = time.monotonic()
                running = _running_tasks()
                self.seen.update(running)
                # since when each has run its current task (a worker back to ray::IDLE starts afresh)
                first_seen = {pid: first_seen.get(pid, now) for pid in running}
                for pid in sorted(running):
                    if now - first_seen[pid] >= KILL_AFTER_S and pid not in {k["pid"] for k in self.kills}:
                        try:
                            with open(f"/proc/{pid}/cmdline", "rb") as f:  # still that task's worker
                                if f.read().split(b"\0")[0].decode() != TASK_TITLE:
                                    continue
                        except OSError:
                            continue
                        os.kill(pid, signal.SIGKILL)
                        self.kills.append({"pid": pid, "after_s": round(now - first_seen[pid], 1)})
                        break
                self.stop.wait(0.1)
        except Exception as exc:  # noqa: BLE001 - reported by the test
            self.error = repr(exc)


def _task_attempts(address: str) -> list[dict]:
    """Every attempt of every RayExecutor task Ray's GCS has events of: task id, attempt number,
    worker pid, failed or not (Ray's own record of the retries; ray._private.state, the source
    of `ray timeline`, read from the GCS since this cluster has no dashboard)."""
    import ray
    from ray._private.state import state

    ray.init(address=address, log_to_driver=False)
    try:
        out = []
        for e in state._get_all_task_events():
            if e.task_info.name == "_call":
                out.append({"task": e.task_id.hex(), "job": e.job_id.hex(), "attempt": e.attempt_number,
                            "pid": e.state_updates.worker_pid, "failed": e.state_updates.HasField("error_info")})
        return out
    finally:
        ray.shutdown()


def _table(run: Path) -> list[dict]:
    rows = list(csv.DictReader((run / "sweep" / "results.csv").open()))
    return [{k: v for k, v in r.items() if k not in WALL} for r in rows]


def test_workers_killed_mid_sweep_are_retried_and_the_results_equal_local(cluster, quick_run, tmp_path, capsys):
    """The 2-point sweep, locally and with ``--executor ray`` while FAULTS Ray workers are
    killed, each while it runs one of the sweep's tasks (a process titled ``ray::_call``,
    RayExecutor's task body, seen running for KILL_AFTER_S). Ray retries the task on a fresh
    worker (RayExecutor's ``max_retries``; ``retry_exceptions`` stays off, so a job that raises is
    not retried), the retried cell trains again from its seed, and the sweep's results equal the
    local executor's: all columns but the wall times, which are the only difference. The figures
    (faults, the killed attempts and their retries from Ray's task events, equality, wall times)
    are printed (past pytest's capture)."""
    grid = tmp_path / "grid.toml"
    grid.write_text(GRID)
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    shutil.copytree(quick_run, local)
    shutil.copytree(quick_run, on_ray)
    t0 = time.monotonic()
    assert main(["sweep", "--run", str(local), "--grid", str(grid), "--no-progress"]) == 0
    local_s = time.monotonic() - t0
    killer = WorkerKiller()
    killer.start()
    t0 = time.monotonic()
    try:
        rc = main(["sweep", "--run", str(on_ray), "--grid", str(grid), "--no-progress", "--executor", "ray"])
    finally:
        killer.stop.set()
        killer.join(10.0)
    ray_s = time.monotonic() - t0
    assert not killer.is_alive() and killer.error is None
    assert rc == 0
    assert not _running_tasks()  # no task of the sweep is left running
    assert len(killer.kills) == FAULTS, killer.kills
    attempts = _task_attempts(cluster)
    killed = {k["pid"] for k in killer.kills}
    failed = [a for a in attempts if a["pid"] in killed]
    # each killed worker was running an attempt of a task of this sweep, recorded failed by Ray ...
    assert len(failed) == FAULTS and all(a["failed"] for a in failed), attempts
    job = {a["job"] for a in failed}
    assert len(job) == 1, attempts
    mine = [a for a in attempts if a["job"] in job]
    # ... and retried: a later attempt of the same task that did not fail, on another worker
    for a in failed:
        later = [b for b in mine if b["task"] == a["task"] and b["attempt"] > a["attempt"]]
        assert any(not b["failed"] and b["pid"] not in killed for b in later), mine
    retries = sum(a["attempt"] > 0 for a in mine)
    a, b = _table(local), _table(on_ray)
    figures = {"faults": FAULTS, "kills": killer.kills, "tasks": len({x["task"] for x in mine}),
               "attempts": len(mine), "retries": retries, "task_processes_seen": len(killer.seen),
               "results_equal_local": a == b, "rows": len(a),
               "wall_s": {"local": round(local_s, 1), "ray_with_faults": round(ray_s, 1)}}
    with capsys.disabled():  # into the step's output under pytest -q, not only on a failure
        print("\nray faults:", json.dumps(figures, sort_keys=True))
    assert retries == FAULTS
    assert [r["shaped.ddpg.total_env_steps"] for r in a] == ["4000", "8000"]
    assert b == a  # bit for bit, but for the wall times
