"""Stage 1 of the paper: train DDPG seeds until K models pass the comfort test.

``train_experts(out_dir, config, comfort=...)`` tries seeds ``first_seed, first_seed + 1, ...`` (at most
``max_attempts``), several at once on an executor (``executor.py``: by default a pool of spawned
worker processes, each running attempts one after the other, so start-up is paid once per
worker; or Ray tasks), each attempt a ``train_ddpg`` run on the hand-written reward that stops at its first passing evaluation.
An evaluation passes (``evaluate_expert``) when a noise-free course run reaches the end with max |a_y|
< ``comfort``'s threshold and, with ``noisy_runs`` = M > 0 (the default), M course runs with the
expert trajectories' steering noise (``ExpertNoise``: the generate stage's ``expert_noise``, law and
process) do so too: the paper's premise is that the *noisy* expert trajectories are comfortable, so
a policy that is comfortable only without noise is no expert. ``noisy_runs`` = 0 is the search
before this: the noise-free run alone, with the same keys, records and bits. The accepted experts are the first K passing seeds *in seed
order*, so the result does not depend on the number of workers or on which process finished
first; an attempt still running on a seed above the K-th passing one is stopped.

Layout under ``out_dir``::

    experts/expert_00.safetensors + .json   accepted models (config, seed, reward, normaliser,
                                            metrics: max |a_y| both measures, distance, time)
    experts/attempts.json                   every attempt: seed, status, reason, metrics (with
                                            noisy_runs > 0, "noisy": each noisy run's max |a_y|
                                            and whether it passed)
    experts/summary.json                    the summary returned by train_experts (attempts,
                                            wall time, the noisy acceptance)
    attempts/seed_0007/checkpoint.*         the attempt's last checkpoint (resume point)
    attempts/seed_0007/curves.csv           its learning curves (episodes and evaluations)
    attempts/seed_0007/result.json          written when the attempt finished
    attempts/seed_0007/policy.*             its final policy

Crash safety: running ``train_experts`` again on the same ``out_dir`` with the same config
keeps every finished attempt (and so every accepted model), resumes unfinished ones from their
checkpoints, and goes on. A different config (or comfort criterion) in an existing ``out_dir``
is an error.
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Any, Literal

from ..agents.ddpg import DDPGConfig, TrainingEvent, train_ddpg
from ..agents.policy import Policy
from ..config import ConfigError, config_hash, field, from_dict, to_dict
from ..data.generate import GenerateConfig
from ..progress import Progress
from .. import numerics
from ..io import ArtifactError, read_json, write_json
from ..rollout.comfort import ComfortConfig, ComfortCopies
from ..sim.env import EnvConfig
from ..jobs.executor import LocalExecutor

__all__ = [
    "ExpertSearchConfig",
    "ExpertNoise",
    "evaluate_expert",
    "noisy_comfort_runs",
    "train_experts",
    "run_attempt",
]

RESULT_FORMAT = "comfort_irl.expert_attempt/1"

# ExpertSearchConfig held [comfort] as threshold_g and measure, before eval_seed: the search's
# stamp (``_check_out_dir``) and stage key are computed with them, as they were
COMFORT_COPIES = ComfortCopies({"threshold_g": "threshold_g", "measure": "measure"}, before="eval_seed")

# noisy_runs came after searches had been run: at 0 (the search before it) it is left out of what
# is hashed (stage key, the search's stamp), so those searches keep their keys and resume; a saved
# section without it (a config.json or manifest written before it) is such a search, noisy_runs 0
NOISY_RUNS_BEFORE = 0


@dataclasses.dataclass(frozen=True)
class ExpertNoise:
    """The steering noise of the expert trajectories, which the search's noisy runs drive with:
    the generate stage's (``ExpertNoise.of(cfg.generate)``: ``expert_noise``, ``noise_distribution``
    and the expert's process, white), so the experts are tested with the noise their dataset holds."""

    width: float = field(GenerateConfig.expert_noise, "half-width w of the steering noise (uniform U(-w, w)) or "
                                                     "its standard deviation (gaussian)")
    distribution: Literal["uniform", "gaussian"] = field(GenerateConfig.noise_distribution, "the noise's law")
    process: Literal["white", "hold", "ou"] = field("white", "the noise process (rollout/noise.py)")
    time_s: float | None = field(None, "its correlation time T [s] (None: white)")

    @classmethod
    def of(cls, generate: GenerateConfig) -> "ExpertNoise":
        """The expert noise of the generate stage's configuration."""
        process, time_s = generate.process_for("expert")
        return cls(generate.noise_for("expert"), generate.noise_distribution, process, time_s)

    def rollout_kwargs(self) -> dict[str, Any]:
        """``rollout_course``'s noise arguments."""
        return {"steer_noise": self.width, "noise_distribution": self.distribution, "noise_process": self.process,
                "noise_time_s": self.time_s if self.time_s is not None else 0.5}  # white ignores T


