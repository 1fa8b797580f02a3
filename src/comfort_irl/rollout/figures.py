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

__all__ = ["plot_lateral_acceleration", "plot_course_map", "course_map_lines", "draw_course_panel", "course_line",
           "comfort_colormap", "percentile_band", "draw_class_overlay",
           "plot_class_overlay", "trace_arrays", "pyplot", "save_figure"]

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


def percentile_band(traces: Sequence[Trajectory | Mapping[str, Any]], key: str = "lat_acc_g", *, bin_m: float = 5.0,
                    percentiles: tuple[float, float] = (5.0, 95.0)) -> dict[str, np.ndarray]:
    """The low percentile, median and high percentile of ``key`` along distance raced, every sample
    of every trace pooled in bins of ``bin_m`` metres (a trace that ended early counts only where it
    drove). Returns {"dist": bin centres, "low", "median", "high", "n": samples per bin}; an empty
    bin is NaN. Pooling per bin, not interpolating each trace, keeps its one-step peaks."""
    if not traces:
        raise ValueError("percentile_band: no traces")
    if not bin_m > 0:
        raise ValueError(f"percentile_band: bin_m must be > 0, got {bin_m}")
    arrays = [trace_arrays(t, where=f"traces[{i}]") for i, t in enumerate(traces)]
    d = np.concatenate([a["dist_raced"] for a in arrays])
    v = np.concatenate([a[key] for a in arrays])
    nbins = max(1, int(np.ceil(max(float(d.max()), 0.0) / bin_m)))
    idx = np.clip((d // bin_m).astype(np.int64), 0, nbins - 1)
    order = np.argsort(idx, kind="stable")
    bounds = np.searchsorted(idx[order], np.arange(nbins + 1))
    out = {k: np.full(nbins, np.nan) for k in ("low", "median", "high")}
    for b in range(nbins):
        vals = v[order[bounds[b]:bounds[b + 1]]]
        if vals.size:
            out["low"][b], out["median"][b], out["high"][b] = np.percentile(vals, [percentiles[0], 50.0, percentiles[1]])
    return {"dist": (np.arange(nbins) + 0.5) * bin_m, **out, "n": np.diff(bounds)}


def draw_class_overlay(axes: Sequence[Any], front: Sequence[Trajectory | Mapping[str, Any]],
                       band: Sequence[Trajectory | Mapping[str, Any]], *, keys: Sequence[str], threshold_g: float,
                       front_label: str = "expert", band_label: str = "baseline", bin_m: float = 5.0,
                       percentiles: tuple[float, float] = (5.0, 95.0)) -> None:
    """On each axis of ``axes`` (one per key of ``keys``): the ``band`` traces as a percentile band
    and median along distance (``percentile_band``) at the back, the threshold lines, and every
    ``front`` trace as a line in front of them, drawn last and on the highest zorder, so the
    experts stay visible over baselines that swing ten times as far."""
    lo, hi = percentiles
    for ax, key in zip(axes, keys):
        if band:
            pb = percentile_band(band, key, bin_m=bin_m, percentiles=percentiles)
            ax.fill_between(pb["dist"], pb["low"], pb["high"], color="tab:orange", alpha=0.3, lw=0, zorder=1,
                            label=f"{band_label}: {lo:g}–{hi:g} % per {bin_m:g} m ({len(band)} episodes)")
            ax.plot(pb["dist"], pb["median"], color="#b35300", lw=1.0, zorder=2, label=f"{band_label}: median")
        ax.axhline(threshold_g, color="red", lw=1.2, zorder=2.5, label=f"±{threshold_g:g} g threshold")
        ax.axhline(-threshold_g, color="red", lw=1.2, zorder=2.5)
        for i, t in enumerate(front):
            a = trace_arrays(t, where=f"front[{i}]")
            ax.plot(a["dist_raced"], a[key], color="tab:blue", lw=0.8, alpha=0.9, zorder=3,
                    label=f"{front_label} ({len(front)} episodes)" if i == 0 else None)
        ax.set_ylabel(f"{_MEASURE_LABEL['physical' if key == 'lat_acc_g' else 'proxy']} [g]")
        ax.grid(True, lw=0.3, alpha=0.5)


def plot_class_overlay(front: Sequence[Trajectory | Mapping[str, Any]], band: Sequence[Trajectory | Mapping[str, Any]],
                       out_path: str | Path, *, threshold_g: float = ComfortConfig.threshold_g, measure: str = "both",
                       title: str | None = None, **kw: Any) -> Path:
    """The trajectories overlay: the ``front`` class (the experts) as lines in front of the ``band``
    class (the baselines) as a percentile band (``draw_class_overlay``; ``kw`` goes there), one
    panel per measure as ``plot_lateral_acceleration``'s. Written atomically; returns the path."""
    if measure not in _MEASURES:
        raise ValueError(f"measure: {measure!r} is not one of {list(_MEASURES)}")
    if not front and not band:
        raise ValueError("plot_class_overlay: nothing to plot (no traces in either class)")
    keys = {"physical": ["lat_acc_g"], "proxy": ["lat_acc_proxy_g"], "both": ["lat_acc_g", "lat_acc_proxy_g"]}[measure]
    plt = pyplot()
    fig, axes = plt.subplots(len(keys), 1, figsize=(7.0, 3.2 * len(keys)), sharex=True, squeeze=False)
    draw_class_overlay(axes[:, 0], front, band, keys=keys, threshold_g=threshold_g, **kw)
    axes[-1, 0].set_xlabel("distRaced [m]")
    if title:
        axes[0, 0].set_title(title)
    # one legend under the panels: inside them it covers the traces wherever it is put
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="lower center", ncol=2, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0.0, 0.09 / len(keys), 1.0, 1.0))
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


