"""Experiment (issue 12): does a 32nd sensor carrying the last steering command let LogReg-IRL's
state cost see steering smoothness, and the plain DDPG on it drive comfortably?

q̃(s) is a function of one state. Among the 31 sensors nothing shows how hard the car is
steering. Here every state gets the steering applied in the step before it (a_{t−1}, 0 at the
start), taken from the datasets' recorded actions. LogReg-IRL is retrained on those 32-feature
states with the run's IRL settings, and a plain DDPG is trained on the env with the same feature
appended, no oracle (the first evaluation that finishes the course). It is judged by the comfort
test. The learned 31-sensor reward under the same trainer is run beside it. Prints JSON.

    python benchmarks/last_steer.py --run runs/paper --seeds 900,901,902,903,904
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time
from pathlib import Path

import numpy as np


def _vector_env_base():
    import gymnasium as gym

    return gym.vector.VectorEnv


class LastSteerVectorEnv(_vector_env_base()):
    """A SAME_STEP vector env with the last applied steering appended to every observation
    (0 after a reset); ``final_obs`` of an ended car carries the action of its last step."""

    def __init__(self, venv):
        import gymnasium as gym

        self._venv = venv
        self.num_envs = venv.num_envs
        low = np.r_[venv.single_observation_space.low, -1.0].astype(np.float32)
        high = np.r_[venv.single_observation_space.high, 1.0].astype(np.float32)
        self.single_observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.single_action_space = venv.single_action_space
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = venv.action_space
        self.metadata = venv.metadata
        self.cfg = getattr(venv, "cfg", None)
        self._last = np.zeros(self.num_envs, dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        obs, info = self._venv.reset(seed=seed, options=options)
        self._last[:] = 0.0
        return np.c_[obs, self._last].astype(np.float32), info

    def step(self, action):
        a = np.asarray(action, dtype=np.float32).reshape(self.num_envs)
        obs, r, term, trunc, info = self._venv.step(action)
        ended = np.asarray(term, bool) | np.asarray(trunc, bool)
        info = dict(info)
        if ended.any() and "final_obs" in info:
            fo = np.array(info["final_obs"], dtype=object)
            for i in np.flatnonzero(ended):
                fo[i] = np.r_[np.asarray(fo[i], dtype=np.float32), a[i]].astype(np.float32)
            info["final_obs"] = fo
        self._last = np.where(ended, 0.0, a).astype(np.float32)
        return np.c_[obs, self._last].astype(np.float32), r, term, trunc, info

    def close(self):
        self._venv.close()


def drive(policy, venv, seed: int, comfort: bool):
    """One deterministic course run of a 1-car env: (observations, terminated, success, a_y, proxy).
    With ``comfort`` False the a_y infos are never read."""
    from types import SimpleNamespace

    from comfort_irl.vector import info_array, true_next_obs

    obs, _ = venv.reset(seed=seed)
    rows, lat, proxy, term = [obs[0]], [], [], []
    while True:
        nxt, _, te, tr, info = venv.step(np.asarray(policy(obs), dtype=np.float32).reshape(1, 1))
        ended = np.asarray(te, bool) | np.asarray(tr, bool)
        rows.append(true_next_obs(info, nxt, ended)[0])
        term.append(bool(np.asarray(te)[0]))
        if comfort:
            lat.append(info_array(info, "lat_acc_g", 1, ended)[0])
            proxy.append(info_array(info, "lat_acc_proxy_g", 1, ended)[0])
        if ended[0]:
            success = bool(info_array(info, "success", 1, ended, default=0.0)[0] > 0.5)
            dist = float(info_array(info, "distRaced", 1, ended)[0])
            break
        obs = nxt
    return SimpleNamespace(observations=np.asarray(rows), terminated=np.asarray(term), success=success,
                           lat_acc_g=np.asarray(lat), lat_acc_proxy_g=np.asarray(proxy), distance_m=dist)


def augmented_pairs(run: Path, cls: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(s, s′, episode) with the last applied steering appended, from a class's dataset."""
    from comfort_irl.data.loader import read_trajectories

    s, sn, g = [], [], []
    for k, t in enumerate(read_trajectories(run, cls)):
        prev = np.r_[0.0, np.asarray(t.actions, dtype=np.float64)[:, 0]].astype(np.float32)  # a_{t-1} for t = 0..T
        aug = np.c_[t.observations, prev]
        s.append(aug[:-1])
        sn.append(aug[1:])
        g.append(np.full(len(aug) - 1, k))
    return np.concatenate(s), np.concatenate(sn), np.concatenate(g)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True)
    ap.add_argument("--seeds", default="900,901,902,903,904")
    ap.add_argument("--action-scale", type=float, default=None, help="plain trainer's bound (default: the controls')")
    args = ap.parse_args()

    import torch

    from comfort_irl.agents.ddpg import train_ddpg
    from comfort_irl.irl import train_logreg_irl
    from comfort_irl.pipeline.config import load_run_config
    from comfort_irl.pipeline.shaped import trainer_config
    from comfort_irl.pipeline.rewards import TrainingReward
    from comfort_irl.sim import make_vector_env

    torch.set_num_threads(1)
    run = Path(args.run)
    cfg = load_run_config(run)
    es, esn, eg = augmented_pairs(run, "expert")
    bs, bsn, bg = augmented_pairs(run, "baseline")
    t0 = time.perf_counter()
    model, hist = train_logreg_irl(es, esn, bs, bsn, cfg.irl, progress=False, expert_groups=eg, baseline_groups=bg)
    irl_s = time.perf_counter() - t0
    out = run / "experiments" / "last_steer"
    model.save(out / "reward_model")
    grad = model.state_cost_gradient(np.concatenate([es, bs]))[:, -1]
    bound = args.action_scale if args.action_scale is not None else cfg.shaped.plain_action_scale
    ddpg = trainer_config("plain", cfg.shaped.ddpg, bound)
    reward = TrainingReward("learned_last_steer", "kai", model.transition_reward, 1.0)
    cells = []
    for seed in [int(s) for s in args.seeds.split(",")]:
        def make(n, s=seed):
            return LastSteerVectorEnv(make_vector_env(cfg.env, num_envs=n, seed=s))

        first = {}

        def evaluator(policy, s=seed):
            venv = make(1)
            try:
                traj = drive(policy, venv, s, comfort=False)
            finally:
                venv.close()
            if traj.success and "policy" not in first:
                first.update(policy=policy)
            return {"success": bool(traj.success), "passed": bool(traj.success), "course_return": reward.course_return(traj)}

        torch.manual_seed(seed)
        venv = make(ddpg.num_envs)
        t1 = time.perf_counter()
        policy, history = train_ddpg(venv, ddpg, reward=model.transition_reward, seed=seed, progress=False,
                                     evaluator=evaluator, comfort_info=False)
        venv.close()
        chosen = first.get("policy", policy)
        judge_env = make(1)
        traj = drive(chosen, judge_env, seed, comfort=True)
        judge_env.close()
        phys, prox = float(np.max(np.abs(traj.lat_acc_g))), float(np.max(np.abs(traj.lat_acc_proxy_g)))
        cells.append({"seed": seed, "finished": traj.success, "distance_m": traj.distance_m,
                      "comfortable": bool(traj.success and phys < cfg.comfort.threshold_g),
                      "max_lat_acc_g": phys, "max_lat_acc_proxy_g": prox,
                      "env_steps": history.summary["env_steps"], "train_wall_s": round(time.perf_counter() - t1, 1)})
    print(json.dumps({
        "run": str(run), "irl_wall_s": round(irl_s, 1), "plain_action_scale": bound,
        "transitions": {"expert": len(es), "baseline": len(bs)},
        "dq_d_last_steer": {"mean": float(grad.mean()), "mean_abs": float(np.abs(grad).mean()),
                            "share_positive": float((grad > 0).mean())},
        "cells": cells,
        "comfortable": sum(c["comfortable"] for c in cells), "n": len(cells),
        "median_max_lat_acc_g": statistics.median(c["max_lat_acc_g"] for c in cells),
        "median_max_lat_acc_proxy_g": statistics.median(c["max_lat_acc_proxy_g"] for c in cells),
    }, indent=1))


if __name__ == "__main__":
    main()
