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