def comfort_colormap(threshold_g: float, vmax_g: float, n_below: int = 128):
    """(cmap, norm) of |a_y| from 0 to ``vmax_g``: viridis's dark-to-green below the threshold, then a
    jump to orange-to-red from it on, so a run over the threshold stands out from every one under it.
    A BoundaryNorm with the threshold as a bin edge (v in [b_i, b_i+1) gets colour i): the threshold
    itself and anything above it are never drawn in a below-threshold colour; above ``vmax_g``, the
    darkest red (the colour bar's "over" end)."""
    from matplotlib.colors import BoundaryNorm, ListedColormap

    if not 0 < threshold_g < vmax_g:
        raise ValueError(f"comfort_colormap: expected 0 < threshold_g < vmax_g, got {threshold_g}, {vmax_g}")
    plt = pyplot()
    n_above = max(1, int(round(n_below * (vmax_g - threshold_g) / threshold_g)))  # bins as wide as those below
    below = plt.get_cmap("viridis")(np.linspace(0.0, 0.8, n_below))
    above = plt.get_cmap("autumn_r")(np.linspace(0.35, 1.0, n_above))  # orange to red
    above[:, :3] *= np.linspace(1.0, 0.7, n_above)[:, None]  # darkening towards vmax
    cmap = ListedColormap(np.vstack([below, above]), name="comfort").with_extremes(over=above[-1])
    bounds = np.r_[np.linspace(0.0, threshold_g, n_below + 1), np.linspace(threshold_g, vmax_g, n_above + 1)[1:]]
    return cmap, BoundaryNorm(bounds, cmap.N)


def course_map_lines(track: Any, runs: Mapping[str, Trajectory], threshold_g: float) -> list[dict[str, Any]]:
    """What one panel of the course map draws, per run in drawing order (by max |a_y|, the roughest
    last, so on top; ties keep their order): {"label", "x", "y" (T + 1 points, ``course_line``),
    "abs_ay" (T, |a_y| physical of each step, the colour of the segment ending after it), "index"
    (its place in ``runs``), "peak" ((x, y) where |a_y| peaks, when over ``threshold_g``, else None),
    "end" ((x, y) where a run that did not finish ended, else None)}."""
    items = list(runs.items())
    ay = [np.abs(np.asarray(traj.lat_acc_g, dtype=np.float64)) for _, traj in items]
    out = []
    for i in sorted(range(len(items)), key=lambda i: float(np.max(ay[i]))):
        label, traj = items[i]
        x, y = course_line(track, traj)
        j = int(np.argmax(ay[i]))  # point j + 1 is the car after step j
        out.append({"label": label, "x": x, "y": y, "abs_ay": ay[i], "index": i,
                    "peak": (float(x[j + 1]), float(y[j + 1])) if ay[i][j] > threshold_g else None,
                    "end": None if getattr(traj, "success", True) else (float(x[-1]), float(y[-1]))})
    return out