def search_key(config: ExpertSearchConfig, data: dict[str, Any], noise: ExpertNoise) -> dict[str, Any]:
    """What the search's stamp (``_check_out_dir``) hashes, from ``data`` (``to_dict(config)``
    with its former comfort copies): with noisy_runs = 0 (``NOISY_RUNS_BEFORE``) the field is left
    out, so the search hashes as before it existed; with noisy_runs > 0 the expert noise is added
    under ``"noisy_noise"`` (it decides which attempts pass). The stage key does the same through
    ``config.key_data`` and the ``expert_noise`` section of ``stages.pipeline_stages``."""
    data = dict(data)
    if config.noisy_runs == NOISY_RUNS_BEFORE:
        data.pop("noisy_runs", None)
    else:
        data["noisy_noise"] = to_dict(noise)
    return data


def saved_section(experts: Any) -> Any:
    """An experts section read back from a run (config.json, manifest.json): one written before
    noisy_runs existed is the search without it (noisy_runs 0), not the new default."""
    if isinstance(experts, dict) and "noisy_runs" not in experts:
        return {**experts, "noisy_runs": NOISY_RUNS_BEFORE}
    return experts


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
    eval_seed: int = field(0, "env seed of the deterministic comfort run")
    noisy_runs: int = field(
        30, "M: an evaluation passes only when, beside the noise-free run, M course runs with the expert trajectories' "
            "steering noise (the generate stage's expert_noise, noise_distribution, white) all finish with max |a_y| "
            "under [comfort]'s threshold (the paper's premise: the noisy expert trajectories are comfortable); on the "
            "built-in simulator the M runs are one vector rollout, on an scr:// server M races one after the other; "
            "0: the noise-free run alone, the search before this setting")
    workers: int = field(0, "parallel attempt processes (0: one per CPU core; 1 on an scr:// simulator)")
    start_method: Literal["spawn", "forkserver"] = field("spawn", "multiprocessing start method")
    ddpg: DDPGConfig = field(factory=_default_ddpg, help="DDPG hyperparameters of every attempt")
    env: EnvConfig = field(factory=_default_env, help="the driving task (reward 'kai' by default)")

    def __post_init__(self) -> None:
        if self.k < 1:
            raise ConfigError(f"ExpertSearchConfig.k = {self.k}: expected >= 1")
        if self.max_attempts < self.k:
            raise ConfigError(f"ExpertSearchConfig.max_attempts = {self.max_attempts}: expected >= k = {self.k}")
        if self.workers < 0:
            raise ConfigError(f"ExpertSearchConfig.workers = {self.workers}: expected >= 0 (0: one per core)")
        if self.workers > 1 and self.env.simulator != "builtin":
            raise ConfigError(f"ExpertSearchConfig.workers = {self.workers}: an SCR simulator ({self.env.simulator}) "
                              "serves one attempt at a time; use 0 or 1")
        if self.first_seed < 0:
            raise ConfigError(f"ExpertSearchConfig.first_seed = {self.first_seed}: expected >= 0")
        if isinstance(self.noisy_runs, bool) or self.noisy_runs < 0:
            raise ConfigError(f"ExpertSearchConfig.noisy_runs = {self.noisy_runs!r}: expected >= 0 (0: the noise-free run alone)")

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


