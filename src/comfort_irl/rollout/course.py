"""The course rollout used by every stage.

``rollout_course`` drives ``num_cars`` cars down the course in one vector env (all cars are
stepped by one call), adds uniform (or Gaussian) noise to the policy's steering as in the
paper's §IV-B (a' = clip(a + U(-w, w), -1, 1)), white or with a correlation time
(``noise.py``), and returns one :class:`Trajectory` per car.
Each car is recorded up to its FIRST episode end only; what the SAME_STEP autoreset starts
afterwards is never mixed into its data. The true final observation comes from
``info["final_obs"]``.

A deterministic evaluation is ``rollout_course(policy, env_config, steer_noise=0.0)``;
``evaluate_policy`` adds the comfort test (``comfort.py``) to it.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np

from ..sim.frames import current_frame
from ..vector import info_array, true_next_obs
from .comfort import ComfortConfig, ComfortResult, Measure, comfort_test
from .noise import SteeringNoise, check_noise_process, steering_noise
from .schema import Trajectory

__all__ = ["rollout_course", "steering_noise", "evaluate_policy"]


def rollout_course(
    policy: Callable[[np.ndarray], np.ndarray],
    env_config: Any,
    *,
    num_cars: int = 1,
    seed: int = 0,
    steer_noise: float = 0.0,
    noise_distribution: str = "uniform",
    noise_process: str = "white",
    noise_time_s: float = 0.5,
    meta: Mapping[str, Any] | None = None,
    max_steps: int | None = None,
    comfort_info: bool = True,
) -> list[Trajectory]:
    """Drive ``num_cars`` cars down the course once and return their trajectories.

    policy: any callable raw obs batch (N, K·31: the env's ``frames``) → steering (N, 1) or (N,) in [-1, 1];
      the trajectory records the present frame (N, 31) of each step.
    env_config: a ``comfort_irl.sim.EnvConfig`` (or an already built SAME_STEP vector env with
      ``num_envs == num_cars``, which is reset with ``seed`` and left open).
    steer_noise: half-width w of the uniform noise a' = clip(a + U(-w, w), -1, 1) (paper:
      0.01 expert, 0.2 baseline); with ``noise_distribution="gaussian"`` the standard deviation.
    noise_process: "white" (the paper's: a fresh draw every control step), "hold" (one draw
      held for ``noise_time_s``, round(T / control_dt) steps, then a fresh one) or "ou" (an
      Ornstein–Uhlenbeck process of time constant ``noise_time_s``, stationary from the first
      step, of the law's standard deviation); ``noise.py`` defines them. hold and ou need the
      env's control step (``env_config.control_dt``); each rollout starts them afresh.
    noise_time_s: T [s], the correlation time of hold and ou (> 0; white ignores it).
    seed: seeds the env reset and the noise generator; car i's meta records ``seed`` and ``car``.
    max_steps: safety cap on vector steps (default: the env's time limit + 1, or 10⁶).
    comfort_info: False never reads the env's lateral-acceleration infos (the trajectory's a_y
      columns are NaN): an evaluation that must not see the comfort measure.

    Each car is recorded to its first episode end; its meta holds the given ``meta`` plus
    steer_noise, noise_distribution, noise_process, noise_time_s (None for white), seed, car,
    control_dt_s (if the env config has one).
    """
    if num_cars < 1:
        raise ValueError(f"rollout_course: num_cars must be >= 1, got {num_cars}")
    steering_noise(np.random.default_rng(0), (0,), steer_noise, noise_distribution)  # validates
    check_noise_process(noise_process, noise_time_s)
    own_env = not hasattr(env_config, "step")
    if own_env:
        from .envs import make_vector_env  # the built-in simulator or SCR clients, by env_config.simulator

        venv = make_vector_env(env_config, num_envs=num_cars, seed=seed)
    else:
        venv = env_config
        if venv.num_envs != num_cars:
            raise ValueError(f"rollout_course: the vector env has {venv.num_envs} cars, num_cars is {num_cars}")
    try:
        # an SCR server that died and came back mid-run ends its car's episode as truncated
        # (info["scr_reconnected"], scr.client_env): that run says nothing about the policy, so
        # the whole rollout is driven again with the same seed, up to REDRIVES times
        for _ in range(REDRIVES + 1):
            trajs, reconnected = _rollout(policy, venv, env_config if own_env else None, num_cars, seed, steer_noise,
                                          noise_distribution, dict(meta or {}), max_steps, comfort_info,
                                          noise_process, noise_time_s)
            if not reconnected:
                return trajs
        raise RuntimeError(f"rollout_course: the SCR server went silent and came back in each of {REDRIVES + 1} runs")
    finally:
        if own_env:
            venv.close()


REDRIVES = 3  # rollouts driven again after an SCR reconnection interrupted one


def _control_dt(env_config: Any, venv: Any) -> float | None:
    for obj in (env_config, getattr(venv, "config", None), getattr(venv, "cfg", None)):
        if obj is None:
            continue
        for name in ("control_dt", "control_dt_s", "dt", "control_step"):
            val = getattr(obj, name, None)
            if isinstance(val, (int, float)) and not isinstance(val, bool):
                return float(val)
    return None


def _rollout(policy, venv, env_config, n, seed, width, distribution, meta, max_steps, comfort_info=True,
             process="white", time_s=0.5) -> tuple[list[Trajectory], bool]:
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EED]))
    noise = SteeringNoise(rng, n, width, distribution, process, time_s, _control_dt(env_config, venv))
    obs, _ = venv.reset(seed=int(seed))
    obs = np.asarray(obs, dtype=np.float32)
    if max_steps is None:
        # the env's own limit first: gym.make_vec keeps the registered spec's (EnvConfig's default,
        # 2500 steps) even when the env was made with a longer one (a long course in transfer)
        limit = getattr(venv, "max_episode_steps", None) or getattr(getattr(venv, "spec", None), "max_episode_steps", None)
        max_steps = int(limit) + 1 if limit else 1_000_000
    active = np.ones(n, dtype=bool)
    length = np.zeros(n, dtype=np.int64)
    success = np.zeros(n, dtype=bool)
    cols: dict[str, list[np.ndarray]] = {k: [] for k in (
        "obs", "a_pol", "a", "r", "term", "trunc", "dist", "lat", "proxy")}
    # a trajectory records the present 31-sensor frame; a K-frame state is rebuilt from them
    # (sim.frames.stack_episode), so one recording serves every EnvConfig.frames
    last_obs = np.zeros_like(current_frame(obs))
    reconnected = False
    for _ in range(max_steps):
        a_pol = np.asarray(policy(obs), dtype=np.float64).reshape(n, 1)
        a = np.clip(a_pol + noise(), -1.0, 1.0)
        next_obs, reward, term, trunc, info = venv.step(a.astype(np.float32))
        term = np.asarray(term, dtype=bool)
        trunc = np.asarray(trunc, dtype=bool)
        ended = term | trunc
        true_next = true_next_obs(info, np.asarray(next_obs), ended)
        cols["obs"].append(current_frame(obs))
        cols["a_pol"].append(a_pol.astype(np.float32))
        cols["a"].append(a.astype(np.float32))
        cols["r"].append(np.asarray(reward, dtype=np.float32).reshape(n))
        cols["term"].append(term)
        cols["trunc"].append(trunc)
        cols["dist"].append(info_array(info, "distRaced", n, ended))
        cols["lat"].append(info_array(info, "lat_acc_g", n, ended) if comfort_info else np.full(n, np.nan))
        cols["proxy"].append(info_array(info, "lat_acc_proxy_g", n, ended) if comfort_info else np.full(n, np.nan))
        step_success = info_array(info, "success", n, ended, default=0.0) > 0.5
        newly = active & ended
        reconnected |= bool((info_array(info, "scr_reconnected", n, ended, default=0.0)[newly] > 0.5).any())
        success[newly] = step_success[newly]
        last_obs[newly] = current_frame(true_next)[newly]
        length[active] += 1
        active &= ~ended
        obs = np.asarray(next_obs, dtype=np.float32)
        if not active.any():
            break
    else:
        raise RuntimeError(f"rollout_course: {int(active.sum())} car(s) still driving after {max_steps} steps")
    stacked = {k: np.stack(v, axis=0) for k, v in cols.items()}  # (T_max, n, ...)
    dt = _control_dt(env_config, venv)
    trajs = []
    for i in range(n):
        T = int(length[i])
        car_meta = dict(meta)
        car_meta.update(steer_noise=float(width), noise_distribution=distribution, noise_process=process,
                        noise_time_s=None if process == "white" else float(time_s), seed=int(seed), car=i)
        if dt is not None:
            car_meta["control_dt_s"] = dt
        if "id" not in car_meta:
            car_meta["id"] = f"seed{seed}_car{i}"
        elif n > 1:
            car_meta["id"] = f"{car_meta['id']}_car{i}"
        observations = np.concatenate([stacked["obs"][:T, i], last_obs[i][None]], axis=0)
        trajs.append(Trajectory(
            observations=observations.astype(np.float32),
            actions_policy=stacked["a_pol"][:T, i],
            actions=stacked["a"][:T, i],
            rewards=stacked["r"][:T, i],
            terminated=stacked["term"][:T, i],
            truncated=stacked["trunc"][:T, i],
            dist_raced=stacked["dist"][:T, i],
            lat_acc_g=stacked["lat"][:T, i],
            lat_acc_proxy_g=stacked["proxy"][:T, i],
            success=bool(success[i]),
            meta=car_meta,
        ))
    return trajs, reconnected


def evaluate_policy(
    policy: Callable[[np.ndarray], np.ndarray],
    env_config: Any,
    *,
    seed: int = 0,
    threshold_g: float = ComfortConfig.threshold_g,
    measure: Measure = ComfortConfig.measure,
) -> tuple[ComfortResult, Trajectory]:
    """Deterministic evaluation: one noise-free course run, then the comfort test."""
    traj = rollout_course(policy, env_config, num_cars=1, seed=seed, steer_noise=0.0)[0]
    return comfort_test(traj, threshold_g=threshold_g, measure=measure), traj
