"""Comfort test on hand-made trajectories; course rollout on a fake SAME_STEP vector env."""

import gymnasium as gym
import numpy as np
import pytest

from comfort_irl.rollout import comfort_test, rollout_course, steering_noise
from comfort_irl.rollout import Trajectory
from comfort_irl.sim.observation import IDX_TRACK_POS, OBS_DIM


def make_traj(lat, proxy=None, success=True, terminated=False, dt=0.02):
    lat = np.asarray(lat, dtype=np.float64)
    T = lat.shape[0]
    proxy = lat * 0.1 if proxy is None else np.asarray(proxy, dtype=np.float64)
    term = np.zeros(T, bool)
    trunc = np.zeros(T, bool)
    if terminated:
        term[-1] = True
    return Trajectory(
        observations=np.zeros((T + 1, OBS_DIM), np.float32),
        actions_policy=np.zeros((T, 1), np.float32),
        actions=np.zeros((T, 1), np.float32),
        rewards=np.zeros(T, np.float32),
        terminated=term,
        truncated=trunc,
        dist_raced=np.linspace(1.0, 600.0, T),
        lat_acc_g=lat,
        lat_acc_proxy_g=proxy,
        success=success,
        meta={"control_dt_s": dt} if dt else {},
    )


def test_accepts_comfortable_successful_run():
    r = comfort_test(make_traj([0.05, -0.29, 0.1, 0.0]))
    assert r.passed and r.success
    assert r.max_abs_lat_acc_g == pytest.approx(0.29)
    assert r.max_abs_lat_acc_proxy_g == pytest.approx(0.029)
    assert r.distance_m == pytest.approx(600.0)
    assert r.time_s == pytest.approx(4 * 0.02)
    assert r.num_steps == 4


def test_rejects_at_threshold_and_above():
    assert not comfort_test(make_traj([0.1, 0.3])).passed  # strict: max |a_y| < threshold
    r = comfort_test(make_traj([0.1, -0.45, 0.2]))
    assert not r.passed and "0.450" in r.reason
    assert r.max_abs_lat_acc_g == pytest.approx(0.45)


def test_rejects_unsuccessful_even_if_smooth():
    r = comfort_test(make_traj([0.01, 0.02], success=False, terminated=True))
    assert not r.passed and not r.success and "terminated" in r.reason


def test_threshold_and_measure_are_configuration():
    t = make_traj([0.2, 0.35], proxy=[0.01, 0.02])
    assert not comfort_test(t).passed
    assert comfort_test(t, threshold_g=0.4).passed
    assert comfort_test(t, measure="proxy").passed
    assert not comfort_test(t, threshold_g=0.015, measure="proxy").passed
    with pytest.raises(ValueError, match="measure"):
        comfort_test(t, measure="both")
    with pytest.raises(ValueError, match="threshold"):
        comfort_test(t, threshold_g=-1.0)


def test_nan_acceleration_fails_and_missing_dt_gives_no_time():
    r = comfort_test(make_traj([0.1, np.nan], dt=None))
    assert not r.passed and r.time_s is None


def test_steering_noise_bounds_and_zero():
    rng = np.random.default_rng(1)
    x = steering_noise(rng, (10000,), 0.2)
    assert np.all(np.abs(x) <= 0.2) and x.max() > 0.19 and x.min() < -0.19
    assert np.all(steering_noise(rng, (3,), 0.0) == 0)
    with pytest.raises(ValueError):
        steering_noise(rng, (3,), -0.1)


class FakeCourse(gym.Env):
    """31 sensors; trackPos integrates steering; the course ends after ``length`` steps, and the
    car leaves the track (terminated) if |trackPos| > 1. lat_acc_g is the applied steering."""

    def __init__(self, length, gain=0.5):
        self.length = length
        self.gain = gain
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def _obs(self):
        o = np.zeros(OBS_DIM, np.float32)
        o[0] = self.t
        o[IDX_TRACK_POS] = self.pos
        return o

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.pos = 0, 0.0
        return self._obs(), {"distRaced": 0.0, "lat_acc_g": 0.0, "lat_acc_proxy_g": 0.0, "success": False}

    def step(self, action):
        a = float(np.asarray(action).reshape(-1)[0])
        self.t += 1
        self.pos += self.gain * a
        off = abs(self.pos) > 1.0
        done = self.t >= self.length and not off
        info = {"distRaced": 10.0 * self.t, "lat_acc_g": a, "lat_acc_proxy_g": a / 10, "success": done}
        return self._obs(), 1.0, off or done, False, info


