"""Figures: the lateral-acceleration plot writes a real image and rejects bad input."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from comfort_irl.rollout.figures import plot_lateral_acceleration, trace_arrays
from comfort_irl.rollout import Trajectory
from comfort_irl.sim.observation import OBS_DIM


def _traj(T: int = 50, amp: float = 0.1) -> Trajectory:
    rng = np.random.default_rng(0)
    return Trajectory(
        observations=rng.normal(size=(T + 1, OBS_DIM)).astype(np.float32),
        actions_policy=np.zeros((T, 1), np.float32),
        actions=np.zeros((T, 1), np.float32),
        rewards=np.zeros(T, np.float32),
        terminated=np.zeros(T, bool),
        truncated=np.r_[np.zeros(T - 1, bool), True],
        dist_raced=np.linspace(0.5, 25.0, T),
        lat_acc_g=amp * np.sin(np.arange(T) / 5.0),
        lat_acc_proxy_g=0.1 * amp * np.sin(np.arange(T) / 5.0),
        success=False,
        meta={"id": "t"},
    )


@pytest.mark.parametrize("measure", ["physical", "proxy", "both"])
def test_plot_writes_png(tmp_path, measure):
    out = plot_lateral_acceleration([_traj(), _traj(amp=0.5)], tmp_path / "sub" / "fig.png",
                                    measure=measure, labels=["a", "b"], title="t", floor_g=0.1)
    assert out == tmp_path / "sub" / "fig.png"
    with Image.open(out) as im:
        w, h = im.size
    assert w > 300 and h > 200
    # "both" stacks two panels: taller image.
    if measure == "both":
        assert h > w * 0.7
    assert [p.name for p in out.parent.iterdir()] == ["fig.png"]  # no temporary left behind


def test_plot_accepts_mapping(tmp_path):
    d = {"dist_raced": [0, 1, 2], "lat_acc_g": [0.0, 0.2, 0.1]}
    out = plot_lateral_acceleration(d, tmp_path / "m.png")
    assert out.exists()


def test_plot_bad_input(tmp_path):
    with pytest.raises(ValueError, match="measure"):
        plot_lateral_acceleration([_traj()], tmp_path / "x.png", measure="lateral")
    with pytest.raises(KeyError, match="lat_acc_proxy_g"):
        plot_lateral_acceleration([{"dist_raced": [0, 1], "lat_acc_g": [0, 1]}], tmp_path / "x.png", measure="proxy")
    with pytest.raises(ValueError, match="length 2, expected 3"):
        trace_arrays({"dist_raced": [0, 1, 2], "lat_acc_g": [0, 1]})
    with pytest.raises(ValueError, match="labels"):
        plot_lateral_acceleration([_traj()], tmp_path / "x.png", labels=["a", "b"])
    assert not (tmp_path / "x.png").exists()


def test_the_percentile_band_pools_every_sample_of_a_bin_hand_computed():
    """Bins of 1 m: [0, 1) holds 0.0 and 1.0 (one of each trace), [1, 2) holds 2.0, 3.0 and 10.0,
    [2, 3) only the longer trace's 4.0 (the shorter ended), [3, 4) nothing, [4, 5) 7.0."""
    from comfort_irl.rollout.figures import percentile_band

    a = {"dist_raced": [0.5, 1.2, 1.7, 2.5, 4.5], "lat_acc_g": [0.0, 2.0, 10.0, 4.0, 7.0]}
    b = {"dist_raced": [0.6, 1.5], "lat_acc_g": [1.0, 3.0]}
    pb = percentile_band([a, b], bin_m=1.0, percentiles=(25.0, 75.0))
    assert pb["dist"].tolist() == [0.5, 1.5, 2.5, 3.5, 4.5] and pb["n"].tolist() == [2, 3, 1, 0, 1]
    assert pb["median"][:3].tolist() == [0.5, 3.0, 4.0] and np.isnan(pb["median"][3]) and pb["median"][4] == 7.0
    # numpy's linear percentile of (2, 3, 10): 25 % is 2.5, 75 % is 6.5
    assert pb["low"][1] == 2.5 and pb["high"][1] == 6.5 and np.isnan(pb["low"][3])
    with pytest.raises(ValueError, match="no traces"):
        percentile_band([])


def test_the_experts_are_drawn_in_front_of_the_baselines_band():
    """The overlay's order: the band and its median at the back, the threshold lines, then every
    expert line last and above everything else (the old overlay drew ten ±1 g baseline lines over them)."""
    from matplotlib.collections import PolyCollection

    from comfort_irl.rollout.figures import draw_class_overlay, pyplot

    plt = pyplot()
    fig, axes = plt.subplots(2, 1)
    experts, baselines = [_traj(amp=0.05), _traj(amp=0.06)], [_traj(amp=1.0), _traj(amp=0.9), _traj(amp=0.8)]
    draw_class_overlay(axes, experts, baselines, keys=["lat_acc_g", "lat_acc_proxy_g"], threshold_g=0.3)
    for ax in axes:
        (band,) = [c for c in ax.collections if isinstance(c, PolyCollection)]
        expert_lines = [ln for ln in ax.lines if ln.get_color() == "tab:blue"]
        assert len(expert_lines) == 2 and ax.lines[-2:] == expert_lines  # drawn last
        assert min(ln.get_zorder() for ln in expert_lines) > max(a.get_zorder() for a in [band, *ax.lines[:-2]])
        assert band.get_zorder() < min(ln.get_zorder() for ln in ax.lines[:-2])  # the band at the very back
        labels = ax.get_legend_handles_labels()[1]
        assert labels[0].startswith("baseline: 5–95 %") and labels[-1] == "expert (2 episodes)"
    plt.close(fig)


def test_the_overlay_writes_a_png_per_measure(tmp_path):
    from comfort_irl.rollout.figures import plot_class_overlay

    out = plot_class_overlay([_traj()], [_traj(amp=1.0)], tmp_path / "ov.png", threshold_g=0.3, title="t")
    with Image.open(out) as im:
        w, h = im.size
    assert h > w * 0.7  # two panels: physical and proxy
    with pytest.raises(ValueError, match="nothing to plot"):
        plot_class_overlay([], [], tmp_path / "none.png")
