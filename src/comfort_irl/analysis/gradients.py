"""Gradient analysis of the state-cost network, ∂q̃(s)/∂s per sensor (paper §V-B, Fig. 8).

The gradients are taken with respect to the *raw* 31-sensor states (SCR units), as the
reward model's ``state_cost_gradient`` returns them, so their sizes are in 1/unit of each
sensor and are not comparable across sensors with different units; the table therefore also
gives ``mean_abs_times_std`` (mean |∂q̃/∂s_i| times the spread of s_i in the data: the change
of q̃ for a one-standard-deviation change of the sensor), and ranks by it when states are
given. The paper reads the signs: speedZ and track10 positive, track9 and track11–19 negative
(``PAPER_SIGNS``); ``compare_with_paper`` says where a run agrees.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..sim.frames import frame_sensor_names
from ..sim.observation import OBS_DIM, SENSOR_NAMES

__all__ = [
    "PAPER_SIGNS",
    "state_cost_gradients",
    "gradient_table",
    "compare_with_paper",
    "plot_gradient_histograms",
]

PAPER_SIGNS: dict[str, int] = {
    "speedZ": +1,
    "track10": +1,
    "track9": -1,
    **{f"track{i}": -1 for i in range(11, 20)},
}
"""The paper's reading of Fig. 8: +1 gradient mostly positive, −1 mostly negative."""


def _as_numpy(x: Any) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def _gradients(model: Any, states: np.ndarray, batch: int) -> np.ndarray:
    if hasattr(model, "eval"):
        model.eval()  # dropout off: the gradient of the deterministic network (paper §V-B)
    out = []
    for i in range(0, states.shape[0], batch):
        g = _as_numpy(model.state_cost_gradient(states[i : i + batch]))
        n = min(batch, states.shape[0] - i)
        if g.shape != (n, states.shape[1]):
            raise ValueError(f"model.state_cost_gradient: expected shape ({n}, {states.shape[1]}), got {g.shape}")
        out.append(g)
    return np.concatenate(out) if out else np.zeros((0, states.shape[1]))


