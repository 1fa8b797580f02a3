"""One typed train-and-judge cell (``TrainJob``) and the one runner of lists of them (``run_jobs``).

A cell is DDPG trained on one reward with one seed, stopped and selected without a comfort
measure, then judged by the comfort test (``pipeline.shaped.train_cell``). The shaped stage,
the controls, transfer, the sweep, the robustness grid and the peers' DDPG cells all describe
their work as ``TrainJob`` lists and hand them to ``run_jobs``. A job's ``key`` is computed from
its fields (every field not marked ``key=False``), so a setting added to the job is in the key
without anyone remembering to add it; a finished cell whose record has the same key is kept
(resume after a kill) or copied from another folder (``reuse``) instead of trained again.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from .. import numerics
from ..agents.ddpg import DDPGConfig
from ..config import config_hash, to_dict
from ..io import read_json, write_json
from ..layout import RunLayout
from ..progress import Progress, duration as _duration
from ..sim.env import EnvConfig

__all__ = ["TrainJob", "run_jobs", "cell_workers", "worker_count", "CellProgress"]


def _not_key(default: Any = None, why: str = "") -> Any:
    """A field that does not change what the cell computes (``why`` says why), so not in ``key``."""
    return dataclasses.field(default=default, metadata={"key": False, "why": why})


# the key's older names for fields (records written before TrainJob keep their keys)
_KEY_NAMES = {"model_digest": "model"}


@dataclasses.dataclass(frozen=True, kw_only=True)
class TrainJob:
    """One (reward, trainer, state, seed) cell: what it trains on, how it stops, how it is judged,
    where it writes. ``TrainJob(...).key`` is what its result depends on."""

    reward: str  # a pipeline.rewards condition name, or a name for ``reward_model``'s reward
    scale: float  # the reward's normalisation factor
    ddpg: DDPGConfig  # the trainer's settings (trainer_config of shaped.ddpg)
    env: EnvConfig
    seed: int
    patience: int  # shaped.stop_patience: the oracle-free stop
    threshold_g: float  # the comfort test's threshold and measure ([comfort])
    measure: str
    model_digest: str | None  # digest of the reward model file the reward reads (None: no file)
    out: str = _not_key("", "where the record goes; a cell copied elsewhere keeps its key")
    tag: str = _not_key("", "the record's name in ``out``")
    run: str = _not_key("", "where the reward model is read: its bytes are model_digest")
    trainer: str = _not_key("plain", "a name for ``ddpg``, whose settings are in the key")
    stage: str = _not_key("", "the log lines' prefix")
    reuse_tag: str | None = _not_key(None, "another tag the same cell may be recorded under (a shaped seed)")
    figure_title: str | None = _not_key(None, "a Fig. 7 plot of the judged run, when titled")
    progress: bool = _not_key(False, "a progress bar while training")
    reward_model: str | None = _not_key(None, "an external reward model stem (a peer's): its bytes are model_digest")
    labels: tuple[tuple[str, Any], ...] = _not_key((), "what the experiment groups cells by (course, bound, stop)")

    def __post_init__(self) -> None:
        object.__setattr__(self, "scale", float(self.scale))
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "patience", int(self.patience))
        if not self.tag or not self.out:
            raise ValueError(f"TrainJob: a cell needs an output folder and a tag, got out={self.out!r}, tag={self.tag!r}")

    @property
    def key(self) -> str:
        """A digest of every field in the key and of the process's numerics mode (a cell trained on
        other code paths is not reused): equal keys give equal results."""
        data = {_KEY_NAMES.get(f.name, f.name): _plain(getattr(self, f.name))
                for f in dataclasses.fields(self) if f.metadata.get("key", True)}
        return config_hash({**data, "numerics": numerics.apply()})

    def label(self, name: str) -> Any:
        """The value of one of ``labels`` (KeyError naming it when absent)."""
        found = dict(self.labels)
        if name not in found:
            raise KeyError(f"{self.tag}: no label {name!r} (has {sorted(found)})")
        return found[name]

    @property
    def record(self) -> Path:
        return RunLayout.cell(Path(self.out), self.tag)

    def __str__(self) -> str:  # the executor's name for a job in its failures
        return f"{self.stage or 'cell'} {self.tag}"


def _plain(value: Any) -> Any:
    return to_dict(value) if dataclasses.is_dataclass(value) else value


def worker_count(requested: int, jobs: int) -> int:
    """``requested`` processes (0: one per core), never more than there are jobs."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(jobs, requested or cores))


def cell_workers(workers: int, env_config: EnvConfig) -> int:
    """The cells' process count: ``workers``, except 1 on an scr:// simulator (the server's
    ports hold one training run's cars at a time)."""
    return 1 if env_config.simulator != "builtin" else workers


def _print(line: str) -> None:
    print(line, file=sys.stderr, flush=True)  # progress lines; stdout stays for results (JSON)


