"""Comfort judged for any policy: drive the course with it, then the comfort test and every
comfort measure on each run (the numbers the shaped stage and the controls report).

    from comfort_irl.rollout import judge_policy
    report = judge_policy(model, EnvConfig(track="zcourse"), seeds=(0, 1, 2), out="runs/judged")

``policy`` is any callable raw observation batch (N, K·31) → steering (N, 1) in [-1, 1] (a saved
``agents.Policy``, a lambda), or an object with SB3's ``predict`` (its deterministic action is
used). ``comfort-irl judge --policy PATH`` does the same for a saved policy.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .comfort import START_TRANSIENT_S, ComfortConfig, comfort_test, max_abs_after
from .course import rollout_course

__all__ = ["judge_policy", "course_metrics", "as_policy"]


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def course_metrics(traj: Any, control_dt: float, threshold_g: float, measure: str, seed: int) -> dict[str, Any]:
    """The comfort test and measures of one course run (``traj``, a ``Trajectory``), as one record."""
    res = comfort_test(traj, threshold_g, measure)
    return {
        "seed": seed,
        "success": bool(res.success),
        "comfortable": bool(res.passed),
        "max_lat_acc_g": float(res.max_abs_lat_acc_g),
        "max_lat_acc_proxy_g": float(res.max_abs_lat_acc_proxy_g),
        "max_lat_acc_proxy_after_start_g": _finite_or_none(max_abs_after(traj.lat_acc_proxy_g, control_dt, START_TRANSIENT_S)),
        "distance_m": float(res.distance_m),
        "time_s": res.time_s,
        "reason": res.reason,
        # lateral jerk: the first difference of the physical a_y over one control step, unfiltered [g/s]
        "max_lat_jerk_g_s": _finite_or_none(float(np.max(np.abs(np.diff(traj.lat_acc_g)))) / control_dt
                                            if traj.num_steps > 1 else float("nan")),
        "rms_lat_acc_g": _finite_or_none(float(np.sqrt(np.mean(np.square(traj.lat_acc_g))))),
        # the comfort measures (measures.py); their max_lat_jerk_g_s is filtered, the one above is not
        "measures": res.measures,
    }


def as_policy(policy: Any) -> Callable[[np.ndarray], np.ndarray]:
    """``policy`` as obs batch → steering: a callable as it is, an SB3 model by its deterministic
    ``predict``; anything else is refused naming what was expected."""
    if hasattr(policy, "predict") and not hasattr(policy, "normalizer"):  # SB3 (a saved Policy is callable)
        return lambda obs: np.asarray(policy.predict(obs, deterministic=True)[0])
    if callable(policy):
        return policy
    raise TypeError(f"judge_policy: expected a callable obs -> steering or a model with predict(), got {type(policy).__name__}")


def _checked(policy: Callable[[np.ndarray], np.ndarray], obs_dim: int) -> Callable[[np.ndarray], np.ndarray]:
    """``policy``, which must answer an (N, obs_dim) batch with one steering value per car."""
    def checked(obs: np.ndarray) -> np.ndarray:
        a = np.asarray(policy(obs), dtype=np.float64)
        if a.size != obs.shape[0]:
            raise ValueError(f"judge_policy: the policy answered {obs.shape[0]} observation(s) of {obs_dim} values with "
                             f"an action of shape {a.shape}; expected one steering value per observation, shape ({obs.shape[0]}, 1)")
        return a.reshape(obs.shape[0], 1)

    return checked


def judge_policy(policy: Any, env_config: Any = None, *, seeds: Sequence[int] = (0,), steer_noise: float = 0.0,
                 comfort: ComfortConfig | None = None, out: str | Path | None = None) -> dict[str, Any]:
    """Drive ``policy`` down ``env_config``'s course once per seed (with ``steer_noise``, the
    half-width of uniform noise on its steering; 0: deterministic) and judge each run by the
    comfort test of ``comfort`` (default the paper's 0.3 g, physical). Returns the per-seed
    records (``course_metrics``: finished, comfortable, max |a_y| physical and proxy, jerk, the
    ISO 2631-1 W_d RMS and its band, ...) and counts; with ``out``, writes ``out/judge.json`` and a
    lateral-acceleration figure per seed and a map of the lines driven (``course_map.png``)."""
    from ..config import to_dict
    from ..io import write_json
    from ..sim.env import EnvConfig, observation_space

    env_config = EnvConfig() if env_config is None else env_config
    comfort = ComfortConfig() if comfort is None else comfort
    if not seeds:
        raise ValueError("judge_policy: no seeds given")
    if not (math.isfinite(steer_noise) and 0 <= steer_noise <= 1):
        raise ValueError(f"judge_policy: steer_noise {steer_noise!r}: expected a half-width in [0, 1]")
    obs_dim = observation_space(env_config.frames, env_config.frame_encoding).shape[0]
    normalizer = getattr(policy, "normalizer", None)
    if normalizer is not None and normalizer.dim != obs_dim:
        raise ValueError(f"judge_policy: the policy reads {normalizer.dim} observation values, the env gives {obs_dim} "
                         f"(env.frames = {env_config.frames}: {env_config.frames} x 31 sensors); judge it on the state it was "
                         f"trained on")
    drive = _checked(as_policy(policy), obs_dim)
    runs, trajs = [], []
    for seed in seeds:
        traj = rollout_course(drive, env_config, num_cars=1, seed=int(seed), steer_noise=steer_noise,
                              meta={"id": f"judge_seed{int(seed)}", "seed": int(seed)})[0]
        runs.append(course_metrics(traj, env_config.control_dt, comfort.threshold_g, comfort.measure, int(seed)))
        trajs.append(traj)
    result = {"env": to_dict(env_config), "comfort": to_dict(comfort), "steer_noise": steer_noise, "runs": runs,
              "finished": sum(r["success"] for r in runs), "comfortable": sum(r["comfortable"] for r in runs), "n": len(runs),
              "median_max_lat_acc_g": float(np.median([r["max_lat_acc_g"] for r in runs]))}
    if out is not None:
        from .figures import plot_lateral_acceleration

        out = Path(out)
        from ..sim.track import load_track
        from .figures import plot_course_map

        result["figures"] = [str(plot_lateral_acceleration([t], out / f"lateral_acceleration_seed{r['seed']}.png",
                                                            threshold_g=comfort.threshold_g, measure="both",
                                                            title=f"judged policy, seed {r['seed']}"))
                             for t, r in zip(trajs, runs)]
        result["figures"].append(str(plot_course_map(
            load_track(env_config.track), {"judged policy": {f"seed {r['seed']}": t for t, r in zip(trajs, runs)}},
            out / "course_map.png", threshold_g=comfort.threshold_g)))
        write_json(out / "judge.json", result)
    return result
