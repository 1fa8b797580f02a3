"""Stage 4 of the paper: DDPG trained on the learned shaped reward only (Fig. 7), with no oracle.

For each of S seeds, the same ``train_ddpg`` that trained the experts runs with the learned
reward r(s, s′) = −(q̃(s) + γṼ(s′) − Ṽ(s)) (eq. 24) plus the reward model's terminal pricing, and
no hand-written term. Training, stopping and selecting the policy use only what a user without a
comfort measure has: the learned reward's returns, the env's success flag and the step budget
(``train_and_select`` never reads the env's lateral-acceleration infos). Every ``eval_interval``
env steps the deterministic policy drives the course once; training stops ``stop_patience``
evaluations after the first one that finishes the course, and the reported policy is, among the
evaluations that finished, the one with the highest return under its training reward. Only then
does the comfort test, by the run's [comfort] (the ``comfort`` argument), judge that policy (``judge``). Seeds run in parallel processes; each
finished seed is written at once, so a killed stage resumes with the seeds still missing.

The trainer (``ShapedConfig.trainer``) is by default the paper's: plain DDPG, no smoothness terms,
no mirror, an actor bound that lets the car exceed the threshold. ``constrained`` adds the CAPS
smoothness terms (Mysore et al. 2021), a larger spatial σ on the range finders and a left-right
equivariant actor: constraints on the policy, not reward terms. Why each setting:
docs/decisions.md. The controls stage (``controls.py``) runs the same function on other rewards
under both trainers.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..agents.ddpg import DDPGConfig
from ..config import config_hash, field, to_dict
from ..io import ArtifactError, CurveWriter, read_json, write_json
from ..jobs.cells import TrainJob, cell_workers, run_jobs
from ..layout import SHAPED_DIR, RunLayout
from ..rollout.comfort import ComfortConfig, ComfortCopies
from ..sim.env import EnvConfig

__all__ = ["ShapedConfig", "TRAINERS", "trainer_config", "run_train_shaped", "train_and_select", "judge", "run_cells", "cell_workers", "cell_job", "train_cell", "shaped_jobs", "SHAPED_DIR"]

TRAINERS = ("constrained", "plain", "discriminating")
# the exploration noise of the discriminating trainer, chosen on tuning seeds 900-909 with the oracle
# and the lower bounds only (docs/decisions.md, "The oracle and the discriminating trainer (issue 31)")
DISCRIMINATING_NOISE = "pink"

# ShapedConfig held [comfort] as comfort_threshold_g and measure, before workers: the stage key and
# summary.json's config_hash are computed with them, as they were
COMFORT_COPIES = ComfortCopies({"comfort_threshold_g": "threshold_g", "measure": "measure"}, before="workers")


def trainer_config(trainer: str, constrained: DDPGConfig, plain_action_scale: float) -> DDPGConfig:
    """The DDPG settings of a trainer: ``constrained`` (``ShapedConfig.ddpg``: CAPS, mirror actor,
    its bound); ``plain``, the paper's DDPG: the same without those constraints, bounded at
    ``plain_action_scale`` of the steering lock; ``discriminating``: plain with pink exploration
    noise (``DISCRIMINATING_NOISE``), the trainer on which a reward that asks for comfort (the
    oracle) gets it and rewards without comfort information do not."""
    if trainer == "constrained":
        return constrained
    plain = dataclasses.replace(constrained, smooth_temporal=0.0, smooth_spatial=0.0, smooth_sigma_range=0.0,
                                mirror_actor=False, action_scale=plain_action_scale)
    if trainer == "plain":
        return plain
    if trainer == "discriminating":
        return dataclasses.replace(plain, noise=DISCRIMINATING_NOISE)
    raise ValueError(f"trainer {trainer!r}: expected one of {list(TRAINERS)}")


@dataclasses.dataclass(frozen=True)
class ShapedConfig:
    """Shaped-reward DDPG stage."""

    seeds: tuple[int, ...] = field((100, 101, 102, 103, 104), "DDPG seeds trained on the learned reward (S = len(seeds))")
    ddpg: DDPGConfig = field(factory=lambda: DDPGConfig(smooth_temporal=300.0, smooth_spatial=1000.0, smooth_sigma_range=1.0,
                                                        mirror_actor=True),
                             help="DDPG hyperparameters: the experts' trainer and settings, plus CAPS smoothness "
                                  "λ_T = 300, λ_S = 1000 with σ = 1.0 on the range finders and a left-right equivariant "
                                  "actor (docs/decisions.md)")
    trainer: str = field("plain", "the trainer of the stage's policies: plain (the paper's DDPG: no CAPS terms, no mirror, "
                                  "bound plain_action_scale), discriminating (plain with pink exploration noise: the "
                                  "oracle is comfortable on it, survival and permuted are not) or constrained (ddpg as "
                                  "given: CAPS, mirror actor, its bound)")
    plain_action_scale: float = field(0.1, "actor bound of the plain and discriminating trainers [fraction of the steering lock]; 0.1 allows "
                                           "about 0.7 g at 80 km/h, past the threshold (docs/decisions.md)")
    stop_patience: int = field(
        0, "oracle-free stop: evaluations to go on after the first deterministic course run that finishes; the "
           "reported policy is the finished evaluation of highest return under the training reward "
           "(0: the first that finishes; -1: train the whole step budget)")
    workers: int = field(0, "parallel processes; 0 = one per core")

    def __post_init__(self) -> None:
        if not self.seeds:
            raise ValueError("shaped.seeds: at least one seed is needed")
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"shaped.seeds: duplicate seeds in {list(self.seeds)}")
        if self.workers < 0:
            raise ValueError(f"shaped.workers must be >= 0, got {self.workers}")
        if self.trainer not in TRAINERS:
            raise ValueError(f"shaped.trainer: expected one of {list(TRAINERS)}, got {self.trainer!r}")
        if not 0 < self.plain_action_scale <= 1:
            raise ValueError(f"shaped.plain_action_scale: expected 0 < scale <= 1, got {self.plain_action_scale}")
        if self.stop_patience < -1:
            raise ValueError(f"shaped.stop_patience must be >= -1, got {self.stop_patience}")
        if self.ddpg.eval_interval <= 0:
            raise ValueError("shaped.ddpg.eval_interval must be > 0: the oracle-free stop evaluates the policy")


# ----------------------------------------------------------------------------- oracle-free training


class _Selector:
    """The evaluator of an oracle-free run: drives the course once without reading comfort infos,
    scores it by the training reward's return, keeps the best finished policy (in memory and in
    ``snapshot``, so a resumed run finds it), and says "stop" ``patience`` evaluations after the
    first finish."""

    def __init__(self, env_config: EnvConfig, reward, seed: int, patience: int, snapshot: Path | None,
                 earlier: list[dict[str, Any]]):
        self.env_config, self.reward, self.seed, self.patience, self.snapshot = env_config, reward, seed, patience, snapshot
        self.count = len(earlier)  # evaluations restored from a checkpoint count too
        self.first_finish = next((i + 1 for i, e in enumerate(earlier) if e.get("success")), None)
        returns = [e["course_return"] for e in earlier if e.get("success")]
        self.best_return = max(returns) if returns else None
        self.best_policy = None
        self.last_policy = None
        # the policy of the first evaluation that finished: what a stop at the first finish reports
        # (a whole-budget run is that run continued, so one training gives both stops)
        self.first_policy = None

    def __call__(self, policy) -> dict[str, Any]:
        from ..rollout import rollout_course

        self.last_policy = policy
        traj = rollout_course(policy, self.env_config, num_cars=1, seed=self.seed, comfort_info=False)[0]
        self.count += 1
        ret = self.reward.course_return(traj)
        m = {"success": bool(traj.success), "distance_m": float(traj.distance_m), "course_return": ret,
             "steps": int(traj.num_steps)}
        if traj.success:
            if self.first_finish is None:
                self.first_finish, self.first_policy = self.count, policy
                if self.snapshot is not None:
                    policy.save(self.first_snapshot, extra_meta={"course_return": ret, "evaluation": self.count})
            if self.best_return is None or ret > self.best_return:
                self.best_return, self.best_policy = ret, policy
                if self.snapshot is not None:
                    policy.save(self.snapshot, extra_meta={"course_return": ret})
        m["passed"] = self.patience >= 0 and self.first_finish is not None and self.count - self.first_finish >= self.patience
        return m

    @property
    def first_snapshot(self) -> Path | None:
        return None if self.snapshot is None else self.snapshot.with_name(self.snapshot.name + "_first")

    def first_finished(self):
        """The first finished evaluation's policy (None if none finished), from memory or, after a
        resume, from its snapshot."""
        from ..agents.policy import Policy

        if self.first_finish is None:
            return None
        if self.first_policy is None:
            if self.first_snapshot is None or not self.first_snapshot.with_suffix(".json").exists():
                raise ArtifactError(f"the first finished evaluation ({self.first_finish}) was found before a resume and "
                                    f"its snapshot {self.first_snapshot} is missing; delete the checkpoint to retrain")
            self.first_policy = Policy.load(self.first_snapshot)
        return self.first_policy

    def selected(self, final_policy, diverged: bool = False):
        """(policy, how): the best finished evaluation's policy, or the final one if none finished
        (the last evaluated one if training diverged)."""
        from ..agents.policy import Policy

        if self.best_return is None:
            if diverged:
                if self.last_policy is None:
                    raise ArtifactError("training diverged before its first evaluation: no policy to report")
                return self.last_policy, "last evaluated policy (training diverged; no evaluation finished the course)"
            return final_policy, "final policy (no evaluation finished the course)"
        if self.best_policy is None:  # found before a resume: its snapshot holds it
            policy = Policy.load(self.snapshot)
            if policy.meta.get("course_return") != self.best_return:
                raise ArtifactError(f"{self.snapshot}.json: the kept policy's return {policy.meta.get('course_return')} "
                                    f"is not the best evaluation's {self.best_return}; delete the checkpoint to retrain")
            return policy, "best finished evaluation"
        return self.best_policy, "best finished evaluation"


def train_and_select(env_config: EnvConfig, ddpg: DDPGConfig, reward, *, seed: int, patience: int,
                     checkpoint: str | Path | None = None, progress: bool = False, callback=None, keep_first: bool = False):
    """Train on ``reward`` (a ``rewards.TrainingReward``) and select a policy with no comfort
    measure: returns (policy, record with the selected evaluation, env steps and wall time).
    ``callback`` sees ``train_ddpg``'s events (the learning curves); its answer is ignored.
    ``keep_first``: the record's ``first_finish_policy`` is the first finished evaluation's policy
    (None if none finished), which a stop at the first finish (patience 0) would have reported:
    training up to that evaluation is the same, so a whole-budget run gives both stops."""
    from ..agents.ddpg import train_ddpg

    env = dataclasses.replace(env_config, reward=reward.env_reward)
    ckpt = Path(checkpoint) if checkpoint is not None else None
    earlier: list[dict[str, Any]] = []
    if ckpt is not None and ckpt.with_suffix(".json").exists():
        earlier = list(((read_json(ckpt.with_suffix(".json")).get("history") or {}).get("evals")) or [])
    # no dot in the name: a model's files are STEM.json and STEM.safetensors (with_suffix), and
    # "checkpoint_T.selected" wrote them over the training checkpoint's, so a resume failed
    snapshot = ckpt.with_name(ckpt.name + "_selected") if ckpt is not None else None
    from ..agents.ddpg import evaluation_env_config

    ddpg_cfg = reward.ddpg_config(ddpg)
    # on scr:// the evaluations drive the car after the training cars (not a training car's port)
    selector = _Selector(evaluation_env_config(env, ddpg_cfg.num_envs), reward, seed, patience, snapshot, earlier)
    t0 = time.perf_counter()
    policy, history = train_ddpg(env, ddpg_cfg, reward=reward.fn, seed=seed, checkpoint=ckpt,
                                 progress=progress, evaluator=selector, comfort_info=False,
                                 callback=None if callback is None else (lambda event: callback(event) and False))
    wall = time.perf_counter() - t0
    evals = history.evals
    finished = [e for e in evals if e.get("success")]
    diverged = history.summary["stop_reason"] == "diverged"
    policy, how = selector.selected(policy, diverged=diverged)
    # the evaluation whose policy is reported; {} for the final policy (its numbers are the run's totals)
    pick = max(finished, key=lambda e: e["course_return"]) if finished else (evals[-1] if diverged and evals else {})
    stop = history.summary["stop_reason"]
    record = {"selected": how, "selected_env_steps": int(pick.get("env_steps", history.summary["env_steps"])),
              "selected_wall_s": float(pick.get("wall_s", history.summary["wall_s"])),
              "course_return": pick.get("course_return"), "env_steps": history.summary["env_steps"],
              "evaluations": len(evals), "finished_evaluations": len(finished),
              # train_ddpg says "passed" for an evaluator's stop signal; here that is the course finished, not comfort
              "stop_reason": "finished the course" if stop == "passed" else stop, "train_wall_s": wall}
    if keep_first:
        first = next((e for e in evals if e.get("success")), None)
        record["first_finish_policy"] = selector.first_finished()
        record["first_finish_env_steps"] = None if first is None else int(first["env_steps"])
        record["first_finish_wall_s"] = None if first is None else float(first["wall_s"])
    return policy, record


def judge(policy, env_config: EnvConfig, seed: int, threshold_g: float, measure: str, meta: dict[str, Any]):
    """The comfort test on the selected policy's deterministic course run: (metrics, trajectory)."""
    from ..rollout import rollout_course
    from ..rollout.judge import course_metrics

    traj = rollout_course(policy, env_config, num_cars=1, seed=seed, steer_noise=0.0, meta=meta)[0]
    return course_metrics(traj, env_config.control_dt, threshold_g, measure, seed), traj


