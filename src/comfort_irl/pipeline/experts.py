"""Stage 1 of the paper: train DDPG seeds until K models pass the comfort test.

``train_experts(out_dir, config)`` tries seeds ``first_seed, first_seed + 1, ...`` (at most
``max_attempts``), several at once in a pool of worker processes (spawn; each runs attempts one
after the other, so start-up is paid once per worker), each attempt a ``train_ddpg`` run on
the hand-written reward that stops at its first passing evaluation (a noise-free course run:
end reached, max |a_y| < threshold). The accepted experts are the first K passing seeds *in seed
order*, so the result does not depend on the number of workers or on which process finished
first; an attempt still running on a seed above the K-th passing one is stopped.

Layout under ``out_dir``::

    experts/expert_00.safetensors + .json   accepted models (config, seed, reward, normaliser,
                                            metrics: max |a_y| both measures, distance, time)
    experts/attempts.json                   every attempt: seed, status, reason, metrics
    experts/summary.json                    the summary returned by train_experts
    attempts/seed_0007/checkpoint.*         the attempt's last checkpoint (resume point)
    attempts/seed_0007/curves.csv           its learning curves (episodes and evaluations)
    attempts/seed_0007/result.json          written when the attempt finished
    attempts/seed_0007/policy.*             its final policy

Crash safety: running ``train_experts`` again on the same ``out_dir`` with the same config
keeps every finished attempt (and so every accepted model), resumes unfinished ones from their
checkpoints, and goes on. A different config in an existing ``out_dir`` is an error.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import queue
import shutil
import time
from pathlib import Path
from typing import Any, Callable, Literal

from tqdm.auto import tqdm

from ..agents.ddpg import DDPGConfig, train_ddpg
from ..agents.policy import Policy
from ..config import ConfigError, config_hash, field, from_dict, to_dict
from ..io import ArtifactError, read_json, write_json
from ..sim.env import EnvConfig

__all__ = [
    "ExpertSearchConfig",
    "train_experts",
    "run_attempt",
]

RESULT_FORMAT = "comfort_irl.expert_attempt/1"


def _default_ddpg() -> DDPGConfig:
    return DDPGConfig()


def _default_env() -> EnvConfig:
    return EnvConfig()


@dataclasses.dataclass(frozen=True)
class ExpertSearchConfig:
    """The expert search of paper §IV-B: K comfortable DDPG drivers on the Z course."""

    k: int = field(10, "number of experts to find (paper: 10)")
    max_attempts: int = field(40, "cap on seeds tried; the search stops there and says so")
    first_seed: int = field(0, "seed of the first attempt; attempts use consecutive seeds")
    threshold_g: float = field(0.3, "comfort threshold [g]; in a pipeline derived from comfort.threshold_g")
    measure: Literal["physical", "proxy"] = field(
        "physical", "physical a_y or the Δ speedY/Δt proxy; in a pipeline derived from comfort.measure")
    eval_seed: int = field(0, "env seed of the deterministic comfort run")
    workers: int = field(0, "parallel attempt processes (0: one per CPU core; 1 on an scr:// simulator)")
    start_method: Literal["spawn", "forkserver"] = field("spawn", "multiprocessing start method")
    ddpg: DDPGConfig = field(factory=_default_ddpg, help="DDPG hyperparameters of every attempt")
    env: EnvConfig = field(factory=_default_env, help="the driving task (reward 'kai' by default)")

    def __post_init__(self) -> None:
        if self.k < 1:
            raise ConfigError(f"ExpertSearchConfig.k = {self.k}: expected >= 1")
        if self.max_attempts < self.k:
            raise ConfigError(f"ExpertSearchConfig.max_attempts = {self.max_attempts}: expected >= k = {self.k}")
        if not self.threshold_g > 0:
            raise ConfigError(f"ExpertSearchConfig.threshold_g = {self.threshold_g}: expected > 0")
        if self.workers < 0:
            raise ConfigError(f"ExpertSearchConfig.workers = {self.workers}: expected >= 0 (0: one per core)")
        if self.workers > 1 and self.env.simulator != "builtin":
            raise ConfigError(f"ExpertSearchConfig.workers = {self.workers}: an SCR simulator ({self.env.simulator}) "
                              "serves one attempt at a time; use 0 or 1")
        if self.first_seed < 0:
            raise ConfigError(f"ExpertSearchConfig.first_seed = {self.first_seed}: expected >= 0")

    @property
    def num_workers(self) -> int:
        if self.env.simulator != "builtin":  # the server's ports hold one attempt's cars at a time
            return 1
        if self.workers:
            return self.workers
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        return max(1, min(cores, self.max_attempts))



# ---------------------------------------------------------------------------- one attempt


def _attempt_dir(out_dir: Path, seed: int) -> Path:
    return out_dir / "attempts" / f"seed_{seed:04d}"


def run_attempt(out_dir: str | Path, config: ExpertSearchConfig, seed: int,
                progress_queue: Any = None, progress: bool = False, stop_event: Any = None) -> dict[str, Any]:
    """Train one DDPG seed to its first passing evaluation or its budget; write result.json.

    Resumes from the attempt's checkpoint if there is one. Returns the attempt record (seed,
    status "passed" | "failed", reason, metrics of the last evaluation, training counters).
    If ``stop_event`` (a multiprocessing Event) is set, training stops at the next episode end
    and the attempt returns status "cancelled" without writing a result (its checkpoint stays).
    """
    from ..rollout import comfort_test, rollout_course

    adir = _attempt_dir(Path(out_dir), seed)
    adir.mkdir(parents=True, exist_ok=True)
    result_path = adir / "result.json"
    if result_path.exists():
        return read_json(result_path)

    from ..agents.ddpg import evaluation_env_config

    eval_env = evaluation_env_config(config.env, config.ddpg.num_envs)  # scr://: not a training car's port

    def evaluator(policy: Policy) -> dict[str, Any]:
        traj = rollout_course(policy, eval_env, num_cars=1, seed=config.eval_seed)[0]
        return comfort_test(traj, threshold_g=config.threshold_g, measure=config.measure).to_dict()

    def callback(event: dict[str, Any]) -> bool:
        if stop_event is not None and stop_event.is_set():
            return True
        if progress_queue is not None and event["event"] in ("episode", "eval"):
            keep = ("event", "env_steps", "episode_return", "success", "max_abs_lat_acc_g", "passed")
            try:
                progress_queue.put_nowait({"seed": seed, **{k: event[k] for k in keep if k in event}})
            except Exception:  # a full or closed queue only costs a progress update
                pass
        return False

    policy, history = train_ddpg(
        config.env, config.ddpg, seed=seed, checkpoint=adir / "checkpoint", evaluator=evaluator,
        callback=callback, curves=adir / "curves.csv", progress=progress,
    )
    if stop_event is not None and stop_event.is_set() and history.summary["stop_reason"] == "callback":
        return {"seed": seed, "status": "cancelled"}
    last = history.last_eval
    if last is None:  # no evaluation happened within the budget: evaluate the final policy once
        last = evaluator(policy)
        history.evals.append({"env_steps": history.summary["env_steps"], "updates": history.summary["updates"],
                              "wall_s": history.summary["wall_s"], **last})
        history.to_csv(adir / "curves.csv")
    metrics = {k: last.get(k) for k in ("passed", "success", "max_abs_lat_acc_g", "max_abs_lat_acc_proxy_g",
                                        "distance_m", "time_s", "num_steps", "threshold_g", "measure", "reason",
                                        "measures")}
    policy.meta["metrics"] = metrics
    policy.meta["search"] = {"threshold_g": config.threshold_g, "measure": config.measure, "eval_seed": config.eval_seed}
    policy.meta["env_config"] = to_dict(config.env)
    policy.save(adir / "policy")
    passes = [e for e in history.evals if e.get("passed")]
    record = {
        "format": RESULT_FORMAT,
        "seed": seed,
        "status": "passed" if metrics["passed"] else "failed",
        "reason": metrics["reason"],
        "metrics": metrics,
        "training": dict(history.summary),
        "evaluations": len(history.evals),
        "first_pass_wall_s": passes[0]["wall_s"] if passes else None,
        "first_pass_env_steps": passes[0]["env_steps"] if passes else None,
        "reward": policy.meta.get("reward"),
    }
    write_json(result_path, record)
    for suffix in (".safetensors", ".json"):  # the result is final: the resume point is no longer needed
        (adir / "checkpoint").with_suffix(suffix).unlink(missing_ok=True)
    return record


def _attempt_worker(out_dir: str, config_data: dict[str, Any], tasks: Any, messages: Any, stop_event: Any) -> None:
    """A worker process of the search: runs the attempts whose seeds arrive on ``tasks`` one after
    the other (None: exit), each announced on ``messages`` when its result is written. One process
    serves several attempts, so torch's and Numba's start-up (about 2 s) is paid once per worker,
    not once per attempt; an attempt depends only on its seed (``train_ddpg`` seeds everything
    it draws from), so which process runs it changes nothing."""
    import torch

    torch.set_num_threads(1)
    config = from_dict(ExpertSearchConfig, config_data, source="expert search (worker)")
    while (seed := tasks.get()) is not None:
        rec = run_attempt(out_dir, config, seed, messages, stop_event=stop_event)
        messages.put({"seed": seed, "event": "attempt_done", "status": rec["status"]})  # blocking: never dropped


class _Worker:
    """One worker process with its own task queue and stop event; ``seed`` is its running attempt."""

    def __init__(self, ctx: Any, out_dir: Path, cfg_data: dict[str, Any], messages: Any, index: int):
        self.tasks, self.stop_event, self.seed = ctx.SimpleQueue(), ctx.Event(), None
        self.proc = ctx.Process(target=_attempt_worker, args=(str(out_dir), cfg_data, self.tasks, messages, self.stop_event),
                                name=f"expert-worker-{index}", daemon=True)
        self.proc.start()

    def run(self, seed: int) -> None:
        self.seed = seed
        self.tasks.put(seed)

    def close(self, cancel: bool, grace_s: float = 30.0) -> None:
        """Exit after the running attempt, stopping it at its next episode end first if ``cancel``;
        terminated only if it does not exit within ``grace_s``."""
        if cancel:
            self.stop_event.set()
        self.tasks.put(None)
        self.proc.join(grace_s)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join()


# ---------------------------------------------------------------------------- the search


def _check_out_dir(out_dir: Path, config: ExpertSearchConfig) -> None:
    """Refuse to mix two configurations in one out_dir (the K/cap/worker settings may change)."""
    stamp = out_dir / "experts" / "search_config.json"
    learn = {k: v for k, v in to_dict(config).items() if k not in ("k", "max_attempts", "workers", "start_method")}
    if stamp.exists():
        saved = read_json(stamp)
        if saved.get("hash") != config_hash(learn):
            old = saved.get("config", {})
            diffs = sorted(k for k in set(old) | set(learn) if old.get(k) != learn.get(k))
            raise ConfigError(f"{stamp}: {out_dir} holds an expert search with another configuration "
                              f"(differs in {diffs}); use a new --out or the same settings")
    else:
        write_json(stamp, {"hash": config_hash(learn), "config": learn})


def _expert_stem(out_dir: Path, index: int) -> Path:
    return out_dir / "experts" / f"expert_{index:02d}"


def _settle(out_dir: Path, config: ExpertSearchConfig, results: dict[int, dict[str, Any]]) -> list[dict[str, Any]]:
    """Experts = passing seeds in seed order over the finished prefix of seeds; copy new ones."""
    experts = []
    seed = config.first_seed
    while seed in results and len(experts) < config.k:
        rec = results[seed]
        if rec["status"] == "passed":
            idx = len(experts)
            stem = _expert_stem(out_dir, idx)
            src = _attempt_dir(out_dir, seed) / "policy"
            if not stem.with_suffix(".json").exists() or read_json(stem.with_suffix(".json")).get("seed") != seed:
                policy = Policy.load(src)
                policy.save(stem, extra_meta={"expert_index": idx, "accepted": True, "id": stem.name})
            m = rec["metrics"]
            experts.append({"index": idx, "id": stem.name, "seed": seed, "path": str(stem),
                            "max_abs_lat_acc_g": m["max_abs_lat_acc_g"], "max_abs_lat_acc_proxy_g": m["max_abs_lat_acc_proxy_g"],
                            "max_lat_acc_g": m["max_abs_lat_acc_g"], "max_lat_acc_proxy_g": m["max_abs_lat_acc_proxy_g"],
                            "distance_m": m["distance_m"],
                            "time_s": m["time_s"], "train_wall_s": rec["training"]["wall_s"],
                            "env_steps": rec["training"]["env_steps"],
                            # comfort measures of the accepting run (rollout/measures.py); None in attempts
                            # written before they existed
                            "measures": m.get("measures")})
        seed += 1
    return experts


def _done(config: ExpertSearchConfig, results: dict[int, dict[str, Any]]) -> tuple[bool, int | None]:
    """(no more seeds need starting, the K-th passing seed if K passed over a settled prefix)."""
    passing = sorted(s for s, r in results.items() if r["status"] == "passed")
    if len(passing) >= config.k:
        kth = passing[config.k - 1]
        if all(s in results for s in range(config.first_seed, kth)):
            return True, kth
    return False, None


def train_experts(out_dir: str | Path, config: ExpertSearchConfig, *, progress: bool = True) -> dict[str, Any]:
    """Run the expert search into ``out_dir``; returns (and writes experts/summary.json) a summary.

    Summary keys: reached_k / cap_hit, message (says whether K was reached or the attempt cap
    was hit), k (= k_target), count (experts accepted), attempts, failed, cancelled, accepted and
    experts (the same list: index, id "expert_XX", seed, path, max |a_y| both measures [g],
    distance [m], time [s], training wall time), wall_s, first_expert_train_s, reward.
    """
    out_dir = Path(out_dir)
    (out_dir / "experts").mkdir(parents=True, exist_ok=True)
    _check_out_dir(out_dir, config)
    t0 = time.perf_counter()
    seeds = list(range(config.first_seed, config.first_seed + config.max_attempts))
    results: dict[int, dict[str, Any]] = {}
    for s in seeds:  # finished attempts from an earlier (possibly killed) run
        rp = _attempt_dir(out_dir, s) / "result.json"
        if rp.exists():
            try:
                results[s] = read_json(rp)
            except ArtifactError:
                rp.unlink()  # a half-written result cannot exist (atomic), but a damaged one is retried
    cfg_data = to_dict(config)
    workers = config.num_workers
    ctx = mp.get_context(config.start_method)
    messages = ctx.Queue(maxsize=10_000) if workers > 1 else None  # progress and finished attempts
    pool: list[_Worker] = []
    cancelled: set[int] = set()
    bar = tqdm(total=config.k, disable=not progress, desc="experts", unit="expert", dynamic_ncols=True)
    live: dict[int, dict[str, Any]] = {}

    def running() -> list[int]:
        return sorted(w.seed for w in pool if w.seed is not None)

    def write_attempts() -> list[dict[str, Any]]:
        experts = _settle(out_dir, config, results)
        rows = [dict(results[s]) for s in sorted(results)]
        for r in rows:
            r.pop("format", None)
        running_rows = [{"seed": s, "status": "running"} for s in running()]
        write_json(out_dir / "experts" / "attempts.json", {"attempts": rows + running_rows,
                                                              "experts": [e["seed"] for e in experts]})
        bar.n = len(experts)
        bar.set_postfix(tried=len(results), running=len(running_rows), refresh=True)
        return experts

    def show(msg: dict[str, Any]) -> None:
        live[msg["seed"]] = msg
        if msg.get("event") == "episode":
            bar.set_postfix(seed=msg["seed"], ret=f"{msg.get('episode_return', 0):.0f}",
                            ok=int(bool(msg.get("success"))), ay=f"{msg.get('max_abs_lat_acc_g', 0):.2f}g",
                            done=len(results), refresh=False)
            bar.refresh()

    def collect(seed: int) -> None:
        rp = _attempt_dir(out_dir, seed) / "result.json"
        results[seed] = read_json(rp)
        write_attempts()

    try:
        write_attempts()
        todo = [s for s in seeds if s not in results]
        if workers > 1:
            pool = [_Worker(ctx, out_dir, cfg_data, messages, i) for i in range(min(workers, len(todo)))]
        while True:
            finished, kth = _done(config, results)
            if finished:  # attempts above the K-th passing seed cannot change the expert set
                for w in pool:
                    if w.seed is not None and w.seed > kth:
                        cancelled.add(w.seed)
                        w.close(cancel=True)
                        w.seed = None
            if (finished or not todo) and not running():
                break
            if workers == 1:
                s = todo.pop(0)
                results[s] = run_attempt(out_dir, config, s, None, progress)
                write_attempts()
                continue
            for w in pool:
                if not finished and todo and w.seed is None and w.proc.is_alive():
                    w.run(todo.pop(0))
            try:  # progress until an attempt finishes, or 0.5 s, then look at the workers
                msg = messages.get(timeout=0.5)
                while True:
                    if msg.get("event") == "attempt_done" and msg["seed"] not in cancelled:
                        for w in pool:
                            if w.seed == msg["seed"]:
                                w.seed = None
                        collect(msg["seed"])
                    elif msg.get("event") != "attempt_done":
                        show(msg)
                    msg = messages.get_nowait()
            except queue.Empty:
                pass
            for w in pool:
                if w.seed is not None and not w.proc.is_alive():
                    rp = _attempt_dir(out_dir, w.seed) / "result.json"
                    raise RuntimeError(f"expert attempt seed {w.seed} died (exit code {w.proc.exitcode}) without "
                                       f"writing {rp}; its checkpoint is kept, re-run to resume")
            if todo and not running() and not any(w.proc.is_alive() for w in pool) and not _done(config, results)[0]:
                raise RuntimeError(f"every expert worker process exited (exit codes {[w.proc.exitcode for w in pool]}) "
                                   f"with seeds {todo} still to try; re-run to resume")
    finally:
        for w in pool:
            if w.proc.is_alive():
                w.close(cancel=w.seed is not None, grace_s=10.0)
        if messages is not None:
            messages.close()
            messages.join_thread()
        bar.close()

    experts = write_attempts()
    reached = len(experts) >= config.k
    tried = len(results)
    if reached:
        message = f"found K = {config.k} experts in {tried} attempts (seeds {config.first_seed}..{config.first_seed + tried - 1})"
    else:
        message = (f"attempt cap hit: {len(experts)} of K = {config.k} experts after {tried} attempts "
                   f"(max_attempts = {config.max_attempts})")
    firsts = [results[e["seed"]]["first_pass_wall_s"] for e in experts if results[e["seed"]].get("first_pass_wall_s")]
    summary = {
        "reached_k": reached,
        "cap_hit": not reached,
        "message": message,
        "k": config.k,
        "k_target": config.k,
        "count": len(experts),
        "accepted": experts,
        "attempts": tried,
        "failed": sorted(s for s, r in results.items() if r["status"] != "passed"),
        "cancelled": sorted(cancelled),
        "experts": experts,
        "threshold_g": config.threshold_g,
        "measure": config.measure,
        "reward": to_dict(config.env).get("reward"),
        "wall_s": time.perf_counter() - t0,
        "first_expert_train_s": min(firsts) if firsts else None,
        "workers": workers,
    }
    write_json(out_dir / "experts" / "summary.json", summary)
    return summary
