"""The course run as a figure: lateral acceleration against distance raced (paper Figs. 5–7).

Every plot uses matplotlib's Agg backend (no display needed) and is written atomically with
``comfort_irl.io.atomic_path``, so a crash never leaves a half-written image.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..io import atomic_path
from .comfort import ComfortConfig
from .schema import Trajectory

__all__ = ["plot_lateral_acceleration", "plot_course_map", "course_line", "trace_arrays", "pyplot", "save_figure"]

_MEASURES = ("physical", "proxy", "both")
_MEASURE_LABEL = {"physical": "a_y (physical)", "proxy": "Δ speedY/Δt (proxy)"}


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def trace_arrays(trace: Trajectory | Mapping[str, Any], where: str = "trace") -> dict[str, np.ndarray]:
    """The (dist_raced, lat_acc_g, lat_acc_proxy_g) arrays of a ``Trajectory`` or a mapping.

    A mapping needs ``dist_raced`` and at least one of ``lat_acc_g`` / ``lat_acc_proxy_g``; the
    arrays must be 1-D and as long as ``dist_raced``. Errors name ``where`` and the key.
    """
    if isinstance(trace, Trajectory):
        return {
            "dist_raced": np.asarray(trace.dist_raced, dtype=float),
            "lat_acc_g": np.asarray(trace.lat_acc_g, dtype=float),
            "lat_acc_proxy_g": np.asarray(trace.lat_acc_proxy_g, dtype=float),
        }
    if not isinstance(trace, Mapping):
        raise TypeError(f"{where}: expected a Trajectory or a mapping, got {type(trace).__name__}")
    if "dist_raced" not in trace:
        raise KeyError(f"{where}: missing key 'dist_raced' (keys: {sorted(trace)})")
    out = {"dist_raced": np.asarray(trace["dist_raced"], dtype=float).reshape(-1)}
    n = out["dist_raced"].shape[0]
    for key in ("lat_acc_g", "lat_acc_proxy_g"):
        if key in trace and trace[key] is not None:
            arr = np.asarray(trace[key], dtype=float).reshape(-1)
            if arr.shape[0] != n:
                raise ValueError(f"{where}.{key}: length {arr.shape[0]}, expected {n} (as dist_raced)")
            out[key] = arr
    return out


def plot_lateral_acceleration(
    traces: Sequence[Trajectory | Mapping[str, Any]] | Trajectory | Mapping[str, Any],
    out_path: str | Path,
    *,
    threshold_g: float = ComfortConfig.threshold_g,
    measure: str = "physical",
    labels: Sequence[str] | None = None,
    title: str | None = None,
    floor_g: float | None = None,
    colors: Sequence[str] | None = None,
) -> Path:
    """Plot lateral acceleration [g] against distRaced [m] with the comfort threshold line.

    The paper's Figs. 5–7. ``traces`` is one or several ``Trajectory`` objects or mappings with
    keys ``dist_raced``, ``lat_acc_g`` and/or ``lat_acc_proxy_g``. ``measure`` picks the
    physical a_y, the proxy Δ speedY/Δt, or ``"both"`` (two panels, shared x axis). The red
    line is drawn at ±``threshold_g``; ``floor_g`` (e.g. the course's centripetal floor v²/R)
    adds a grey dashed line. ``colors`` (one matplotlib colour per trace) overrides the cycle,
    e.g. to colour an overlay by class; then only the first trace of each label is named in
    the legend. Written atomically to ``out_path`` (format from its suffix);
    returns the path.
    """
    if measure not in _MEASURES:
        raise ValueError(f"measure: {measure!r} is not one of {list(_MEASURES)}")
    if isinstance(traces, (Trajectory, Mapping)):
        traces = [traces]
    traces = list(traces)
    if not traces:
        raise ValueError("traces: nothing to plot (empty sequence)")
    if labels is not None and len(labels) != len(traces):
        raise ValueError(f"labels: {len(labels)} labels for {len(traces)} traces")
    if colors is not None and len(colors) != len(traces):
        raise ValueError(f"colors: {len(colors)} colours for {len(traces)} traces")
    arrays = [trace_arrays(t, where=f"traces[{i}]") for i, t in enumerate(traces)]
    keys = {"physical": ["lat_acc_g"], "proxy": ["lat_acc_proxy_g"], "both": ["lat_acc_g", "lat_acc_proxy_g"]}[measure]
    for i, a in enumerate(arrays):
        for k in keys:
            if k not in a:
                raise KeyError(f"traces[{i}]: missing key {k!r} needed for measure={measure!r}")

    plt = pyplot()
    fig, axes = plt.subplots(len(keys), 1, figsize=(7.0, 3.2 * len(keys)), sharex=True, squeeze=False)
    many = len(arrays) > 8
    for ax, key in zip(axes[:, 0], keys):
        named: set[str] = set()
        for i, a in enumerate(arrays):
            lab = labels[i] if labels is not None else None
            if colors is not None and lab is not None:
                if lab in named:
                    lab = None
                else:
                    named.add(lab)
            ax.plot(a["dist_raced"], a[key], lw=0.6 if many else 1.0, alpha=0.6 if many else 0.9, label=lab,
                    color=colors[i] if colors is not None else None)
        ax.axhline(threshold_g, color="red", lw=1.2, label=f"±{threshold_g:g} g threshold")
        ax.axhline(-threshold_g, color="red", lw=1.2)
        if floor_g is not None:
            ax.axhline(floor_g, color="0.4", lw=0.9, ls="--", label=f"centripetal floor {floor_g:.3g} g")
            ax.axhline(-floor_g, color="0.4", lw=0.9, ls="--")
        ax.set_ylabel(f"{_MEASURE_LABEL['physical' if key == 'lat_acc_g' else 'proxy']} [g]")
        ax.grid(True, lw=0.3, alpha=0.5)
        handles, _ = ax.get_legend_handles_labels()
        if handles and (labels is None or colors is not None or len(arrays) <= 12):
            ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("distRaced [m]")
    if title:
        axes[0, 0].set_title(title)
    fig.tight_layout()
    return save_figure(fig, out_path, dpi=120)


def course_line(track: Any, traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """The (x, y) a car drove, from its record alone: arc length ``distRaced`` along the course and
    the lateral offset ``trackPos`` × half width (both left-positive, as ``Track.pose_at`` takes
    them), one point per recorded state (T + 1)."""
    from ..sim.frames import current_frame
    from ..sim.observation import IDX_TRACK_POS

    s = np.r_[0.0, np.asarray(traj.dist_raced, dtype=np.float64)]
    offset = np.asarray(current_frame(traj.observations)[:, IDX_TRACK_POS], dtype=np.float64) * track.half_width_m
    x, y, _ = track.pose_at(s, offset)
    return x, y


def plot_course_map(track: Any, panels: Mapping[str, Mapping[str, Trajectory]], out_path: str | Path, *,
                    threshold_g: float = ComfortConfig.threshold_g, title: str | None = None) -> Path:
    """A top-down map of the course (road edges) with the line each car drove, coloured by its
    physical |a_y| (one colour scale, 0 to 1.5 × the threshold, the threshold marked on the bar):
    one panel per key of ``panels`` (e.g. a trainer), each {label: Trajectory}. The lateral axis
    is stretched when the course is long and narrow (the axis label says so)."""
    from matplotlib.collections import LineCollection

    plt = pyplot()
    if not panels:
        raise ValueError("plot_course_map: no panels to draw")
    n = len(panels)
    fig, axes = plt.subplots(n, 1, figsize=(10, 2.6 * n + 0.8), squeeze=False, constrained_layout=True)
    norm = plt.Normalize(0.0, 1.5 * threshold_g)
    edges = track.edges(step_m=0.5)
    line = None
    for ax, (name, runs) in zip(axes[:, 0], panels.items()):
        for ex, ey in edges.values():
            ax.plot(ex, ey, color="0.35", lw=1.0)
        styles = ("-", "--", ":", "-.")
        for i, (label, traj) in enumerate(runs.items()):
            x, y = course_line(track, traj)
            seg = np.stack([np.c_[x[:-1], y[:-1]], np.c_[x[1:], y[1:]]], axis=1)
            line = LineCollection(seg, cmap="viridis", norm=norm, lw=2.2, linestyles=styles[i % len(styles)])
            line.set_array(np.abs(np.asarray(traj.lat_acc_g, dtype=np.float64)))
            ax.add_collection(line)
            ax.plot([], [], color="0.2", ls=styles[i % len(styles)], label=label)  # a legend entry per car
        ax.set_title(name, fontsize=10)
        ax.set_ylabel("y [m] (stretched)" if track.length_m > 20 * track.width_m else "y [m]")
        ax.legend(loc="upper left", fontsize=8)
        ax.autoscale_view()
    axes[-1, 0].set_xlabel("x [m]")
    if line is not None:
        bar = fig.colorbar(line, ax=axes[:, 0].tolist(), label="|a_y| physical [g]")
        bar.ax.axhline(threshold_g, color="red", lw=1.5)
    fig.suptitle(title or f"{track.name}: the lines driven, coloured by |a_y| (red mark: {threshold_g:g} g threshold)",
                 fontsize=11)
    return save_figure(fig, out_path, dpi=120)


def save_figure(fig, out_path: str | Path, dpi: int = 120) -> Path:
    """Write a matplotlib figure atomically (format from the suffix, PNG without one) and close it."""
    out_path = Path(out_path)
    with atomic_path(out_path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=out_path.suffix.lstrip(".") or "png")
    pyplot().close(fig)
    return out_path
