"""Data schemas shared by rollouts, datasets and analyses.

``Trajectory`` is one episode of one car as every stage sees it: the course evaluation of an
expert (comfort test), the expert/baseline trajectories of the datasets, and the evaluation of
shaped-reward policies all produce it.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..sim.observation import OBS_DIM

__all__ = ["Trajectory", "SchemaError"]


class SchemaError(ValueError):
    """Arrays do not have the shapes or values a schema requires; the message names the field."""


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """One episode of one car, T control steps.

    Fields (shapes):
      observations     (T+1, 31) float32  raw 31-sensor states s_0..s_T (SCR units)
      actions_policy   (T, 1)    float32  steering the policy chose, in [-1, 1]
      actions          (T, 1)    float32  steering applied after noise and clipping
      rewards          (T,)      float32  the env's reward for each step
      terminated       (T,)      bool     True only at the last step of a terminated episode
      truncated        (T,)      bool     True only at the last step of a truncated episode
      dist_raced       (T,)      float64  distRaced after each step [m]
      lat_acc_g        (T,)      float64  physical lateral acceleration a_y after each step [g]
      lat_acc_proxy_g  (T,)      float64  proxy Δ speedY / Δt after each step [g]
      success          bool               the end of the course was reached
      meta             dict               provenance: model id, noise level, seed, reward, ...
    """

    observations: np.ndarray
    actions_policy: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    dist_raced: np.ndarray
    lat_acc_g: np.ndarray
    lat_acc_proxy_g: np.ndarray
    success: bool
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        T = int(np.shape(self.actions)[0]) if np.ndim(self.actions) else -1
        where = f"Trajectory({self.meta.get('id', '?')})"
        checks = {
            "observations": (T + 1, OBS_DIM),
            "actions_policy": (T, 1),
            "actions": (T, 1),
            "rewards": (T,),
            "terminated": (T,),
            "truncated": (T,),
            "dist_raced": (T,),
            "lat_acc_g": (T,),
            "lat_acc_proxy_g": (T,),
        }
        for name, shape in checks.items():
            arr = getattr(self, name)
            if np.shape(arr) != shape:
                raise SchemaError(f"{where}.{name}: expected shape {shape}, got {np.shape(arr)}")
        if T < 1:
            raise SchemaError(f"{where}: an episode needs at least one step, got T={T}")
        if not np.all(np.isfinite(self.observations)):
            bad = np.argwhere(~np.isfinite(self.observations))[0]
            raise SchemaError(f"{where}.observations: non-finite value at step {bad[0]}, feature {bad[1]}")

    @property
    def num_steps(self) -> int:
        return int(self.actions.shape[0])

    @property
    def distance_m(self) -> float:
        return float(self.dist_raced[-1])

    @property
    def max_abs_lat_acc_g(self) -> float:
        return float(np.max(np.abs(self.lat_acc_g)))

    @property
    def max_abs_lat_acc_proxy_g(self) -> float:
        return float(np.max(np.abs(self.lat_acc_proxy_g)))