def model_digest(run: Path, reward: str) -> str | None:
    """A digest of the reward model file a condition reads (None for the env's and constant rewards)."""
    import hashlib

    stem = RunLayout(run).model_of(reward)
    if stem is None:
        return None
    h = hashlib.sha256()
    for suffix in (".safetensors", ".json"):
        h.update(stem.with_suffix(suffix).read_bytes())
    return h.hexdigest()[:16]


def train_cell(job: TrainJob) -> dict[str, Any]:
    """One cell in its own process: train, select (no oracle), judge, write its record."""
    import torch

    from ..rollout.figures import plot_lateral_acceleration
    from .rewards import build_reward

    torch.set_num_threads(max(1, job.ddpg.torch_threads))
    out, tag, seed = Path(job.out), job.tag, job.seed
    reward = build_reward(job.reward, Path(job.run), job.ddpg.gamma, job.scale, job.env.frames, job.env.frame_encoding)
    tb = CurveWriter(out / "tb" / tag)  # TensorBoard curves when tensorboard is installed
    try:
        # a whole-budget cell also judges its first finished evaluation: the first-finish stop's result
        policy, rec = train_and_select(job.env, job.ddpg, reward, seed=seed, patience=job.patience,
                                       checkpoint=RunLayout.checkpoint(out, tag), progress=job.progress, callback=tb.ddpg_event,
                                       keep_first=job.patience < 0)
    finally:
        tb.close()
    first = rec.pop("first_finish_policy", None)
    first_steps, first_wall = rec.pop("first_finish_env_steps", None), rec.pop("first_finish_wall_s", None)
    metrics, traj = judge(policy, job.env, seed, job.threshold_g, job.measure, {"id": tag, "seed": seed})
    metrics.update(reward=job.reward, trainer=job.trainer, reward_scale=job.scale,
                   train_wall_s=round(rec["train_wall_s"], 2), **{k: v for k, v in rec.items() if k != "train_wall_s"})
    if job.patience < 0:
        metrics["at_first_finish"] = first_finish_metrics(job, first, first_steps, first_wall, metrics)
    if job.figure_title:
        plot_lateral_acceleration([traj], out / f"fig7_{tag}.png", threshold_g=job.threshold_g, measure="both",
                                  title=job.figure_title)
    policy.save(RunLayout.policy(out, tag), extra_meta={"reward": job.reward, "evaluation": metrics})
    write_json(job.record, {"cell_key": job.key, "metrics": metrics, "trajectory": {
        "dist_raced": traj.dist_raced, "lat_acc_g": traj.lat_acc_g, "lat_acc_proxy_g": traj.lat_acc_proxy_g,
        "steer": traj.actions[:, 0]}})
    return metrics