def _stop_file(out_dir: Path, seed: int) -> Path:
    return _attempt_dir(out_dir, seed) / "STOP"


def noisy_seed(eval_seed: int, attempt_seed: int) -> int:
    """Seed of an attempt's noisy runs: its own draws, the same at every evaluation and resume."""
    import numpy as np

    return int(np.random.SeedSequence([int(eval_seed), int(attempt_seed), 0x401]).generate_state(1)[0] & 0x7FFFFFFF)


def noisy_comfort_runs(policy: Any, env_config: Any, *, runs: int, noise: ExpertNoise, seed: int,
                       comfort: ComfortConfig) -> dict[str, Any]:
    """``runs`` course runs of ``policy`` with the steering noise ``noise`` and the comfort test of
    ``comfort`` on each: ``passed`` (every run reached the end under the threshold), ``n_passed``,
    per run ``max_abs_lat_acc_g``, ``max_abs_lat_acc_proxy_g``, ``success``, ``run_passed`` and
    ``reasons``, and the ``seed`` and ``noise`` they drove with. On the built-in simulator the runs
    are the cars of one vector rollout (seed ``seed``); on an SCR server, which serves the
    evaluation one car, one run after the other (seeds ``seed``, ``seed + 1``, ...)."""
    from ..rollout import comfort_test, rollout_course
    from ..sim.address import SimulatorAddress

    sim = getattr(env_config, "simulator", None)
    kw = noise.rollout_kwargs()
    if not isinstance(sim, str) or SimulatorAddress.parse(sim).builtin:
        trajs = rollout_course(policy, env_config, num_cars=runs, seed=seed, **kw)
    else:
        trajs = [rollout_course(policy, env_config, num_cars=1, seed=seed + i, **kw)[0] for i in range(runs)]
    results = [comfort_test(t, threshold_g=comfort.threshold_g, measure=comfort.measure) for t in trajs]
    return {
        "runs": runs,
        "passed": all(r.passed for r in results),
        "n_passed": sum(r.passed for r in results),
        "max_abs_lat_acc_g": [r.max_abs_lat_acc_g for r in results],
        "max_abs_lat_acc_proxy_g": [r.max_abs_lat_acc_proxy_g for r in results],
        "success": [r.success for r in results],
        "run_passed": [r.passed for r in results],
        "reasons": [r.reason for r in results],
        "seed": seed,
        "noise": to_dict(noise),
    }


