"""This project's env and expert dataset as the peers (imitation 1.0.1, gymnasium 0.29) see them.

Runs in the peers' pinned environment (``make peers-env``). Two thin pieces, both tested in
``test_peers.py``:

* ``PeerView``: a wrapper around the registered single env ``comfort_irl/ZCourse-v0`` (which
  imports and runs under gymnasium 0.29; its vector face needs gymnasium >= 1.0). Observations
  are the 31 sensors through the fixed ``ObsNormalizer.torcs()`` map every trainer of this
  project reads; the agent's action in [-1, 1] is steering times ``action_scale`` (default 0.1
  of the lock, the bound of the controls' plain DDPG), so every learner has the same action
  range and input scaling. Reward, episode ends and infos are the env's.
* ``expert_trajectories``: the run's expert Minari dataset read straight from its HDF5 file with
  h5py (minari 0.5.4, which wrote it, needs numpy >= 2; gymnasium 0.29's stack here has
  numpy 1.26), its 31-sensor frames built into K-frame states by ``sim.frames.stack_episode``
  (the function the env uses), as ``imitation.data.types.Trajectory`` in the wrapper's units.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import h5py
import numpy as np

import comfort_irl  # noqa: F401  (registers comfort_irl/ZCourse-v0)
from comfort_irl.config import from_dict
from comfort_irl.data.minari_io import find_datasets
from comfort_irl.rollout.normalization import ObsNormalizer
from comfort_irl.sim.env import ENV_ID, EnvConfig
from comfort_irl.sim.frames import stack_episode

DEFAULT_ACTION_SCALE = 0.1


class PeerView(gym.Wrapper):
    """Normalised observations, actions in units of ``action_scale`` (see the module docstring)."""

    def __init__(self, env: gym.Env, action_scale: float = DEFAULT_ACTION_SCALE):
        super().__init__(env)
        if not 0 < action_scale <= 1:
            raise ValueError(f"PeerView: action_scale must be in (0, 1], got {action_scale}")
        self.normalizer = state_normalizer(env.unwrapped.cfg)
        self.action_scale = float(action_scale)
        n = self.normalizer.dim
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self.normalizer(obs), info

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(1), -1.0, 1.0) * self.action_scale
        obs, reward, terminated, truncated, info = self.env.step(a)
        return self.normalizer(obs), reward, terminated, truncated, info


def state_normalizer(cfg: EnvConfig) -> ObsNormalizer:
    """The fixed TORCS scales for the env's K-frame state (what the project's DDPG reads)."""
    return ObsNormalizer.torcs(frames=cfg.frames, encoding=cfg.frame_encoding)


def run_env_config(run: str | Path) -> EnvConfig:
    """The run's env configuration (``RUN/config.json`` section ``env``)."""
    path = Path(run) / "config.json"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no run configuration (expected a comfort-irl run directory)")
    return from_dict(EnvConfig, json.loads(path.read_text())["env"], source=f"{path}:env")


def make_env(cfg: EnvConfig, action_scale: float = DEFAULT_ACTION_SCALE) -> gym.Env:
    """``gym.make`` of the registered env (time limit ``cfg.max_episode_steps``) inside ``PeerView``."""
    return PeerView(gym.make(ENV_ID, cfg=cfg, max_episode_steps=cfg.max_episode_steps), action_scale)


def expert_trajectories(run: str | Path, action_scale: float = DEFAULT_ACTION_SCALE, cls: str = "expert") -> list:
    """The run's ``cls`` episodes as imitation Trajectories (normalised obs, actions / scale)."""
    from imitation.data.types import Trajectory

    found = find_datasets(Path(run) / "datasets")
    if cls not in found:
        raise FileNotFoundError(f"{Path(run) / 'datasets'}: no {cls} dataset (run `comfort-irl generate --run {run}`)")
    path = found[cls][1] / "data" / "main_data.hdf5"
    cfg = run_env_config(run)
    norm, sensors = state_normalizer(cfg), ObsNormalizer.torcs().dim
    out = []
    with h5py.File(path, "r") as f:
        for name in sorted(f, key=lambda k: int(k.split("_")[-1])):
            ep = f[name]
            obs = np.asarray(ep["observations"], dtype=np.float32)
            acts = np.asarray(ep["actions"], dtype=np.float32)
            if obs.ndim != 2 or obs.shape[1] != sensors or acts.shape != (obs.shape[0] - 1, 1):
                raise ValueError(f"{path}:{name}: observations {obs.shape} / actions {acts.shape}; "
                                 f"expected (T+1, {sensors}) / (T, 1)")
            obs = stack_episode(obs, cfg.frames, cfg.frame_encoding)
            scaled = acts / action_scale
            if np.any(np.abs(scaled) > 1.0 + 1e-6):
                raise ValueError(f"{path}:{name}: steering up to {np.abs(acts).max():.3f} exceeds the peers' "
                                 f"action bound {action_scale}")
            terminal = bool(np.asarray(ep["terminations"])[-1] or np.asarray(ep["truncations"])[-1])
            out.append(Trajectory(obs=norm(obs), acts=np.clip(scaled, -1, 1), infos=None, terminal=terminal))
    return out


def info(run: str | Path) -> dict[str, Any]:
    trajs = expert_trajectories(run)
    return {"episodes": len(trajs), "transitions": int(sum(len(t.acts) for t in trajs))}
