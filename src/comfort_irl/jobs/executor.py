"""Where independent jobs run: one interface, a local process pool (the default) or a Ray cluster.

Every place of the pipeline that runs independent, seeded jobs (expert attempts, shaped seeds,
controls cells, sweep points) hands them to an ``Executor``:

    ex.map(fn, jobs, cpus_per_job=1)          -> results in job order
    ex.stream(fn, jobs, cpus_per_job=1)       -> (index, job, result) as each finishes; ``jobs``
                                                 is read lazily, at most ``ex.slots()`` in flight

``fn`` is a module-level function of one picklable argument; each job writes its own record
under the run directory (the executor moves results, not files), so where a job ran never
changes what it wrote and a run started on one executor can be finished on the other.

- ``LocalExecutor(workers)``: one process per core (spawn); in this process when one slot.
- ``RayExecutor(address)``: Ray tasks with ``num_cpus`` declared; ``address`` is ``auto``,
  ``HOST:PORT`` or None (then ``RAY_ADDRESS``, else a Ray instance of this machine, stopped on
  ``close``). A task whose worker dies is retried ``max_retries`` times; a job that raises
  (deterministic: a retry would raise again) is not. On a cluster of several machines the run
  directory must be on a filesystem every node sees at the same path.

A job that fails ends the call with ``JobFailed`` naming every failed job, after the jobs
already running have finished and been handed on (their records are written): nothing is lost,
and the same command run again resumes with the jobs still missing.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Callable, Iterable, Iterator

from .. import numerics

__all__ = ["Executor", "LocalExecutor", "RayExecutor", "JobFailed", "ExecutorUnavailable", "make_executor",
           "EXECUTORS", "RAY_HINT", "cpu_count"]

EXECUTORS = ("local", "ray")
RAY_HINT = "--executor ray needs Ray: pip install 'comfort-irl[ray]' (or pip install 'ray[default]')"


class JobFailed(RuntimeError):
    """One or more jobs failed; ``failures`` is [(label, "Type: last line of the message")],
    ``tracebacks`` [(label, the job's full traceback text)] for ``--debug``."""

    def __init__(self, failures: list[tuple[str, str]], executor: str, tracebacks: list[tuple[str, str]] | None = None):
        self.failures, self.executor, self.tracebacks = failures, executor, list(tracebacks or [])
        lines = "; ".join(f"{label}: {err}" for label, err in failures)
        super().__init__(f"{len(failures)} job(s) failed on the {executor} executor ({lines}); the jobs that "
                         "finished are kept, run the same command again to resume with the missing ones")


class ExecutorUnavailable(ValueError):
    """The executor asked for cannot be used here (Ray not installed, no cluster at the address)."""


def _die_with_parent() -> None:
    """Pool worker initializer: ask Linux to send this worker SIGTERM when the process that started
    it dies, so a killed command (SIGTERM, SIGKILL) leaves no training process behind."""
    import ctypes
    import signal
    import sys

    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):  # no prctl in this libc: the pool's own shutdown remains
            pass
        if os.getppid() == 1:  # the parent died before the request took effect
            os._exit(1)


def _failure(exc: BaseException) -> tuple[str, str]:
    """("Type: the message's last line", the full traceback text) of a job's exception; a pool
    worker's traceback arrives as the exception's cause (concurrent.futures' _RemoteTraceback)."""
    import traceback

    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    cause = exc.__cause__
    tb = getattr(cause, "tb", None) or "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return f"{type(exc).__name__}: {lines[-1] if lines else ''}", tb


def cpu_count() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _label(job: Any) -> str:
    if hasattr(job, "tag") and hasattr(job, "stage"):  # a jobs.cells.TrainJob
        return f"{job.stage or 'job'} {job.tag}"
    if isinstance(job, dict):
        for key in ("tag", "name", "seed"):
            if key in job:
                return f"{job.get('stage', 'job')} {job[key]}"
    return repr(job)[:80]


class Executor:
    """Runs independent jobs; subclasses implement ``slots`` and ``stream``."""

    name = "abstract"

    def slots(self, cpus_per_job: int = 1) -> int:
        raise NotImplementedError

    def stream(self, fn: Callable[[Any], Any], jobs: Iterable[Any], *, cpus_per_job: int = 1,
               label: Callable[[Any], str] = _label) -> Iterator[tuple[int, Any, Any]]:
        raise NotImplementedError

    def map(self, fn: Callable[[Any], Any], jobs: Iterable[Any], *, cpus_per_job: int = 1,
            label: Callable[[Any], str] = _label, on_result: Callable[[Any, Any], None] | None = None) -> list[Any]:
        """``[fn(job) for job in jobs]``, run on this executor; ``on_result(job, result)`` is called
        as each finishes (in finishing order)."""
        jobs = list(jobs)
        out: list[Any] = [None] * len(jobs)
        for i, job, res in self.stream(fn, jobs, cpus_per_job=cpus_per_job, label=label):
            out[i] = res
            if on_result is not None:
                on_result(job, res)
        return out

    def close(self) -> None:
        pass

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def describe(self) -> dict[str, Any]:
        return {"executor": self.name, "slots": self.slots()}


class LocalExecutor(Executor):
    """A pool of ``workers`` processes on this machine (0: one per core); in-process for one."""

    name = "local"

    def __init__(self, workers: int = 0, start_method: str = "spawn"):
        if workers < 0:
            raise ValueError(f"LocalExecutor.workers = {workers}: expected >= 0 (0: one per core)")
        self.workers, self.start_method = int(workers), start_method

    def slots(self, cpus_per_job: int = 1) -> int:
        return self.workers or max(1, cpu_count() // max(1, cpus_per_job))

    def stream(self, fn, jobs, *, cpus_per_job=1, label=_label):
        n = self.slots(cpus_per_job)
        if isinstance(jobs, (list, tuple)) and len(jobs) <= 1:
            n = 1
        if n == 1:
            for i, job in enumerate(jobs):
                try:
                    res = fn(job)
                except Exception as exc:
                    text, tb = _failure(exc)
                    raise JobFailed([(label(job), text)], self.name, [(label(job), tb)]) from exc
                yield i, job, res
            return
        pool = ProcessPoolExecutor(n, mp_context=mp.get_context(self.start_method), initializer=_die_with_parent)

        def outcome(f):
            exc = f.exception()
            return (False, _failure(exc)) if exc is not None else (True, f.result())

        try:
            yield from _bounded(jobs, n, lambda job: pool.submit(fn, job),
                                lambda hs: wait(hs, return_when=FIRST_COMPLETED)[0], outcome, label, {}, self.name)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _bounded(jobs: Iterable[Any], n: int, submit: Callable[[Any], Any], wait_any: Callable[[list], Iterable[Any]],
             outcome: Callable[[Any], tuple[bool, Any]], label: Callable[[Any], str], running: dict[Any, tuple[int, Any]],
             executor: str) -> Iterator[tuple[int, Any, Any]]:
    """Both executors' scheduling: at most ``n`` jobs in flight (``submit(job) -> handle``, kept in
    ``running`` so the caller can cancel what is left), (index, job, result) yielded as
    ``wait_any`` hands back finished handles; once a job fails (``outcome`` -> (False, (text,
    traceback))) no more are submitted, the running ones finish and are yielded, then
    ``JobFailed`` names every failure."""
    it = iter(enumerate(jobs))
    failures: list[tuple[str, str]] = []
    tracebacks: list[tuple[str, str]] = []
    while True:
        while not failures and len(running) < n:
            nxt = next(it, None)
            if nxt is None:
                break
            running[submit(nxt[1])] = nxt
        if not running:
            break
        for handle in wait_any(list(running)):
            i, job = running.pop(handle)
            ok, value = outcome(handle)
            if ok:
                yield i, job, value
            else:
                failures.append((label(job), value[0]))
                tracebacks.append((label(job), value[1]))
    if failures:
        raise JobFailed(failures, executor, tracebacks)


def _call(fn: Callable[[Any], Any], job: Any) -> Any:
    """A Ray task's body: ``fn`` travels by reference, so any importable callable will do."""
    return fn(job)


class RayExecutor(Executor):
    """Ray tasks on the cluster at ``address`` (``auto``, ``HOST:PORT``; None: ``RAY_ADDRESS`` or
    a Ray instance started here for this executor's life)."""

    name = "ray"

    def __init__(self, address: str | None = None, max_retries: int = 3):
        try:
            import ray
        except ImportError:
            raise ExecutorUnavailable(RAY_HINT) from None
        if max_retries < 0:
            raise ValueError(f"RayExecutor.max_retries = {max_retries}: expected >= 0")
        self.ray, self.max_retries = ray, int(max_retries)
        self.address = address or os.environ.get("RAY_ADDRESS") or None
        if not ray.is_initialized():
            try:
                ray.init(address=self.address, include_dashboard=False, logging_level="WARNING",
                         log_to_driver=False, configure_logging=True)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise ExecutorUnavailable(f"--ray-address {self.address}: cannot connect to a Ray cluster "
                                          f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); start one "
                                          "with `ray start --head` or leave out --ray-address to start one here") from None

    def slots(self, cpus_per_job: int = 1) -> int:
        cpus = float(self.ray.cluster_resources().get("CPU", 1.0))
        return max(1, int(cpus // max(1, cpus_per_job)))

    def stream(self, fn, jobs, *, cpus_per_job=1, label=_label):
        ray = self.ray
        # the driver's numerics mode and pins: a worker on another node must load its libraries as this process did
        remote = ray.remote(_call).options(num_cpus=cpus_per_job, max_retries=self.max_retries, retry_exceptions=False,
                                           runtime_env={"env_vars": numerics.environment()})
        running: dict[Any, tuple[int, Any]] = {}

        def outcome(ref):
            try:
                return True, ray.get(ref)
            except ray.exceptions.RayError as exc:
                cause = getattr(exc, "cause", None) or exc
                text = str(cause).strip().splitlines()
                return False, ((f"{type(cause).__name__}: {text[-1] if text else ''}"
                                + (f" (after {self.max_retries} retries)" if not isinstance(exc, ray.exceptions.RayTaskError) else "")),
                               str(exc))  # a RayTaskError's text is the worker's traceback

        try:
            yield from _bounded(jobs, self.slots(cpus_per_job), lambda job: remote.remote(fn, job),
                                lambda hs: ray.wait(hs, num_returns=1)[0], outcome, label, running, self.name)
        finally:
            for ref in running:  # only on an error or an interrupt: nothing of this call keeps running
                ray.cancel(ref, force=True)

    def close(self) -> None:
        """Disconnect; a Ray instance this executor started (no address) stops with it."""
        if self.ray.is_initialized():
            self.ray.shutdown()

    def describe(self) -> dict[str, Any]:
        return {"executor": self.name, "address": self.address, "slots": self.slots(),
                "max_retries": self.max_retries}


def make_executor(kind: str | None, *, address: str | None = None, workers: int = 0, max_retries: int = 3) -> Executor:
    """``local`` (or None) → ``LocalExecutor(workers)``; ``ray`` → ``RayExecutor(address)``."""
    if kind in (None, "local"):
        if address:
            raise ValueError(f"--ray-address {address}: only with --executor ray")
        return LocalExecutor(workers)
    if kind == "ray":
        return RayExecutor(address, max_retries=max_retries)
    raise ValueError(f"--executor {kind!r}: expected one of {list(EXECUTORS)}")
