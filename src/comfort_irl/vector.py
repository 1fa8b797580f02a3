"""Helpers for Gymnasium vector envs with SAME_STEP autoreset, shared by every consumer."""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

__all__ = ["true_next_obs", "info_array"]


def true_next_obs(info: Mapping[str, Any], next_obs: np.ndarray, ended: np.ndarray) -> np.ndarray:
    """The real s′ of each car's transition: with SAME_STEP autoreset the returned observation
    of an ended episode is already the next episode's first, and the last one is
    ``info["final_obs"][i]`` (masked by ``info["_final_obs"]`` when present)."""
    out = np.array(next_obs, dtype=np.float32, copy=True)
    ended = np.asarray(ended, dtype=bool)
    if ended.any():
        if "final_obs" not in info:
            raise KeyError("vector env: an episode ended but info has no 'final_obs' (SAME_STEP autoreset expected)")
        fo = info["final_obs"]
        for i in np.flatnonzero(np.asarray(info.get("_final_obs", ended), dtype=bool)):
            out[i] = np.asarray(fo[i], dtype=np.float32)
    return out


def info_array(info: Mapping[str, Any], key: str, n: int, ended: np.ndarray, default: float = np.nan) -> np.ndarray:
    """``info[key]`` as a new (n,) float64 array, taking ended cars' values from ``final_info``.

    Gymnasium's SAME_STEP vector envs put the reset episode's info at the top level for cars
    that just ended and the step's own info in ``info["final_info"]``; a vector env that keeps
    the step's values at the top level works too (``final_info`` then simply lacks the key).
    A key that is in neither gives ``default``.
    """
    val = info.get(key)
    if val is None:
        out = np.full(n, default, dtype=np.float64)
    else:
        out = np.array(val, dtype=np.float64)  # a copy: envs may reuse their info arrays
        if out.shape != (n,):
            out = np.array(np.broadcast_to(out, (n,)))
    fin = info.get("final_info")
    if isinstance(fin, Mapping) and key in fin and ended.any():
        fval = np.asarray(fin[key], dtype=np.float64)
        mask = np.asarray(fin.get("_" + key, ended), dtype=bool) & ended
        out[mask] = fval[mask]
    return out
