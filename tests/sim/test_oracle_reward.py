"""The oracle control's reward: its per-step price by hand, in the fused env step, and on a recorded course."""

import math

import numpy as np
import pytest

from comfort_irl.sim import EnvConfig, lane_keeping_steer, make_env
from comfort_irl.sim.episode import oracle_reward
from comfort_irl.sim.observation import IDX_ANGLE, IDX_SPEED_X, OBS_DIM


def _obs(speed_kmh: float, angle: float = 0.0) -> np.ndarray:
    o = np.zeros(OBS_DIM, dtype=np.float32)
    o[IDX_SPEED_X], o[IDX_ANGLE] = speed_kmh, angle
    return o


@pytest.mark.parametrize("a_y, progress, lat, excess", [
    (0.0, 0.8, 0.0, 0.0),
    (0.15, 0.8, 0.25, 0.0),  # (0.15 / 0.3)^2
    (-0.30, 0.8, 1.0, 2.5),  # the threshold: weight 1, and 0.05 g over 0.25 g at 0.5 per 0.01 g
    (0.45, 0.8, 2.25, 10.0),
])
def test_oracle_price_by_hand(a_y, progress, lat, excess):
    r, terms = oracle_reward(_obs(80.0)[None], np.array([a_y]))
    assert terms["progress"][0] == pytest.approx(progress)
    assert terms["lat_acc"][0] == pytest.approx(lat)
    assert terms["excess"][0] == pytest.approx(excess)
    assert r[0] == pytest.approx(progress - lat - excess)


def test_oracle_progress_is_along_the_road():
    r, terms = oracle_reward(_obs(100.0, angle=math.pi / 3)[None], np.array([0.0]))
    assert terms["progress"][0] == pytest.approx(0.5) and r[0] == pytest.approx(0.5)


def test_oracle_on_a_hand_built_trajectory_of_known_a_y():
    """A course of 100 steps at 0.1 g then 10 at 0.4 g: the price of the peak outweighs the smooth
    part's, so a driver who spikes once earns less than one who does not."""
    obs = np.tile(_obs(80.0), (110, 1))
    smooth = np.full(110, 0.1)
    spiky = np.r_[np.full(100, 0.1), np.full(10, 0.4)]
    r_smooth, _ = oracle_reward(obs, smooth)
    r_spiky, _ = oracle_reward(obs, spiky)
    assert r_smooth.sum() == pytest.approx(110 * (0.8 - 1 / 9))
    expected_peak = 0.8 - (0.4 / 0.3) ** 2 - 0.5 * 15
    assert r_spiky.sum() == pytest.approx(100 * (0.8 - 1 / 9) + 10 * expected_peak)
    assert r_spiky.sum() < r_smooth.sum() - 70


def test_fused_env_step_pays_the_oracle_from_the_physical_a_y():
    env = make_env(EnvConfig(reward="oracle"))
    obs, _ = env.reset(seed=0)
    rows = []
    while True:
        obs, reward, terminated, truncated, info = env.step(lane_keeping_steer(obs)[None].astype(np.float32))
        if terminated or truncated:
            break
        rows.append((obs.copy(), info["lat_acc_g"], reward, info["rewards"]))
    assert terminated and info["success"] and reward == 10.0  # +10 at the course end
    assert set(info["rewards"]) == {"progress", "lat_acc", "excess"}
    o = np.array([r[0] for r in rows])
    expected, _ = oracle_reward(o, np.array([r[1] for r in rows]))
    # tol: rounding: the fused step reads float32 sensors, this recomputation the same float32 observation
    np.testing.assert_allclose([r[2] for r in rows], expected, rtol=1e-6)
    assert max(abs(r[1]) for r in rows) > 0.09  # the arcs were priced


def test_oracle_cannot_drive_an_scr_server():
    with pytest.raises(ValueError, match="physical a_y"):
        EnvConfig(reward="oracle", simulator="scr://127.0.0.1:3001")