def draw_course_panel(ax: Any, track: Any, runs: Mapping[str, Trajectory], *, threshold_g: float, cmap: Any, norm: Any,
                      edges: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None) -> None:
    """One panel of the course map on ``ax``: the road's edges, then each run of ``course_map_lines``
    as segments coloured by |a_y| (``cmap``, ``norm``) above the edges, a red x at the peak of a run
    over the threshold, a black square where a run that did not finish ended; up to four runs are
    told apart by line style in a legend."""
    from matplotlib.collections import LineCollection

    for ex, ey in (edges or track.edges(step_m=0.5)).values():
        ax.plot(ex, ey, color="0.35", lw=1.0, zorder=1)
    styles = ("-", "--", ":", "-.")
    lines = course_map_lines(track, runs, threshold_g)
    few = len(lines) <= len(styles)
    peaked = ended = False
    for rank, ln in enumerate(lines):
        style = styles[ln["index"] % len(styles)] if few else "-"
        seg = np.stack([np.c_[ln["x"][:-1], ln["y"][:-1]], np.c_[ln["x"][1:], ln["y"][1:]]], axis=1)
        coll = LineCollection(seg, cmap=cmap, norm=norm, lw=2.2 if few else 1.4, linestyles=style,
                              zorder=2 + rank / len(lines), label=f"_line {ln['label']}")
        coll.set_array(ln["abs_ay"])
        ax.add_collection(coll)
        if few:
            ax.plot([], [], color="0.2", ls=style, label=ln["label"])  # a legend entry per car
        if ln["peak"] is not None:
            ax.plot(*ln["peak"], marker="x", color="red", ms=7, mew=1.8, zorder=4, ls="none",
                    label=None if peaked else f"peak of a run over {threshold_g:g} g")
            peaked = True
        if ln["end"] is not None:
            ax.plot(*ln["end"], marker="s", mfc="none", color="black", ms=6, mew=1.4, zorder=4, ls="none",
                    label=None if ended else "end of a run that did not finish")
            ended = True
    if few or peaked or ended:
        ax.legend(loc="upper right", fontsize=8)
    ax.autoscale_view()


def plot_course_map(track: Any, panels: Mapping[str, Mapping[str, Trajectory]], out_path: str | Path, *,
                    threshold_g: float = ComfortConfig.threshold_g, title: str | None = None, ncols: int = 1) -> Path:
    """A top-down map of the course (road edges) with the line each car drove, coloured by its
    physical |a_y| (one colour scale, 0 to 1.5 × the threshold, the threshold marked on the bar and
    where the colours jump): one panel per key of ``panels`` (its title; e.g. a trainer and reward),
    each {label: Trajectory} (``draw_course_panel``), ``ncols`` panels a row, axes shared. The
    lateral axis is stretched when the course is long and narrow (the axis label says so)."""
    plt = pyplot()
    if not panels:
        raise ValueError("plot_course_map: no panels to draw")
    if ncols < 1:
        raise ValueError(f"plot_course_map: ncols must be >= 1, got {ncols}")
    n = len(panels)
    ncols = min(ncols, n)
    nrows = -(-n // ncols)
    width = 10.0 if ncols == 1 else 6.0 * ncols
    fig, axes = plt.subplots(nrows, ncols, figsize=(width, 2.6 * nrows + 0.8), squeeze=False, sharex=True, sharey=True,
                             constrained_layout=True)
    cmap, norm = comfort_colormap(threshold_g, 1.5 * threshold_g)  # 1.5 x: room above the threshold
    edges = track.edges(step_m=0.5)
    flat = list(axes.ravel())
    for ax, (name, runs) in zip(flat, panels.items()):
        draw_course_panel(ax, track, runs, threshold_g=threshold_g, cmap=cmap, norm=norm, edges=edges)
        ax.set_title(name, fontsize=10)
    for ax in flat[n:]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel("y [m] (stretched)" if track.length_m > 20 * track.width_m else "y [m]")
    for ax in axes[-1, :]:
        ax.set_xlabel("x [m]")
    from matplotlib.ticker import MaxNLocator

    vmax = 1.5 * threshold_g
    ticks = [t for t in MaxNLocator(nbins=6).tick_values(0.0, vmax) if 0.0 <= t <= vmax and abs(t - threshold_g) > vmax / 12]
    bar = fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=flat, label="|a_y| physical [g]", extend="max",
                       spacing="proportional", ticks=sorted({*ticks, threshold_g}))
    bar.minorticks_off()  # the norm's bins would otherwise each get a tick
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
