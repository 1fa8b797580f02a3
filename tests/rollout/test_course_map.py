"""The course map: the line a car drove, rebuilt from its record (distRaced, trackPos), is where
the simulator had the car; the figure draws one panel per group."""

from __future__ import annotations

import numpy as np
import pytest

from comfort_irl.rollout import rollout_course
from comfort_irl.rollout.figures import course_line, plot_course_map
from comfort_irl.sim import EnvConfig, ZCourseEnv
from comfort_irl.sim.layout import X, Y
from comfort_irl.sim.track import load_track


class _Record:
    def __init__(self, observations, dist_raced):
        self.observations, self.dist_raced = np.asarray(observations), np.asarray(dist_raced)


def test_the_rebuilt_line_is_where_the_simulator_had_the_car():
    """Weaving from a 1 m start offset until the car leaves the road: both conventions are
    left-positive (trackPos and Track.pose_at), so the rebuilt points are the kernel's (x, y)."""
    env = ZCourseEnv(EnvConfig(start_offset_noise_m=1.0))
    sim = env._core.sim  # white-box: the kernel's world position, which no observation carries
    obs, _ = env.reset(seed=3)
    xy, frames, dist = [(sim.state[X, 0], sim.state[Y, 0])], [obs], []
    for k in range(1400):
        obs, _, term, trunc, info = env.step(np.array([0.03 * np.sin(k / 30)], np.float32))
        xy.append((sim.state[X, 0], sim.state[Y, 0]))
        frames.append(obs)
        dist.append(info["distRaced"])
        if term or trunc:
            break
    assert term and abs(frames[-1][25]) > 1  # it left the road: both sides of the road were crossed into
    x, y = course_line(load_track("zcourse"), _Record(frames, dist))
    true = np.array(xy)
    # tol: trackPos is float32 (|trackPos| <= ~1, half width 6 m): 2^-24 x 6 m = 3.6e-7 m of rounding
    assert np.max(np.hypot(x - true[:, 0], y - true[:, 1])) < 1e-6


def test_the_map_draws_one_panel_per_group(tmp_path):
    track = load_track("zcourse")
    trajs = rollout_course(lambda o: np.zeros((len(o), 1)), EnvConfig(), num_cars=2, seed=0, steer_noise=0.02)
    out = plot_course_map(track, {"plain trainer": {"learned": trajs[0], "kai": trajs[1]}, "constrained trainer": {"learned": trajs[0]}},
                          tmp_path / "map.png", threshold_g=0.3)
    from PIL import Image

    w, h = Image.open(out).size
    assert w == 1200 and h > 2 * 300  # 10 in wide at 120 dpi; two panels
    with pytest.raises(ValueError, match="no panels"):
        plot_course_map(track, {}, tmp_path / "none.png")
