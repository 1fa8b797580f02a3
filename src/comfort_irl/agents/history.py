"""Learning curves of a DDPG run: ``TrainingHistory`` (episode and evaluation rows, summary, CSV)
and the per-car episode accumulators that fill it."""

from __future__ import annotations

import csv
import dataclasses
import io
from pathlib import Path
from typing import Any

import numpy as np

from ..io import atomic_write_text

__all__ = ["TrainingHistory", "CURVE_COLUMNS", "EpisodeStats"]

CURVE_COLUMNS = (
    "kind", "env_steps", "updates", "wall_s", "episode_return", "env_return", "length", "success",
    "terminated", "max_abs_lat_acc_g", "max_abs_lat_acc_proxy_g", "distance_m", "passed", "critic_loss", "actor_loss",
)


@dataclasses.dataclass
class TrainingHistory:
    """Learning curves and a summary of one ``train_ddpg`` run.

    episodes: one row per finished training episode (env steps and updates so far, wall time,
      return under the training reward and under the env's reward, length, success, max |a_y|
      both measures [g], distance [m]); evals: one row per deterministic evaluation (its
      metrics, e.g. passed, max |a_y|, and the critic and actor losses on the newest replay rows);
      summary: totals, rates, why training stopped.
    """

    episodes: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    evals: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    summary: dict[str, Any] = dataclasses.field(default_factory=dict)

    def to_csv_text(self) -> str:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=CURVE_COLUMNS, extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        rows = [dict(r, kind="episode") for r in self.episodes] + [dict(r, kind="eval") for r in self.evals]
        rows.sort(key=lambda r: (r.get("env_steps", 0), r["kind"]))
        for r in rows:
            writer.writerow({k: _fmt(r.get(k, "")) for k in CURVE_COLUMNS})
        return buf.getvalue()

    def to_csv(self, path: str | Path) -> Path:
        """Write episode and evaluation rows (``kind`` column) as one CSV, atomically."""
        return atomic_write_text(path, self.to_csv_text())

    @property
    def last_eval(self) -> dict[str, Any] | None:
        return self.evals[-1] if self.evals else None


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return f"{v:.6g}"
    return v


class EpisodeStats:
    """Running per-car episode accumulators, vectorised over the N cars."""

    def __init__(self, n: int):
        self.n = n
        self.reset()

    def reset(self) -> None:
        n = self.n
        self.ret = np.zeros(n)
        self.env_ret = np.zeros(n)
        self.length = np.zeros(n, dtype=np.int64)
        self.max_lat = np.full(n, np.nan)  # np.fmax keeps NaN only while every value read is NaN
        self.max_proxy = np.full(n, np.nan)
        self.dist = np.zeros(n)

    def step(self, r, r_env, lat, proxy, dist) -> None:
        self.ret += r
        self.env_ret += r_env
        self.length += 1
        self.max_lat = np.fmax(self.max_lat, np.abs(lat))
        self.max_proxy = np.fmax(self.max_proxy, np.abs(proxy))
        self.dist = np.where(np.isfinite(dist), dist, self.dist)

    def finish(self, ended, term, success, env_steps: int, updates: int, wall: float) -> list[dict[str, Any]]:
        """The curve rows of the cars whose episode ``ended`` (then zeroed for their next episode)."""
        rows = []
        for i in np.flatnonzero(ended):
            rows.append({
                "env_steps": env_steps, "updates": updates, "wall_s": wall,
                "car": int(i), "episode_return": float(self.ret[i]), "env_return": float(self.env_ret[i]),
                "length": int(self.length[i]), "success": bool(success[i]), "terminated": bool(term[i]),
                "max_abs_lat_acc_g": float(self.max_lat[i]), "max_abs_lat_acc_proxy_g": float(self.max_proxy[i]),
                "distance_m": float(self.dist[i]),
            })
        for arr in (self.ret, self.env_ret, self.length, self.dist):
            arr[ended] = 0
        self.max_lat[ended] = np.nan
        self.max_proxy[ended] = np.nan
        return rows