def first_finish_metrics(job: TrainJob, policy, env_steps: int | None, wall_s: float | None,
                         final: dict[str, Any]) -> dict[str, Any]:
    """The metrics a stop at the first finish (patience 0) gives, from a whole-budget cell: its
    first finished evaluation's policy judged; with none finished, the whole budget's own policy
    (a patience-0 run that never finishes trains the whole budget too)."""
    if policy is None:
        return dict(final)
    m, _ = judge(policy, job.env, job.seed, job.threshold_g, job.measure, {"id": f"{job.tag}@first", "seed": job.seed})
    m.update(reward=job.reward, trainer=job.trainer, reward_scale=job.scale, selected="first finished evaluation",
             selected_env_steps=env_steps, env_steps=env_steps, train_wall_s=round(float(wall_s), 2),
             stop_reason="finished the course")
    return m


def stop_metrics(cell: dict[str, Any], stop: str) -> dict[str, Any]:
    """One stop's metrics of a cell: ``whole`` (its own) or ``first`` (``at_first_finish`` of a
    whole-budget cell; a first-finish cell's own)."""
    if stop == "whole" or "at_first_finish" not in cell:
        return cell
    return cell["at_first_finish"]


def run_cells(jobs: list[TrainJob], workers: int, **kwargs: Any) -> dict[str, dict[str, Any]]:
    """``jobs.cells.run_jobs`` with this stage's cell function (``train_cell``)."""
    return run_jobs(jobs, train_cell, workers, **kwargs)


