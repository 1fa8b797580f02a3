"""Envs for the pipeline: the built-in simulator or SCR clients, chosen by ``EnvConfig.simulator``.

This is where the ``scr://`` choice is made, above both ``sim`` (the built-in simulator's envs)
and ``scr`` (the SCR client env): ``simulator = "builtin"`` gives ``sim.make_env`` /
``sim.make_vector_env``; ``simulator = "scr://HOST:PORT"`` gives ``scr.client_env``'s clients,
one car per port, with the same spaces, info keys and SAME_STEP autoreset. The trainers, the
data generation and the course rollout build their envs here.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from .. import sim

__all__ = ["make_env", "make_vector_env"]


def make_env(cfg: Any = None, render_mode: str | None = None) -> gym.Env:
    """One env of ``cfg`` (an ``EnvConfig``) with its time limit (``cfg.max_episode_steps``)."""
    cfg = cfg or sim.EnvConfig()
    if cfg.simulator != "builtin":  # EnvConfig allows only "builtin" and "scr://HOST:PORT"
        from ..scr.client_env import make_scr_env

        return make_scr_env(cfg.simulator, cfg)
    return sim.make_env(cfg, render_mode=render_mode)


def make_vector_env(cfg: Any = None, num_envs: int = 1, seed: int | None = None) -> gym.vector.VectorEnv:
    """``num_envs`` cars of ``cfg`` in one SAME_STEP vector env, reset with ``seed`` when given:
    one kernel call per step (built-in), or SCR clients on ports PORT, PORT+1, ..."""
    cfg = cfg or sim.EnvConfig()
    if cfg.simulator != "builtin":  # EnvConfig allows only "builtin" and "scr://HOST:PORT"
        from ..scr.client_env import make_scr_vector_env

        return make_scr_vector_env(cfg.simulator, cfg, num_envs=num_envs, seed=seed)
    return sim.make_vector_env(cfg, num_envs=num_envs, seed=seed)