def state_cost_gradients(
    model: Any,
    states: Any,
    *,
    batch: int = 65536,
    rank_by: str | None = None,
    frame_encoding: str = "stack",
) -> dict[str, Any]:
    """∂q̃(s)/∂s for every state, summarised per sensor and set beside the paper's reading.

    A K-frame state (``sim.frames``; ``frame_encoding`` says how its older blocks are given) has
    K·31 rows, named by ``frames.frame_sensor_names``; the paper's reading is compared with the
    present frame's, which carry the sensors' own names.

    model: has ``state_cost_gradient(states) -> (N, 31)`` on raw states (``comfort_irl.irl.
      RewardModel``); put in evaluation mode first if it has ``eval()``.
    states: (N, 31) raw states, e.g. ``IRLArrays.s`` (all expert and baseline states).
    rank_by: table column to rank by (descending); default ``mean_abs_times_std``.

    Returns ``{"gradients": (N, 31) array, "table": [per-sensor rows, ranked],
    "paper_comparison": compare_with_paper(...)}``.
    """
    s = np.asarray(states, dtype=np.float32)
    if s.ndim != 2 or s.shape[1] % OBS_DIM or s.shape[1] == 0:
        raise ValueError(f"states: expected shape (N, K·{OBS_DIM}), got {s.shape}")
    if s.shape[0] == 0:
        raise ValueError("states: no states given")
    grads = _gradients(model, s, batch)
    names = frame_sensor_names(s.shape[1] // OBS_DIM, frame_encoding)
    table = gradient_table(grads, states=s, names=names, rank_by=rank_by or "mean_abs_times_std")
    return {"gradients": grads, "table": table, "paper_comparison": compare_with_paper(table)}


def gradient_table(
    grads: Any,
    *,
    states: Any | None = None,
    names: Sequence[str] = SENSOR_NAMES,
    rank_by: str = "mean_abs",
) -> list[dict[str, Any]]:
    """Per-sensor rows: name, index, mean, median, std, share_positive (fraction > 0),
    share_negative, mean_abs and, with ``states``, state_std and mean_abs_times_std; sorted by
    ``rank_by`` (descending) with a 1-based ``rank``."""
    g = np.asarray(grads, dtype=np.float64)
    if g.ndim != 2 or g.shape[1] != len(names):
        raise ValueError(f"grads: expected shape (N, {len(names)}), got {g.shape}")
    std_s = np.std(np.asarray(states, dtype=np.float64), axis=0) if states is not None else None
    rows = []
    for i, name in enumerate(names):
        col = g[:, i]
        row = {
            "sensor": name,
            "index": i,
            "mean": float(np.mean(col)),
            "median": float(np.median(col)),
            "std": float(np.std(col)),
            "share_positive": float(np.mean(col > 0)),
            "share_negative": float(np.mean(col < 0)),
            "mean_abs": float(np.mean(np.abs(col))),
        }
        if std_s is not None:
            row["state_std"] = float(std_s[i])
            row["mean_abs_times_std"] = float(row["mean_abs"] * std_s[i])
        rows.append(row)
    if rank_by not in rows[0]:
        raise ValueError(f"rank_by: {rank_by!r} is not a column of the table ({sorted(rows[0])})")
    rows.sort(key=lambda r: (-r[rank_by], r["index"]))
    for k, r in enumerate(rows, start=1):
        r["rank"] = k
    return rows


def _sign(row: dict[str, Any]) -> int:
    """Observed sign of a sensor: the sign of the majority of its gradients (0 if no majority)."""
    if row["share_positive"] > 0.5:
        return +1
    if row["share_negative"] > 0.5:
        return -1
    return 0


def compare_with_paper(table: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Each sensor the paper reads (``PAPER_SIGNS``) with the sign observed here (the majority
    sign of its gradients) and whether they agree; plus the agreeing count and a sentence."""
    by_name = {r["sensor"]: r for r in table}
    rows = []
    for name, want in PAPER_SIGNS.items():
        r = by_name[name]
        got = _sign(r)
        rows.append({
            "sensor": name,
            "paper_sign": "+" if want > 0 else "-",
            "observed_sign": {1: "+", -1: "-", 0: "mixed"}[got],
            "share_positive": r["share_positive"],
            "median": r["median"],
            "agrees": got == want,
        })
    agree = [r["sensor"] for r in rows if r["agrees"]]
    disagree = [r["sensor"] for r in rows if not r["agrees"]]
    text = f"agrees with the paper's reading on {len(agree)} of {len(rows)} sensors"
    if disagree:
        text += f"; differs on {', '.join(disagree)}"
    return {"sensors": rows, "agree": agree, "disagree": disagree,
            "num_agree": len(agree), "num_compared": len(rows), "summary": text}


def plot_gradient_histograms(
    grads: Any,
    out_path: str | Path,
    *,
    names: Sequence[str] = SENSOR_NAMES,
    bins: int = 40,
    title: str | None = "∂q̃(s)/∂s per sensor (paper Fig. 8)",
) -> Path:
    """One small histogram per sensor of the gradients (N, 31), in a 6-column grid, with a line
    at zero; the paper's positively read sensors are titled in blue, negatively read in red.
    Written atomically; returns the path."""
    from ..rollout.figures import pyplot, save_figure

    g = np.asarray(grads, dtype=np.float64)
    if g.ndim != 2 or g.shape[1] != len(names):
        raise ValueError(f"grads: expected shape (N, {len(names)}), got {g.shape}")
    plt = pyplot()
    ncol = 6
    nrow = -(-len(names) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(2.2 * ncol, 1.6 * nrow), squeeze=False)
    for i, ax in enumerate(axes.ravel()):
        if i >= len(names):
            ax.axis("off")
            continue
        col = g[:, i][np.isfinite(g[:, i])]
        lo, hi = (np.percentile(col, [0.5, 99.5]) if col.size else (-1.0, 1.0))
        if not hi > lo:
            lo, hi = lo - 1e-9 - abs(lo) * 0.1, hi + 1e-9 + abs(hi) * 0.1
        ax.hist(np.clip(col, lo, hi), bins=bins, range=(lo, hi), color="0.35")
        ax.axvline(0.0, color="k", lw=0.6)
        sign = PAPER_SIGNS.get(names[i], 0)
        ax.set_title(names[i], fontsize=8, color={1: "tab:blue", -1: "tab:red", 0: "k"}[sign])
        ax.tick_params(labelsize=5)
        ax.set_yticks([])
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, out_path, dpi=110)
