"""Stage 4 of the paper: DDPG trained on the learned shaped reward only (Fig. 7).

For each of S seeds, the same ``train_ddpg`` that trained the experts runs with
``reward=RewardModel.transition_reward`` — r(s, s′) = −(q̃(s) + γṼ(s′) − Ṽ(s)) (eq. 24), with the
failure-terminal pricing the reward model records — and no hand-written term at all. Each
policy is then driven once, deterministically, over the course and judged by the comfort test.
Seeds run in parallel processes (one per core by default); each finished seed is written
(policy + JSON) at once, so a killed stage resumes with the seeds still missing.

Like an expert attempt, a run stops at its first deterministic evaluation that passes the
comfort test (``ddpg.stop_on_pass``) or at its step budget; the final evaluation is that policy's
course run. The actor carries the CAPS smoothness terms (Mysore et al. 2021) — λ_T·‖μ(s)−μ(s′)‖²
and λ_S·‖μ(s)−μ(s+ε)‖² — which act on the policy only, not on the reward. Measured on a quick
run's reward model (3 seeds each, max |a_y| physical / proxy, medians): without them 0.25 g /
0.27 g with chattering bursts; λ_T/λ_S = 10/10: 0.28 / 0.28; 30/30: 0.25 / 0.14; 100/100:
0.14 / 0.10; 300/300: 0.11 / 0.06. On the paper profile's reward model (5 seeds): 300/300 0.157 /
0.067; 1000/1000 0.099 / 0.052; 300/1000 0.063 / 0.036 (the course's centripetal floor is
0.10 g; a car may undercut it by using the road's width in the arcs); 1000/300 0.099 / 0.052;
3000/1000 0.117 / 0.079; 300/3000 0.086 / 0.058.

What is left of the proxy maximum at 300/1000 is single-step steering jumps (the proxy is about
4.7 g per unit of steering change in one 20 ms step): where a range finder's hit point leaves a
wall its reading jumps (41 → 200 m in one step at 368.9 m, 102 → 200 m at 319.3 m) and the
steering jumps with it, and at the first step, where the steering goes from the car's initial 0
to the policy's. ``smooth_sigma_range`` gives the 19 range finders their own, larger σ in the
spatial term, so the actor learns to be insensitive to them (on the same reward model, 300/1000,
5 seeds, physical / proxy medians): σ_range 0.5 (50 m) 0.113 / 0.024 g; 1.0 (100 m) 0.114 /
0.015 g, the default, two seeds at 0.001 g; 2.0 0.12 / ≥ 0.034 g (4 seeds). With σ_range = 1.0
the maxima that remain are the first step's. A start term λ_0·‖μ(s₀)‖² against that jump
removed it (maxima 0.002 to 0.008 g) but stalled learning: at λ_0 = 1, 10 and 100 only 1 to 2
of 4 or 5 seeds passed within 120 000 steps. Lower gains everywhere (λ_S = 3000 with σ_range 1.0)
or a tighter actor bound (action_scale 0.03) stall it too: no seed passed within 120 000 steps.
After the first second every seed's proxy stays below 0.0015 g (15 seeds, two reward models).

The first step's jump is what ``mirror_actor`` removes. The car, its physics and the sensors are
left-right symmetric (``sim.observation.mirror_map``; a test drives mirrored cars and gets
mirrored observations bit for bit), so the actor is made equivariant, μ(M s) = −μ(s), from the
pre-activation ½(f(s) − f(M s)). The start state (centred, aligned, between symmetric walls) is
its own mirror, so the first action is exactly 0, whatever was learned. It is a constraint on
the policy class, not a reward term; the critic and the learned reward stay as they are. On the
paper profile's reward model (300/1000, σ_range 1.0, 5 seeds): all 5 comfortable, max |a_y|
physical median 0.129 g (0.126–0.142), proxy median 0.0006 g (0.0005–0.0008), against 0.123 g
and 0.016 g without it; seeds 200–204, not used to choose it: 5 of 5, 0.136 g / 0.0007 g.
Each seed trained for 66–126 s on a busy machine (41–64 s on a quiet one) instead of about
33 s (the actor's passes run on twice the rows, and seeds took more steps to pass).
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from ..agents.ddpg import DDPGConfig
from ..config import config_hash, field, from_dict, to_dict
from ..io import ArtifactError, read_json, write_json
from ..sim.env import EnvConfig

__all__ = ["ShapedConfig", "run_train_shaped", "SHAPED_DIR"]

SHAPED_DIR = "shaped"
REWARD_MODEL_STEM = "irl/reward_model"


@dataclasses.dataclass(frozen=True)
class ShapedConfig:
    """Shaped-reward DDPG stage."""

    seeds: tuple[int, ...] = field((100, 101, 102, 103, 104), "DDPG seeds trained on the learned reward (S = len(seeds))")
    ddpg: DDPGConfig = field(factory=lambda: DDPGConfig(smooth_temporal=300.0, smooth_spatial=1000.0, smooth_sigma_range=1.0,
                                                        mirror_actor=True),
                             help="DDPG hyperparameters: the experts' trainer and settings, plus CAPS smoothness terms "
                                  "λ_T = 300, λ_S = 1000 with σ = 1.0 on the range finders (measured: without them the "
                                  "policies chatter and jump with the range finders) and a left-right equivariant actor "
                                  "(measured: without it the first action jumps the steering from 0); see the module docstring")
    comfort_threshold_g: float = field(0.3, "comfort threshold for the evaluation [g]")
    measure: str = field("physical", "lateral-acceleration measure of the comfort test: physical or proxy")
    workers: int = field(0, "parallel processes; 0 = one per core")

    def __post_init__(self) -> None:
        if not self.seeds:
            raise ValueError("shaped.seeds: at least one seed is needed")
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"shaped.seeds: duplicate seeds in {list(self.seeds)}")
        if self.measure not in ("physical", "proxy"):
            raise ValueError(f"shaped.measure: expected 'physical' or 'proxy', got {self.measure!r}")
        if self.comfort_threshold_g <= 0:
            raise ValueError(f"shaped.comfort_threshold_g must be > 0, got {self.comfort_threshold_g}")
        if self.workers < 0:
            raise ValueError(f"shaped.workers must be >= 0, got {self.workers}")


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _worker_count(requested: int, jobs: int) -> int:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(jobs, requested or cores))


def _train_one(run_dir: str, seed: int, cfg: dict[str, Any], env_cfg: dict[str, Any], progress: bool) -> dict[str, Any]:
    """One seed, in its own process: train on the learned reward, save, evaluate."""
    import torch

    from ..agents.ddpg import train_ddpg
    from ..analysis.comfort import START_TRANSIENT_S, comfort_test, max_abs_after, rollout_course
    from ..analysis.figures import plot_lateral_acceleration
    from ..irl import RewardModel

    shaped = from_dict(ShapedConfig, cfg, source="shaped")
    env_config = from_dict(EnvConfig, env_cfg, source="env")
    torch.set_num_threads(max(1, shaped.ddpg.torch_threads))
    run = Path(run_dir)
    out = run / SHAPED_DIR
    model = RewardModel.load(run / REWARD_MODEL_STEM)
    stem = out / f"policy_seed{seed:03d}"
    t0 = time.perf_counter()
    policy, _ = train_ddpg(  # learning curves: checkpoint_seedNNN.curves.csv
        env_config,
        shaped.ddpg,
        reward=model.transition_reward,
        seed=seed,
        checkpoint=out / f"checkpoint_seed{seed:03d}",
        progress=progress,
    )
    train_s = time.perf_counter() - t0
    traj = rollout_course(policy, env_config, num_cars=1, seed=seed, steer_noise=0.0, meta={"id": f"shaped_seed{seed}", "seed": seed})[0]
    res = comfort_test(traj, shaped.comfort_threshold_g, shaped.measure)
    metrics = {
        "seed": seed,
        "success": bool(res.success),
        "comfortable": bool(res.passed),
        "max_lat_acc_g": float(res.max_abs_lat_acc_g),
        "max_lat_acc_proxy_g": float(res.max_abs_lat_acc_proxy_g),
        # diagnostic beside the full max, not instead of it: the flying start's hand-over step left out
        "max_lat_acc_proxy_after_start_g": _finite_or_none(max_abs_after(traj.lat_acc_proxy_g, env_config.control_dt,
                                                                         START_TRANSIENT_S)),
        "distance_m": float(res.distance_m),
        "time_s": res.time_s,
        "reason": res.reason,
        "train_wall_s": round(train_s, 2),
    }
    fig = out / f"fig7_seed{seed:03d}.png"
    plot_lateral_acceleration([traj], fig, threshold_g=shaped.comfort_threshold_g, measure="both",
                              title=f"Shaped-reward DDPG, seed {seed} (cf. paper Fig. 7)")
    policy.save(stem, extra_meta={"reward": "learned shaped reward (eq. 24)", "reward_model": str(run / REWARD_MODEL_STEM),
                                  "evaluation": metrics})
    write_json(out / f"seed{seed:03d}.json", {"config_hash": config_hash(cfg), "metrics": metrics, "trajectory": {
        "dist_raced": traj.dist_raced, "lat_acc_g": traj.lat_acc_g, "lat_acc_proxy_g": traj.lat_acc_proxy_g}})
    return metrics


def run_train_shaped(run_dir: str | Path, config: ShapedConfig, env_config: EnvConfig, *, progress: bool = True) -> dict[str, Any]:
    """Train and evaluate every seed not already done with this configuration; return the
    per-seed metrics and their summary (median, min, max, 95 % bootstrap CI)."""
    from ..analysis.stats import summarize

    run = Path(run_dir)
    if not (run / REWARD_MODEL_STEM).with_suffix(".json").exists():
        raise ArtifactError(f"{run / REWARD_MODEL_STEM}.json: no reward model; run `comfort-irl irl --run {run}` first")
    out = run / SHAPED_DIR
    out.mkdir(parents=True, exist_ok=True)
    cfg = to_dict(config)
    env_cfg = to_dict(env_config)
    h = config_hash(cfg)
    done: dict[int, dict[str, Any]] = {}
    for seed in config.seeds:
        p = out / f"seed{seed:03d}.json"
        if p.exists():
            rec = read_json(p)
            if rec.get("config_hash") == h:
                done[seed] = rec["metrics"]
    todo = [s for s in config.seeds if s not in done]
    if todo:
        workers = _worker_count(config.workers, len(todo))
        if workers == 1:
            for s in todo:
                done[s] = _train_one(str(run), s, cfg, env_cfg, progress)
        else:
            with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
                futs = {pool.submit(_train_one, str(run), s, cfg, env_cfg, False): s for s in todo}
                for f in as_completed(futs):
                    done[futs[f]] = f.result()
                    m = done[futs[f]]
                    print(f"[train-shaped] seed {m['seed']}: success={m['success']} max|a_y|={m['max_lat_acc_g']:.3f} g "
                          f"(proxy {m['max_lat_acc_proxy_g']:.4f} g)", flush=True)
    seeds = [done[s] for s in config.seeds]
    summary = {
        "max_lat_acc_g": summarize([m["max_lat_acc_g"] for m in seeds]),
        "max_lat_acc_proxy_g": summarize([m["max_lat_acc_proxy_g"] for m in seeds]),
        "success_rate": sum(m["success"] for m in seeds) / len(seeds),
        "comfort_rate": sum(m["comfortable"] for m in seeds) / len(seeds),
    }
    after = [m.get("max_lat_acc_proxy_after_start_g") for m in seeds]
    if all(v is not None for v in after):  # a run shorter than the start transient has none
        summary["max_lat_acc_proxy_after_start_g"] = summarize(after)
    d = config.ddpg
    note = (f"DDPG with the learned reward only (RewardModel.transition_reward: eq. 24 plus the reward model's terminal "
            f"pricing), {len(seeds)} seeds. Same trainer and settings as the experts: actor bounded to ±{d.action_scale:g} "
            f"of the steering lock, γ = {d.gamma:g}; plus CAPS smoothness λ_T = {d.smooth_temporal:g}, λ_S = "
            f"{d.smooth_spatial:g} (σ = {d.smooth_sigma:g}"
            + (f", {d.smooth_sigma_range:g} on the range finders" if d.smooth_sigma_range > 0 else "")
            + ") on the actor"
            + (", which is left-right equivariant (μ(M s) = −μ(s) for the sensors' mirror M: the symmetric start "
               "state gets steering 0)" if d.mirror_actor else "")
            + ". "
            + (f"As in the expert search, each run stops at its first deterministic evaluation (every {d.eval_interval} env "
               f"steps, at most {d.total_env_steps}) that passes the comfort test ({config.comfort_threshold_g} g, "
               f"{config.measure}); the numbers below are that policy's course run. "
               if d.stop_on_pass else f"Each run trains {d.total_env_steps} env steps; the numbers are the final policy's course run. ")
            + f"Median training wall time per seed {float(np.median([m['train_wall_s'] for m in seeds])):.0f} s.")
    result = {"seeds": seeds, "summary": summary, "config_hash": h, "note": note}
    write_json(out / "summary.json", result)
    return result