def evaluate_expert(policy: Any, env_config: Any, *, comfort: ComfortConfig, eval_seed: int = 0, noisy_runs: int = 0,
                    noise: ExpertNoise | None = None, noise_seed: int = 0) -> dict[str, Any]:
    """The search's acceptance test of one policy (an attempt's evaluation): the comfort test of
    a noise-free course run (seed ``eval_seed``) and, when ``noisy_runs`` > 0 and that run passed,
    ``noisy_comfort_runs`` with ``noise`` (default: the generate stage's default expert noise)
    and ``noise_seed``. ``passed`` only when every run passed.

    noisy_runs = 0 returns the noise-free run's ``ComfortResult.to_dict()``, as the search did
    before. Otherwise that dict has ``noise_free_passed`` and ``noisy`` too (None when the
    noise-free run failed: the noisy runs are not driven), and a ``reason`` that says which noisy
    runs failed."""
    from ..rollout import comfort_test, rollout_course

    traj = rollout_course(policy, env_config, num_cars=1, seed=eval_seed)[0]
    out = comfort_test(traj, threshold_g=comfort.threshold_g, measure=comfort.measure).to_dict()
    if noisy_runs == 0:
        return out
    out["noise_free_passed"] = out["passed"]
    out["noisy"] = None
    if out["passed"]:
        noisy = noisy_comfort_runs(policy, env_config, runs=noisy_runs, noise=noise if noise is not None else ExpertNoise(),
                                   seed=noise_seed, comfort=comfort)
        out["noisy"] = noisy
        out["passed"] = noisy["passed"]
        w = noisy["noise"]["width"]
        if noisy["passed"]:
            out["reason"] += f"; so did {noisy_runs} of {noisy_runs} runs with the expert noise ±{w:g}"
        else:
            failed = [i for i, ok in enumerate(noisy["run_passed"]) if not ok]
            out["reason"] = (f"comfortable without noise, not with the expert noise ±{w:g}: {len(failed)} of {noisy_runs} "
                             f"noisy runs failed (run {failed[0]}: {noisy['reasons'][failed[0]]})")
    return out


def run_attempt(out_dir: str | Path, config: ExpertSearchConfig, seed: int,
                progress_queue: Any = None, progress: bool = False, *, comfort: ComfortConfig,
                noise: ExpertNoise | None = None) -> dict[str, Any]:
    """Train one DDPG seed to its first passing evaluation (``evaluate_expert``: the comfort test
    of ``comfort`` on a noise-free run and, with ``config.noisy_runs`` > 0, on that many runs with
    ``noise``, default the generate stage's default expert noise) or its budget; write result.json.

    Resumes from the attempt's checkpoint if there is one. Returns the attempt record (seed,
    status "passed" | "failed", reason, metrics of the last evaluation, training counters).
    When the search writes the attempt's ``STOP`` file (a file, so that it reaches a worker on
    any executor), training stops at the next episode end and the attempt returns status
    "cancelled" without writing a result (its checkpoint stays). The learning curves also go
    to TensorBoard event files in the attempt's ``tb/`` when tensorboard is installed.
    """
    from ..io import CurveWriter

    adir = _attempt_dir(Path(out_dir), seed)
    adir.mkdir(parents=True, exist_ok=True)
    result_path = adir / "result.json"
    if result_path.exists():
        return read_json(result_path)

    from ..agents.ddpg import evaluation_env_config

    eval_env = evaluation_env_config(config.env, config.ddpg.num_envs)  # scr://: not a training car's port

    noise = noise if noise is not None else ExpertNoise()

    def evaluator(policy: Policy) -> dict[str, Any]:
        return evaluate_expert(policy, eval_env, comfort=comfort, eval_seed=config.eval_seed, noisy_runs=config.noisy_runs,
                               noise=noise, noise_seed=noisy_seed(config.eval_seed, seed))

    stop = _stop_file(Path(out_dir), seed)
    tb = CurveWriter(adir / "tb")

    def callback(event: TrainingEvent) -> bool:
        tb.ddpg_event(event)
        if event.kind == "episode" and stop.exists():
            return True
        if progress_queue is not None and event.kind in ("episode", "eval"):
            keep = ("event", "env_steps", "episode_return", "success", "max_abs_lat_acc_g", "passed")
            row = event.as_row()  # the flat dict the progress messages were built from
            try:
                progress_queue.put_nowait({"seed": seed, **{k: row[k] for k in keep if k in row}})
            except Exception:  # a full or closed queue only costs a progress update
                pass
        return False

    try:
        policy, history = train_ddpg(
            config.env, config.ddpg, seed=seed, checkpoint=adir / "checkpoint", evaluator=evaluator,
            callback=callback, curves=adir / "curves.csv", progress=progress,
        )
    finally:
        tb.close()
    if history.summary["stop_reason"] == "callback":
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
    if config.noisy_runs:  # the noisy runs of the last evaluation (None: its noise-free run failed)
        metrics["noise_free_passed"] = last.get("noise_free_passed")
        metrics["noisy"] = last.get("noisy")
    policy.meta["metrics"] = metrics
    policy.meta["search"] = {"threshold_g": comfort.threshold_g, "measure": comfort.measure, "eval_seed": config.eval_seed}
    if config.noisy_runs:
        policy.meta["search"].update(noisy_runs=config.noisy_runs, noise=to_dict(noise),
                                     noise_seed=noisy_seed(config.eval_seed, seed))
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
    if config.noisy_runs:  # what the noisy runs cost: evaluations comfortable only without noise, and the first of them
        free = [e for e in history.evals if e.get("noise_free_passed")]
        record.update(noise_free_passes=len(free), fragile_evaluations=sum(not e.get("passed") for e in free),
                      first_noise_free_pass_wall_s=free[0]["wall_s"] if free else None,
                      first_noise_free_pass_env_steps=free[0]["env_steps"] if free else None)
    write_json(result_path, record)
    for suffix in (".safetensors", ".json"):  # the result is final: the resume point is no longer needed
        (adir / "checkpoint").with_suffix(suffix).unlink(missing_ok=True)
    return record