def cell_job(run: Path, shaped: ShapedConfig, env_config: EnvConfig, *, comfort: ComfortConfig, reward: str, trainer: str,
             seed: int, scale: float, out: Path, tag: str, stage: str, **extra: Any) -> TrainJob:
    """The cell every stage and experiment trains: ``reward`` (read from ``run``) under ``trainer``
    with the shaped stage's stop, judged by the run's comfort test (``comfort``); ``extra`` sets the
    job's other fields (``patience``, ``ddpg``, ``reuse_tag``, ``labels``...)."""
    fields = {"ddpg": trainer_config(trainer, shaped.ddpg, shaped.plain_action_scale), "patience": shaped.stop_patience,
              "model_digest": model_digest(run, reward), **extra}
    return TrainJob(reward=reward, scale=scale, env=env_config, seed=seed, threshold_g=comfort.threshold_g,
                    measure=comfort.measure, out=str(out), tag=tag, run=str(run), trainer=trainer, stage=stage, **fields)


def shaped_jobs(run: Path, config: ShapedConfig, env_config: EnvConfig, progress: bool, *,
                comfort: ComfortConfig) -> list[TrainJob]:
    """The stage's cells: the learned reward (normalisation factor 1 by definition) on the stage's trainer."""
    return [cell_job(run, config, env_config, comfort=comfort, reward="learned", trainer=config.trainer, seed=s, scale=1.0,
                     out=run / SHAPED_DIR, tag=f"seed{s:03d}", stage="train-shaped", progress=progress,
                     figure_title=f"Shaped-reward DDPG ({config.trainer} trainer), seed {s} (cf. paper Fig. 7)")
            for s in config.seeds]


