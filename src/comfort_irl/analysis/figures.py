"""Figures of the report: the controls' lateral acceleration of every reward condition against
distance raced, and the datasets' trajectories overlay.

Written like the course figures of ``comfort_irl.rollout.figures`` (Agg backend, atomic writes).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from ..rollout.figures import pyplot, save_figure, trace_arrays

__all__ = ["plot_controls_overlay", "OVERLAY_FIGURE", "plot_datasets_overlay"]

# The analyse stage's own copy of the trajectories overlay, not generate's figures/trajectories_overlay.png:
# a run made before issue 25 has the old one there, and rewriting another stage's recorded output
# would make the manifest see it changed and rerun that stage and every one after it.
OVERLAY_FIGURE = "figures/trajectories_band.png"


def plot_datasets_overlay(run: str | Path, threshold_g: float) -> Path:
    """The run's expert episodes as lines in front of its baseline episodes' 5–95 % band and median
    along distance (``rollout.figures.plot_class_overlay``), from the datasets, to OVERLAY_FIGURE."""
    from ..data.loader import read_episodes
    from ..rollout.figures import plot_class_overlay

    eps = {cls: [t for _, t in read_episodes(run, cls)] for cls in ("expert", "baseline")}
    return plot_class_overlay(eps["expert"], eps["baseline"], Path(run) / OVERLAY_FIGURE, threshold_g=threshold_g,
                              measure="both", title=f"All trajectories ({len(eps['expert'])} expert in front, "
                                                    f"{len(eps['baseline'])} baseline as a band)")


def plot_controls_overlay(traces: Mapping[str, Mapping[str, Mapping[str, Any]]], path: str | Path, *, threshold_g: float,
                          floor_g: float, seed: int) -> Path:
    """Physical a_y against distance, one panel per trainer, one line per reward condition
    (``traces[trainer][reward]`` holds ``dist_raced`` and ``lat_acc_g``), with the comfort
    threshold and the course's centripetal floor."""
    plt = pyplot()
    trainers = list(traces)
    fig, axes = plt.subplots(len(trainers), 1, figsize=(10, 3.2 * len(trainers)), sharex=True, squeeze=False)
    for ax, trainer in zip(axes[:, 0], trainers):
        for reward, tr in traces[trainer].items():
            arr = trace_arrays(tr, where=f"{trainer}/{reward}")
            ax.plot(arr["dist_raced"], arr["lat_acc_g"], lw=1.0 if reward != "learned" else 1.8, label=reward,
                    zorder=3 if reward == "learned" else 2)
        for sign in (1, -1):
            ax.axhline(sign * threshold_g, color="red", ls="--", lw=0.8)
            ax.axhline(sign * floor_g, color="grey", ls=":", lw=0.8)
        ax.set_ylabel("a_y physical [g]")
        ax.set_title(f"{trainer} trainer, seed {seed} (red: ±{threshold_g:g} g threshold; grey: ±{floor_g:.3f} g floor)")
        ax.legend(loc="upper right", fontsize=8, ncol=len(traces[trainer]))
    axes[-1, 0].set_xlabel("distance raced [m]")
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
