"""Benchmark of the vectorised DDPG and the expert search; prints one JSON object.

Measures, on this machine:
  * env steps/s and updates/s during training (our DDPG, default settings);
  * wall time until the first model passes the comfort test, per seed, median over 5 seeds
    (the DDPG settings of the `quick` and `paper` profiles are the same; the profiles differ
    in K), and the wall time of a whole search with the quick profile (K = 2) and, without
    --quick, the paper profile (K = 10);
  * Stable-Baselines3's DDPG (and TD3 with its defaults) on the same env in the same run: env steps/s at one gradient
    update per env step (SB3's default train_freq = 1, gradient_steps = 1) against ours at the
    same ratio, with the same 64x64 networks and batch, in interleaved rounds (ours, SB3, ours,
    ...; the ratio is the median of the per-round ratios, so both sides see the same machine
    state), plus SB3 with its default [400, 300] networks once; and SB3's wall time to a
    comfortable expert with settings like ours (capped: a run that never passes gives a lower
    bound, reported as such).

Usage:
  .venv/bin/python benchmarks/ddpg_experts.py --quick              # a few minutes
  .venv/bin/python benchmarks/ddpg_experts.py                      # long: K = 10 search, 3 SB3 seeds
  .venv/bin/python benchmarks/ddpg_experts.py --throughput-only    # the throughput rounds, ~2 min

Stable-Baselines3 is only imported here (an optional benchmark dependency).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import tempfile
import time

import numpy as np
import torch


def _ours_first_pass(search_cfg, comfort, seed: int) -> dict:
    from comfort_irl.pipeline.experts import run_attempt

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        rec = run_attempt(tmp, search_cfg, seed, comfort=comfort)
        wall = time.perf_counter() - t0
    tr = rec["training"]
    return {
        "seed": seed, "passed": rec["status"] == "passed", "wall_s": wall,
        "first_pass_wall_s": rec["first_pass_wall_s"], "env_steps": tr["env_steps"], "updates": tr["updates"],
        "env_steps_per_s": tr["env_steps_per_s"], "updates_per_s": tr["updates_per_s"],
        "max_abs_lat_acc_g": rec["metrics"]["max_abs_lat_acc_g"],
        "max_abs_lat_acc_proxy_g": rec["metrics"]["max_abs_lat_acc_proxy_g"],
    }


def _ours_throughput(env_cfg, ddpg_cfg, env_steps: int) -> dict:
    """Training throughput without evaluations (warm-up excluded from the rate)."""
    from comfort_irl.agents.ddpg import train_ddpg

    cfg = dataclasses.replace(ddpg_cfg, total_env_steps=env_steps, eval_interval=0, checkpoint_interval=10**9,
                              time_budget_s=0.0, warmup_steps=ddpg_cfg.batch_size)
    _, hist = train_ddpg(env_cfg, cfg, seed=0, progress=False)
    s = hist.summary
    return {"env_steps": s["env_steps"], "updates": s["updates"], "wall_s": s["wall_s"],
            "env_steps_per_s": s["env_steps_per_s"], "updates_per_s": s["updates_per_s"],
            "updates_per_env_step": cfg.updates_per_step / cfg.num_envs, "num_envs": cfg.num_envs,
            "hidden_sizes": list(cfg.hidden_sizes), "batch_size": cfg.batch_size}


def _update_rate(ddpg_cfg, threads: int, n: int = 300) -> float:
    """Gradient updates/s of our learner alone (batch from a filled buffer) on ``threads`` threads."""
    from comfort_irl.agents.learner import Learner
    from comfort_irl.agents.replay import ReplayBuffer

    torch.set_num_threads(threads)
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(50_000, 31, 1)
    buf.add(rng.standard_normal((50_000, 31)), rng.uniform(-1, 1, (50_000, 1)), rng.standard_normal(50_000),
            rng.standard_normal((50_000, 31)), np.zeros(50_000))
    learner = Learner(ddpg_cfg, 31, 1)
    gen = torch.Generator().manual_seed(0)
    for _ in range(20):
        learner.update_sampled(buf, gen, ddpg_cfg.batch_size)
    t0 = time.perf_counter()
    for _ in range(n):
        learner.update_sampled(buf, gen, ddpg_cfg.batch_size)  # as in training
    rate = n / (time.perf_counter() - t0)
    torch.set_num_threads(1)
    return rate


def _sb3_policy(model, action_scale: float, normalizer=None):
    def policy(obs):
        obs = np.asarray(obs, dtype=np.float32)
        if normalizer is not None:
            obs = normalizer(obs)
        a, _ = model.predict(obs, deterministic=True)
        return action_scale * np.asarray(a).reshape(len(obs), -1)

    return policy


def _sb3_run(env_cfg, *, total_steps: int, eval_every: int, time_cap_s: float, seed: int, tuned: bool,
             comfort, ddpg_cfg=None, train_freq: int = 1, algo: str = "ddpg") -> dict:
    """SB3 DDPG (``algo`` "td3": TD3, its twin critics and delayed actor), one env, one gradient step per env step. ``tuned``: our network size, our fixed
    observation normaliser (a TransformObservation wrapper; SB3 does not normalise, and the raw
    sensors - rpm in thousands, range finders up to 200 m - saturate its tanh actor), the same
    actor bound (a TransformAction wrapper scales SB3's [-1, 1] to ±action_scale of the lock) and
    the same noise σ in units of that bound, learning_starts = our warm-up, one gradient step every
    ``train_freq`` env steps; otherwise SB3's
    defaults ([400, 300], lr 1e-3, batch 256, learning_starts 100) with N(0, 0.1) action noise."""
    import gymnasium as gym
    from stable_baselines3 import DDPG, TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    from comfort_irl.rollout import comfort_test, rollout_course
    from comfort_irl.sim import make_env

    torch.set_num_threads(1)
    env = make_env(env_cfg)
    from comfort_irl.rollout import ObsNormalizer

    scale = 1.0
    normalizer = None
    kwargs: dict = {"action_noise": NormalActionNoise(np.zeros(1), 0.1 * np.ones(1))}
    if tuned:
        scale = ddpg_cfg.action_scale
        normalizer = ObsNormalizer.torcs()
        env = gym.wrappers.TransformObservation(env, normalizer,
                                                gym.spaces.Box(-np.inf, np.inf, (31,), np.float32))
        env = gym.wrappers.TransformAction(env, lambda a: (scale * np.asarray(a)).astype(np.float32),
                                           gym.spaces.Box(-1.0, 1.0, (1,), np.float32))
        kwargs = {"policy_kwargs": {"net_arch": list(ddpg_cfg.hidden_sizes)},
                  "action_noise": NormalActionNoise(np.zeros(1), ddpg_cfg.noise_sigma * np.ones(1)),
                  "learning_starts": ddpg_cfg.warmup_steps, "batch_size": ddpg_cfg.batch_size,
                  "tau": ddpg_cfg.tau, "gamma": ddpg_cfg.gamma, "train_freq": train_freq, "gradient_steps": 1,
                  "learning_rate": ddpg_cfg.critic_lr}  # SB3 has one rate for actor and critic
    model = {"ddpg": DDPG, "td3": TD3}[algo]("MlpPolicy", env, seed=seed, verbose=0, device="cpu", **kwargs)
    state = {"passed_at": None, "evals": 0, "eval_s": 0.0, "t0": time.perf_counter(), "last": None}

    class Cb(BaseCallback):
        def _on_step(self) -> bool:
            if eval_every and self.num_timesteps % eval_every == 0:
                te = time.perf_counter()
                traj = rollout_course(_sb3_policy(self.model, scale, normalizer), env_cfg, num_cars=1, seed=0)[0]
                res = comfort_test(traj, threshold_g=comfort.threshold_g, measure=comfort.measure)
                state["eval_s"] += time.perf_counter() - te
                state["evals"] += 1
                state["last"] = {k: res.to_dict()[k] for k in ("passed", "distance_m", "max_abs_lat_acc_g")}
                if res.passed:
                    state["passed_at"] = time.perf_counter() - state["t0"]
                    return False
            return time.perf_counter() - state["t0"] < time_cap_s

    t0 = time.perf_counter()
    state["t0"] = t0
    model.learn(total_timesteps=total_steps, callback=Cb())
    wall = time.perf_counter() - t0
    steps = int(model.num_timesteps)
    env.close()
    return {"seed": seed, "algo": algo, "settings": "tuned like ours" if tuned else "sb3 defaults", "env_steps": steps,
            "train_freq": train_freq if tuned else 1,
            "wall_s": wall, "env_steps_per_s": steps / max(wall - state["eval_s"], 1e-9),
            "passed": state["passed_at"] is not None, "first_pass_wall_s": state["passed_at"],
            "evals": state["evals"], "last_eval": state["last"]}


def _throughput_rounds(quick_cfg, comfort, args) -> dict:
    same = dataclasses.replace(quick_cfg.ddpg, updates_per_step=float(quick_cfg.ddpg.num_envs))
    short_warmup = dataclasses.replace(quick_cfg.ddpg, warmup_steps=quick_cfg.ddpg.batch_size)  # as ours
    n_tp, n_sb3 = (3_000, 1_000) if args.quick else (6_000, 2_000)
    rounds = []
    for k in range(args.rounds):
        ours = _ours_throughput(quick_cfg.env, same, n_tp)
        sb3 = _sb3_run(quick_cfg.env, total_steps=n_sb3, eval_every=0, time_cap_s=1e9, seed=k, tuned=True,
                       comfort=comfort, ddpg_cfg=short_warmup)
        rounds.append({"ours_env_steps_per_s": ours["env_steps_per_s"], "sb3_env_steps_per_s": sb3["env_steps_per_s"],
                       "ratio": ours["env_steps_per_s"] / sb3["env_steps_per_s"], "load_average_1min": os.getloadavg()[0]})
    ours_med = statistics.median(r["ours_env_steps_per_s"] for r in rounds)
    sb3_default = _sb3_run(quick_cfg.env, total_steps=n_sb3 if args.quick else 4_000, eval_every=0, time_cap_s=1e9,
                           seed=0, tuned=False, comfort=comfort)
    td3_default = _sb3_run(quick_cfg.env, total_steps=n_sb3 if args.quick else 4_000, eval_every=0, time_cap_s=1e9,
                           seed=0, tuned=False, comfort=comfort, algo="td3")
    return {
        "throughput_1_update_per_env_step": {
            "rounds": rounds, "ours_env_steps_per_s_median": ours_med,
            "sb3_same_net_env_steps_per_s_median": statistics.median(r["sb3_env_steps_per_s"] for r in rounds),
            "ours_env_steps_per_round": n_tp, "sb3_env_steps_per_round": n_sb3,
            "hidden_sizes": list(quick_cfg.ddpg.hidden_sizes), "batch_size": quick_cfg.ddpg.batch_size,
        },
        "ours_throughput_default": _ours_throughput(quick_cfg.env, quick_cfg.ddpg, 2 * n_tp),
        "sb3_throughput_default": sb3_default,
        "sb3_td3_throughput_default": td3_default,
        "ratio_env_steps_per_s_same_updates_per_env_step": {
            "vs_sb3_tuned_same_net_median_of_rounds": statistics.median(r["ratio"] for r in rounds),
            "vs_sb3_default_net": ours_med / sb3_default["env_steps_per_s"],
        },
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="short run (a few minutes)")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved ours/SB3 throughput rounds (default 5)")
    ap.add_argument("--throughput-only", action="store_true", help="only the throughput rounds (section 2/3)")
    ap.add_argument("--seeds", type=int, default=0, help="seeds for the time to a first expert (default 5; 3 with --quick)")
    args = ap.parse_args(argv)

    from comfort_irl.pipeline.config import load_pipeline_config
    from comfort_irl.pipeline.experts import train_experts

    torch.set_num_threads(1)
    quick, paper = load_pipeline_config("quick"), load_pipeline_config("paper")
    quick_cfg, paper_cfg = quick.experts, paper.experts  # the profiles' own expert-search settings
    out: dict = {"machine_note": "2 shared CPU cores; numbers are noisy lower bounds", "quick": args.quick,
                 "load_average_start": os.getloadavg()}
    out["updates_per_s_by_torch_threads"] = {str(t): _update_rate(quick_cfg.ddpg, t) for t in (1, 2)}
    if args.throughput_only:
        out.update(_throughput_rounds(quick_cfg, quick.comfort, args))
        out["load_average_end"] = os.getloadavg()
        print(json.dumps(out, indent=2, default=str))
        return 0

    # 1. our first comfortable expert, per seed (serial, one core each)
    seeds = args.seeds if args.seeds else (3 if args.quick else 5)
    first_cfg = quick_cfg
    if args.quick:  # cap each attempt's wall time so that --quick stays short
        first_cfg = dataclasses.replace(quick_cfg, ddpg=dataclasses.replace(quick_cfg.ddpg, time_budget_s=60.0))
    runs = [_ours_first_pass(first_cfg, quick.comfort, s) for s in range(seeds)]
    passed = [r for r in runs if r["passed"]]
    out["ours_first_pass"] = {
        "runs": runs, "passed": len(passed), "of": len(runs),
        "median_first_pass_wall_s": statistics.median(r["first_pass_wall_s"] for r in passed) if passed else None,
        "median_env_steps_per_s": statistics.median(r["env_steps_per_s"] for r in runs),
        "median_updates_per_s": statistics.median(r["updates_per_s"] for r in runs),
    }
    print(json.dumps({"progress": "ours_first_pass", **out["ours_first_pass"]}, default=str), file=sys.stderr)

    # 2./3. throughput at one gradient update per env step (SB3's default ratio): ours and SB3's
    #    DDPG with the same 64x64 networks, batch and warm-up (one batch on both sides, so the
    #    rate is that of training), interleaved round by round so that both see the same machine
    #    state; the ratio is the median of the per-round ratios. SB3's defaults ([400, 300]) and
    #    ours at our own ratio (1 update per vector step) are measured once.
    out.update(_throughput_rounds(quick_cfg, quick.comfort, args))
    print(json.dumps({"progress": "throughput", "ratio": out["ratio_env_steps_per_s_same_updates_per_env_step"]},
                     default=str), file=sys.stderr)

    # 4. SB3 time to a comfortable expert, with settings like ours (its best found here), capped
    cap = 90.0 if args.quick else 300.0
    sb3_seeds = 1 if args.quick else min(seeds, 3)
    ratio = max(1, round(quick_cfg.ddpg.num_envs / quick_cfg.ddpg.updates_per_step))  # our updates per env step
    sb3 = [_sb3_run(quick_cfg.env, total_steps=10**7, eval_every=quick_cfg.ddpg.eval_interval, time_cap_s=cap, seed=s,
                    tuned=True, comfort=quick.comfort, ddpg_cfg=quick_cfg.ddpg, train_freq=ratio) for s in range(sb3_seeds)]
    sb3_times = [r["first_pass_wall_s"] if r["passed"] else cap for r in sb3]
    out["sb3_first_pass"] = {"runs": sb3, "cap_s": cap, "passed": sum(r["passed"] for r in sb3), "of": len(sb3),
                             "median_first_pass_wall_s_or_cap": statistics.median(sb3_times),
                             "is_lower_bound": not all(r["passed"] for r in sb3)}

    # 4b. SB3 TD3 with its defaults (one env, [400, 300], N(0, 0.1) action noise), the same cap
    td3 = [_sb3_run(quick_cfg.env, total_steps=10**7, eval_every=quick_cfg.ddpg.eval_interval, time_cap_s=cap, seed=s,
                    tuned=False, comfort=quick.comfort, algo="td3") for s in range(sb3_seeds)]
    td3_times = [r["first_pass_wall_s"] if r["passed"] else cap for r in td3]
    out["sb3_td3_first_pass"] = {"runs": td3, "cap_s": cap, "passed": sum(r["passed"] for r in td3), "of": len(td3),
                                 "median_first_pass_wall_s_or_cap": statistics.median(td3_times),
                                 "is_lower_bound": not all(r["passed"] for r in td3)}

    m = out["ours_first_pass"]["median_first_pass_wall_s"]
    out["ratio_wall_time_to_first_expert"] = {
        "value": (out["sb3_first_pass"]["median_first_pass_wall_s_or_cap"] / m) if m else None,
        "is_lower_bound": out["sb3_first_pass"]["is_lower_bound"],
    }

    # 5. whole searches
    with tempfile.TemporaryDirectory() as tmp:
        s = train_experts(tmp, quick_cfg, comfort=quick.comfort, progress=False)
        out["search_quick"] = {k: s[k] for k in ("reached_k", "message", "k", "count", "attempts", "wall_s", "workers")}
        out["search_quick"]["max_abs_lat_acc_g"] = [e["max_abs_lat_acc_g"] for e in s["experts"]]
    if not args.quick:
        with tempfile.TemporaryDirectory() as tmp:
            s = train_experts(tmp, paper_cfg, comfort=paper.comfort, progress=False)
            out["search_paper"] = {k: s[k] for k in ("reached_k", "message", "k", "count", "attempts", "wall_s", "workers")}
            out["search_paper"]["max_abs_lat_acc_g"] = [e["max_abs_lat_acc_g"] for e in s["experts"]]
            out["search_paper"]["max_abs_lat_acc_proxy_g"] = [e["max_abs_lat_acc_proxy_g"] for e in s["experts"]]
    out["load_average_end"] = os.getloadavg()
    print(json.dumps(out, indent=2, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