def _attempt_job(job: dict[str, Any]) -> dict[str, Any]:
    """One attempt as an executor job (any process, any node)."""
    config = from_dict(ExpertSearchConfig, job["config"], source="expert search (worker)")
    comfort = from_dict(ComfortConfig, job["comfort"], source="expert search (worker): comfort")
    noise = from_dict(ExpertNoise, job["noise"], source="expert search (worker): noise")
    return run_attempt(job["out"], config, job["seed"], None, job["progress"], comfort=comfort, noise=noise)


# ---------------------------------------------------------------------------- the search


def _check_out_dir(out_dir: Path, config: ExpertSearchConfig, comfort: ComfortConfig, noise: ExpertNoise) -> None:
    """Refuse to mix two configurations in one out_dir (the K/cap/worker settings may change)."""
    stamp = out_dir / "experts" / "search_config.json"
    learn = {k: v for k, v in search_key(config, COMFORT_COPIES.insert(to_dict(config), comfort), noise).items()
             if k not in ("k", "max_attempts", "workers", "start_method")}
    learn["numerics"] = numerics.apply()  # attempts trained on other code paths are not this search's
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
                            "measures": m.get("measures"),
                            # the accepting evaluation's noisy runs (noisy_runs > 0)
                            **({"noisy_max_abs_lat_acc_g": m["noisy"]["max_abs_lat_acc_g"],
                                "noisy_max_abs_lat_acc_proxy_g": m["noisy"]["max_abs_lat_acc_proxy_g"]}
                               if m.get("noisy") else {})})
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