def _record(path: Path, key: str) -> dict[str, Any] | None:
    """A finished cell's record at ``path`` if it was written with ``key``."""
    if not path.exists():
        return None
    rec = read_json(path)
    return rec if rec.get("cell_key") == key else None


def _with_measures(rec: dict[str, Any], job: TrainJob) -> bool:
    """Add the comfort measures to a cell record written before they existed, from the trajectory
    it stores (a_y physical and proxy, applied steering); True if the record changed."""
    from ..rollout import measures_from_arrays

    if "measures" in rec["metrics"] or "trajectory" not in rec:
        return False
    tr = rec["trajectory"]
    rec["metrics"]["measures"] = measures_from_arrays(tr["lat_acc_g"], tr["lat_acc_proxy_g"], tr["steer"],
                                                      float(job.env.control_dt), float(job.threshold_g))
    return True


def _cell_line(job: TrainJob, m: dict[str, Any]) -> str:
    return (f"[{job.stage}] {job.tag}: finished={m['success']} max|a_y|={m['max_lat_acc_g']:.3f} g "
            f"(proxy {m['max_lat_acc_proxy_g']:.4f} g) after {m['selected_env_steps']} env steps, {m['train_wall_s']:.0f} s")


class CellProgress:
    """Cells done of the total, with the time left estimated from this call's pace (cells finished
    per second so far, parallel slots included): a bar on a terminal, and the same count and
    estimate at the end of each cell's log line (one line per cell, for logs and ``--no-progress``;
    never a carriage return there, see ``comfort_irl.progress``)."""

    def __init__(self, total: int, done: int, stage: str, bar: bool, clock: Callable[[], float] = time.monotonic):
        self.total, self.done, self.start_done, self.clock = total, done, done, clock
        self.t0 = clock()
        self.bar = Progress(total, stage or "cells", "cell", initial=done, bar=True) if bar else None

    def left_s(self) -> float | None:
        """Estimated seconds until every cell is done (None before the first finishes here)."""
        ran = self.done - self.start_done
        return None if ran <= 0 else (self.clock() - self.t0) / ran * (self.total - self.done)

    def finished(self, line: str, log: Callable[[str], None]) -> None:
        self.done += 1
        left = self.left_s()
        tail = f" [{self.done}/{self.total} cells" + ("" if left is None or self.done == self.total
                                                      else f", about {_duration(left)} left") + "]"
        if self.bar is not None:
            self.bar.write(line + tail)
            self.bar.update(1)
        else:
            log(line + tail)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_jobs(jobs: Sequence[TrainJob], run_one: Callable[[TrainJob], dict[str, Any]], workers: int = 0, *,
             log: Callable[[str], None] = _print, reuse: Iterable[Path] = (), executor: Any = None,
             progress: bool = False) -> dict[str, dict[str, Any]]:
    """Run every job whose record ``OUT/TAG.json`` is missing or has another key with ``run_one``
    (a module-level function that trains, judges and writes the record; a finished cell is kept:
    resume after a kill); a cell found under one of the ``reuse`` folders (as ``reuse_tag`` or as
    its own tag) with the same key is copied instead of trained. The cells run on ``executor``
    (an ``executor.Executor``; None: a local pool of ``workers`` processes). Each finished cell logs a
    line with the cells done of the total and the time left (``CellProgress``; with ``progress`` on a
    terminal, a bar too). Returns {tag: metrics}."""
    from .executor import LocalExecutor

    reuse = [Path(f) for f in reuse]
    done: dict[str, dict[str, Any]] = {}
    todo = []
    for job in jobs:
        key = job.key
        own = _record(job.record, key)
        names = dict.fromkeys(n for n in (job.reuse_tag, job.tag) if n)  # e.g. a shaped seed, then the cell itself
        found = own or next((rec for f in reuse for n in names if (rec := _record(RunLayout.cell(f, n), key))), None)
        if found is None:
            todo.append(job)
            continue
        backfilled = _with_measures(found, job)
        if own is None or backfilled:
            write_json(job.record, found)  # a reused cell is copied into this stage's folder
        done[job.tag] = found["metrics"]
    if todo:
        ex = executor if executor is not None else LocalExecutor(worker_count(workers, len(todo)))
        if ex.slots() > 1:
            todo = [dataclasses.replace(job, progress=False) for job in todo]

        counter = CellProgress(len(jobs), len(done), todo[0].stage, bar=progress and sys.stderr.isatty())

        def finished(job: TrainJob, metrics: dict[str, Any]) -> None:
            done[job.tag] = metrics
            counter.finished(_cell_line(job, metrics), log)

        try:
            ex.map(run_one, todo, cpus_per_job=max(1, int(todo[0].ddpg.torch_threads)), on_result=finished)
        finally:
            counter.close()
    return done