def fake_vector(lengths, gain=0.5):
    return gym.vector.SyncVectorEnv(
        [lambda L=L: FakeCourse(L, gain) for L in lengths], autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
    )


def test_rollout_stops_each_car_at_its_first_end_with_true_final_obs():
    venv = fake_vector([3, 5, 4])
    trajs = rollout_course(lambda o: np.zeros((o.shape[0], 1)), venv, num_cars=3, seed=0, meta={"id": "m"})
    assert [t.num_steps for t in trajs] == [3, 5, 4]
    for L, t in zip([3, 5, 4], trajs):
        assert t.success
        np.testing.assert_array_equal(t.observations[:, 0], np.arange(L + 1))  # true final obs, no reset data
        np.testing.assert_allclose(t.dist_raced, 10.0 * np.arange(1, L + 1))
        assert t.terminated[-1] and not t.terminated[:-1].any()
        assert t.meta["seed"] == 0 and t.meta["steer_noise"] == 0.0
    assert trajs[1].meta["id"] == "m_car1"


def test_rollout_noise_within_bounds_and_clipped_and_seeded():
    venv = fake_vector([50, 50], gain=0.01)

    def policy(o):
        return np.full((o.shape[0], 1), 0.995)  # near the lock: noise must be clipped

    trajs = rollout_course(policy, venv, num_cars=2, seed=7, steer_noise=0.2)
    for t in trajs:
        d = t.actions - t.actions_policy
        assert np.all(t.actions <= 1.0) and np.all(t.actions >= -1.0)
        assert np.all(d <= 0.005 + 1e-6) and np.all(d >= -0.2 - 1e-6)
        assert np.any(t.actions == 1.0)  # clipping happened
        np.testing.assert_array_equal(t.actions_policy, np.float32(0.995))  # stored as float32, exactly
    again = rollout_course(policy, venv, num_cars=2, seed=7, steer_noise=0.2)
    np.testing.assert_array_equal(again[0].actions, trajs[0].actions)
    other = rollout_course(policy, venv, num_cars=2, seed=8, steer_noise=0.2)
    assert not np.array_equal(other[0].actions, trajs[0].actions)


def test_rollout_records_off_track_failure():
    venv = fake_vector([100])
    t = rollout_course(lambda o: np.ones((o.shape[0], 1)), venv, num_cars=1)[0]
    assert t.num_steps == 3 and not t.success and t.terminated[-1]
    r = comfort_test(t)
    assert not r.passed and "did not reach" in r.reason


def test_max_abs_after_leaves_out_the_steps_that_end_within_the_start():
    from comfort_irl.rollout import max_abs_after

    v = np.array([-5.0, 1.0, -2.0, 0.5])  # value after step k, dt = 0.5 s: steps end at 0.5, 1.0, 1.5, 2.0 s
    assert max_abs_after(v, 0.5, 1.0) == 2.0  # steps ending at 0.5 and 1.0 s are the start
    assert max_abs_after(v, 0.5, 0.0) == 5.0
    assert max_abs_after(v, 0.02, 1.0) != max_abs_after(v, 0.02, 1.0)  # 4 steps of 20 ms: none left, NaN
    with pytest.raises(ValueError, match="control_dt_s"):
        max_abs_after(v, 0.0, 1.0)


def test_a_course_longer_than_the_registered_time_limit_is_rolled_out_to_its_end():
    """gym.make_vec keeps the registered spec's limit (EnvConfig's default, 2500 steps); the
    rollout must follow the env's own, longer one (transfer to a 2 km course once failed with "1
    car(s) still driving after 2501 steps"). 600 m at 30 km/h: 3,600 steps."""
    import numpy as np

    from comfort_irl.rollout import rollout_course
    from comfort_irl.sim import EnvConfig

    cfg = EnvConfig(track="straight", target_speed_kmh=30.0, max_episode_steps=4000)
    (traj,) = rollout_course(lambda obs: np.zeros((len(obs), 1)), cfg, seed=0, steer_noise=0.0)
    assert traj.success and 3400 < traj.num_steps < 4000