def train_experts(out_dir: str | Path, config: ExpertSearchConfig, *, comfort: ComfortConfig, progress: bool = True,
                  executor: Any = None, noise: ExpertNoise | None = None) -> dict[str, Any]:
    """Run the expert search into ``out_dir``, accepting by ``comfort`` (the run's [comfort]) and,
    with ``config.noisy_runs`` > 0, by that many runs with the expert noise ``noise`` (the run's
    ``ExpertNoise.of(cfg.generate)``; default the generate stage's default); returns (and writes
    experts/summary.json) a summary.

    Summary keys: reached_k / cap_hit, message (says whether K was reached or the attempt cap
    was hit), k (= k_target), count (experts accepted), attempts, failed, cancelled, accepted and
    experts (the same list: index, id "expert_XX", seed, path, max |a_y| both measures [g],
    distance [m], time [s], training wall time), wall_s, first_expert_train_s, reward, and the
    training time of the finished attempts summed (attempts_train_s) and, with noisy_runs > 0,
    ``acceptance``: noisy_runs, noise, the attempts' evaluations that were comfortable without
    the noise only (fragile_evaluations) and the failed attempts that had such an evaluation.
    The attempts run on ``executor`` (None: a local pool of ``config.workers`` processes).
    """
    out_dir = Path(out_dir)
    (out_dir / "experts").mkdir(parents=True, exist_ok=True)
    noise = noise if noise is not None else ExpertNoise()
    _check_out_dir(out_dir, config, comfort, noise)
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
    # on scr:// one attempt at a time, here (the server's ports hold one attempt's cars)
    on_builtin = config.env.simulator == "builtin"
    ex = executor if executor is not None and on_builtin else LocalExecutor(config.num_workers, config.start_method)
    workers = ex.slots(config.ddpg.torch_threads)
    running: set[int] = set()
    cancelled: set[int] = set()
    bar = Progress(config.k, "experts", "expert", enabled=progress)

    def write_attempts() -> list[dict[str, Any]]:
        experts = _settle(out_dir, config, results)
        rows = [dict(results[s]) for s in sorted(results)]
        for r in rows:
            r.pop("format", None)
        running_rows = [{"seed": s, "status": "running"} for s in sorted(running)]
        write_json(out_dir / "experts" / "attempts.json", {"attempts": rows + running_rows,
                                                              "experts": [e["seed"] for e in experts]})
        bar.set_postfix(tried=len(results), running=len(running))
        bar.set(len(experts))
        return experts

    def pending():
        """Seeds in order, each handed out only while the expert set is not settled."""
        for s in seeds:
            if s in results:
                continue
            if _done(config, results)[0]:
                return
            _stop_file(out_dir, s).unlink(missing_ok=True)  # a stop left by an earlier, killed search
            running.add(s)
            write_attempts()
            yield {"stage": "train-experts", "seed": s, "out": str(out_dir), "config": cfg_data,
                   "comfort": to_dict(comfort), "noise": to_dict(noise), "progress": progress and workers == 1}

    try:
        write_attempts()
        for _, job, rec in ex.stream(_attempt_job, pending(), cpus_per_job=config.ddpg.torch_threads):
            s = job["seed"]
            running.discard(s)
            if rec.get("status") == "cancelled":
                cancelled.add(s)
            else:
                results[s] = rec
            finished, kth = _done(config, results)
            if finished:  # attempts above the K-th passing seed cannot change the expert set
                for r in running:
                    if r > kth:
                        _stop_file(out_dir, r).parent.mkdir(parents=True, exist_ok=True)
                        _stop_file(out_dir, r).touch()
            write_attempts()
            bar.line()  # in a log, a line per finished attempt (the bar's count is the experts found)
    finally:
        for r in running:  # an error or an interrupt: the attempts still running stop at their next episode end
            _stop_file(out_dir, r).parent.mkdir(parents=True, exist_ok=True)
            _stop_file(out_dir, r).touch()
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
        "threshold_g": comfort.threshold_g,
        "measure": comfort.measure,
        "reward": to_dict(config.env).get("reward"),
        "wall_s": time.perf_counter() - t0,
        "first_expert_train_s": min(firsts) if firsts else None,
        "workers": workers,
        # training wall time summed over the finished attempts (the workers' time; wall_s is the search's)
        "attempts_train_s": sum(r.get("training", {}).get("wall_s") or 0.0 for r in results.values()),
    }
    if config.noisy_runs:  # the stricter acceptance and what it cost (noisy_runs 0: the summary as before)
        summary["acceptance"] = {
            "noisy_runs": config.noisy_runs, "noise": to_dict(noise),
            "fragile_evaluations": sum(r.get("fragile_evaluations", 0) for r in results.values()),
            "attempts_comfortable_without_noise_only": sorted(
                s for s, r in results.items() if r["status"] != "passed" and r.get("noise_free_passes")),
        }
    write_json(out_dir / "experts" / "summary.json", summary)
    return summary