def summarize_cells(cells: list[dict[str, Any]]) -> dict[str, Any]:
    """Rates and medians with 95 % bootstrap intervals over a list of cell metrics."""
    from ..analysis.stats import summarize

    out = {
        "max_lat_acc_g": summarize([m["max_lat_acc_g"] for m in cells]),
        "max_lat_acc_proxy_g": summarize([m["max_lat_acc_proxy_g"] for m in cells]),
        "success_rate": sum(m["success"] for m in cells) / len(cells),
        "comfort_rate": sum(m["comfortable"] for m in cells) / len(cells),
        "train_wall_s": summarize([m["train_wall_s"] for m in cells]),
        "selected_env_steps": summarize([m["selected_env_steps"] for m in cells]),
    }
    after = [m.get("max_lat_acc_proxy_after_start_g") for m in cells]
    if all(v is not None for v in after):  # a run shorter than the start transient has none
        out["max_lat_acc_proxy_after_start_g"] = summarize(after)
    if all(m.get("measures") for m in cells):
        from ..rollout.measures import summarize_measures

        out["measures"] = summarize_measures([m["measures"] for m in cells], summarize)
    return out


def run_train_shaped(run_dir: str | Path, config: ShapedConfig, env_config: EnvConfig, *, comfort: ComfortConfig,
                     progress: bool = True, executor: Any = None) -> dict[str, Any]:
    """Train, select (no oracle) and judge (by ``comfort``, the run's [comfort]) every seed not
    already done with this configuration; return the per-seed metrics and their summary
    (median, min, max, 95 % bootstrap CI)."""
    run = Path(run_dir)
    RunLayout(run).require_reward_model()
    out = run / SHAPED_DIR
    out.mkdir(parents=True, exist_ok=True)
    jobs = shaped_jobs(run, config, env_config, progress, comfort=comfort)
    # on scr:// one cell at a time, here (the server's ports hold one training run's cars)
    done = run_cells(jobs, cell_workers(config.workers, env_config), executor=executor if env_config.simulator == "builtin" else None,
                     progress=progress)
    seeds = [done[j.tag] for j in jobs]
    d = trainer_config(config.trainer, config.ddpg, config.plain_action_scale)
    stop = ("trains the whole step budget" if config.stop_patience < 0 else
            "stops at the first evaluation that finishes the course" if config.stop_patience == 0 else
            f"stops {config.stop_patience} evaluations after the first that finishes the course")
    caps = (f", CAPS λ_T = {d.smooth_temporal:g}, λ_S = {d.smooth_spatial:g} (σ = {d.smooth_sigma:g}"
            + (f", {d.smooth_sigma_range:g} on the range finders" if d.smooth_sigma_range > 0 else "") + ")"
            if d.smooth_temporal or d.smooth_spatial else ", no smoothness terms")
    note = (f"DDPG ({config.trainer} trainer) with the learned reward only (eq. 24 plus the reward model's terminal "
            f"pricing), {len(seeds)} seeds. Actor bounded to ±{d.action_scale:g} of the steering lock, γ = {d.gamma:g}"
            + caps + (", left-right equivariant actor" if d.mirror_actor else "") + ". "
            f"No oracle: every {d.eval_interval} env steps (at most {d.total_env_steps}) the deterministic policy drives "
            f"the course without its lateral acceleration being read; training {stop}, and the reported policy is the "
            f"finished evaluation with the highest learned-reward return. The comfort test ({comfort.threshold_g} g, "
            f"{comfort.measure}) judges that policy only. Median training wall time per seed "
            f"{float(np.median([m['train_wall_s'] for m in seeds])):.0f} s.")
    # the hash of the configuration with its former comfort copy, as runs made then recorded it
    result = {"seeds": seeds, "summary": summarize_cells(seeds),
              "config_hash": config_hash(COMFORT_COPIES.insert(to_dict(config), comfort)), "note": note}
    write_json(out / "summary.json", result)
    return result
