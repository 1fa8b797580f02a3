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


def test_a_straight_road_and_no_steering_give_a_line_at_trackpos_0_and_no_lateral_acceleration():
    """The known answer: zero steering down the straight keeps the car on the centre line
    (trackPos 0, so y = 0 along x = distRaced) with |a_y| 0 on every step: no peak, no early end."""
    from matplotlib.collections import LineCollection

    from comfort_irl.rollout.figures import comfort_colormap, course_map_lines, draw_course_panel, pyplot

    track = load_track("straight")
    traj = rollout_course(lambda o: np.zeros((len(o), 1)), EnvConfig(track="straight"), num_cars=1, seed=0)[0]
    assert traj.success and np.all(traj.observations[:, 25] == 0.0)
    (ln,) = course_map_lines(track, {"no steering": traj}, threshold_g=0.3)
    assert np.all(ln["y"] == 0.0) and np.array_equal(ln["x"], np.r_[0.0, traj.dist_raced])
    assert ln["abs_ay"].shape == (traj.num_steps,) and np.all(ln["abs_ay"] == 0.0)
    assert ln["peak"] is None and ln["end"] is None
    plt = pyplot()
    fig, ax = plt.subplots()
    cmap, norm = comfort_colormap(0.3, 0.45)
    draw_course_panel(ax, track, {"no steering": traj}, threshold_g=0.3, cmap=cmap, norm=norm)
    (coll,) = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert np.all(np.asarray(coll.get_array()) == 0.0)  # every segment coloured |a_y| = 0
    assert all(np.all(seg[:, 1] == 0.0) for seg in coll.get_segments())
    assert coll.get_zorder() > max(line.get_zorder() for line in ax.lines[:2])  # above the road's two edges
    plt.close(fig)


def _straight_record(offset_frac: float, ay: np.ndarray, success: bool = True):
    """A record on the straight: constant trackPos ``offset_frac``, 1 m a step, |a_y| as given."""
    obs = np.zeros((ay.size + 1, 31), np.float32)
    obs[:, 25] = offset_frac
    rec = _Record(obs, np.arange(1.0, ay.size + 1))
    rec.lat_acc_g, rec.success = np.asarray(ay, float), success
    return rec


def test_the_roughest_run_is_drawn_on_top_and_its_peak_and_an_early_end_are_marked():
    from matplotlib.collections import LineCollection

    from comfort_irl.rollout.figures import comfort_colormap, course_map_lines, draw_course_panel, pyplot

    track = load_track("straight")
    rough = np.full(50, 0.1)
    rough[20] = -0.5  # |a_y| peaks after step 20, over 0.3 g
    runs = {"rough": _straight_record(0.5, rough), "calm": _straight_record(-0.5, np.full(30, 0.1), success=False)}
    lines = course_map_lines(track, runs, threshold_g=0.3)
    assert [ln["label"] for ln in lines] == ["calm", "rough"]  # by max |a_y|: the roughest last
    calm, rough_ln = lines
    assert rough_ln["peak"] == (21.0, 3.0)  # point 21 (after step 20), trackPos 0.5 x half width 6 m
    assert calm["peak"] is None and calm["end"] == (30.0, -3.0) and rough_ln["end"] is None
    plt = pyplot()
    fig, ax = plt.subplots()
    cmap, norm = comfort_colormap(0.3, 0.45)
    draw_course_panel(ax, track, runs, threshold_g=0.3, cmap=cmap, norm=norm)
    colls = {c.get_label(): c for c in ax.collections if isinstance(c, LineCollection)}
    assert colls["_line rough"].get_zorder() > colls["_line calm"].get_zorder()
    assert np.array_equal(np.asarray(colls["_line rough"].get_array()), np.abs(rough))
    marks = {ln.get_label(): ln for ln in ax.lines if ln.get_marker() in ("x", "s")}
    assert set(marks) == {"peak of a run over 0.3 g", "end of a run that did not finish"}
    assert (marks["peak of a run over 0.3 g"].get_xdata()[0], marks["peak of a run over 0.3 g"].get_ydata()[0]) == (21.0, 3.0)
    plt.close(fig)


def test_the_colours_jump_at_the_threshold():
    """Below the threshold viridis's dark-to-green, above it orange to red: the two colours either
    side of the threshold differ by far more than any two neighbours below it."""
    from comfort_irl.rollout.figures import comfort_colormap

    cmap, norm = comfort_colormap(0.3, 0.45)
    rgb = lambda g: np.asarray(cmap(norm(g)))[:3]  # noqa: E731
    below = [np.linalg.norm(rgb(a) - rgb(a + 0.005)) for a in np.arange(0.0, 0.29, 0.005)]
    assert np.linalg.norm(rgb(0.2999) - rgb(0.3001)) > 5 * max(below)
    assert np.array_equal(rgb(0.3), rgb(0.3001))  # the threshold itself is not comfortable: an above colour
    assert rgb(0.44)[0] > 0.5 and rgb(0.44)[2] < 0.2  # red above
    assert np.array_equal(np.asarray(cmap(norm(0.9))), np.asarray(cmap.get_over()))  # beyond the scale: its darkest red


def test_the_map_puts_pairs_side_by_side(tmp_path):
    track = load_track("straight")
    run = {"seed 1": _straight_record(0.0, np.full(40, 0.05))}
    out = plot_course_map(track, {f"{t}, {r}": run for t in ("plain", "constrained") for r in ("learned", "kai")},
                          tmp_path / "pairs.png", threshold_g=0.3, ncols=2)
    from PIL import Image

    w, h = Image.open(out).size
    assert (w, h) == (1440, 720)  # 2 x 6 in wide, 2 rows of 2.6 in + 0.8 in, at 120 dpi
    with pytest.raises(ValueError, match="ncols"):
        plot_course_map(track, {"a": run}, tmp_path / "bad.png", ncols=0)
