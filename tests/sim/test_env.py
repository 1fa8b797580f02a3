"""The Gymnasium faces: registration, check_env, vector == singles, seeds, bad actions, episode ends."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import comfort_irl  # noqa: F401  (registers the ids)
from comfort_irl.sim import EnvConfig, ZCourseVectorEnv, lane_keeping_steer, make_env, make_vector_env
from comfort_irl.sim.demo import run_demo

ID = "comfort_irl/ZCourse-v0"
NOISY = dict(start_offset_noise_m=1.0, start_yaw_noise_rad=0.02)


def test_check_env_on_the_registered_id():
    env = gym.make(ID)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.spec.max_episode_steps == EnvConfig().max_episode_steps
    env.close()


def test_make_vec_uses_the_vector_entry_point():
    venv = gym.make_vec(ID, num_envs=5)
    assert isinstance(venv.unwrapped, ZCourseVectorEnv)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    obs, info = venv.reset(seed=0)
    assert obs.shape == (5, 31) and obs.dtype == np.float32
    assert info["distRaced"].shape == (5,)
    venv.close()


def test_vector_env_equals_single_envs_with_the_same_seeds():
    n, seed, steps = 4, 123, 120
    venv = gym.make_vec(ID, num_envs=n, **NOISY)
    singles = [gym.make(ID, **NOISY) for _ in range(n)]
    vobs, _ = venv.reset(seed=seed)
    sobs = np.stack([e.reset(seed=seed + i)[0] for i, e in enumerate(singles)])
    np.testing.assert_array_equal(vobs, sobs)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        act = rng.uniform(-0.05, 0.05, (n, 1)).astype(np.float32)
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(act)
        for i, e in enumerate(singles):
            o, r, te, tr, inf = e.step(act[i])
            if te or tr:
                np.testing.assert_array_equal(vinfo["final_obs"][i], o)
                o, _ = e.reset()
            else:
                assert vinfo["distRaced"][i] == inf["distRaced"]
            np.testing.assert_array_equal(vobs[i], o)
            assert vrew[i] == pytest.approx(r) and vterm[i] == te


def test_seeded_runs_are_identical():
    def run(seed):
        env = gym.make(ID, **NOISY)
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(1)
        out = [obs]
        for _ in range(60):
            obs, *_ = env.step(rng.uniform(-0.1, 0.1, 1).astype(np.float32))
            out.append(obs)
        return np.stack(out)

    np.testing.assert_array_equal(run(7), run(7))
    assert not np.array_equal(run(7), run(8))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(bad):
    env = gym.make(ID)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([bad], dtype=np.float32))
    venv = gym.make_vec(ID, num_envs=2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        venv.step(np.array([[0.0], [bad]], dtype=np.float32))


def test_out_of_range_action_is_clipped():
    a, b = gym.make(ID), gym.make(ID)
    a.reset(seed=0)
    b.reset(seed=0)
    oa = a.step(np.array([5.0], dtype=np.float32))[0]
    ob = b.step(np.array([1.0], dtype=np.float32))[0]
    np.testing.assert_array_equal(oa, ob)


def test_lane_keeper_finishes_the_zcourse_comfortably():
    env = make_env(EnvConfig())
    obs, info = env.reset(seed=0)
    keys = {"distRaced", "lat_acc_g", "lat_acc_proxy_g", "success", "time", "x", "y"}
    assert keys <= set(info)
    max_ay = 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(lane_keeping_steer(obs)[None].astype(np.float32))
        max_ay = max(max_ay, abs(info["lat_acc_g"]))
        if terminated or truncated:
            break
    assert terminated and info["success"] and info["distRaced"] >= 600.0
    assert set(info["rewards"]) == {"angle", "trackPos", "speed", "yac"}
    assert reward == 10.0  # kai: course end
    assert 0.09 < max_ay < 0.3  # the arcs need v^2/R = 0.10 g at 80 km/h


def test_unsteered_car_is_terminated_off_the_left_edge():
    env = make_env(EnvConfig(reward="tutorial"))
    obs, _ = env.reset(seed=0)
    while True:
        obs, reward, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        if terminated or truncated:
            break
    assert terminated and not info["success"] and obs[25] > 1.0 and info["distRaced"] < 300.0
    assert reward == -1.0 and set(info["rewards"]) == {"progress", "lateral", "off_centre"}


def test_vector_autoreset_same_step_and_truncation():
    venv = make_vector_env(EnvConfig(max_episode_steps=30), num_envs=3, seed=0)
    for _ in range(29):
        obs, rew, term, trunc, info = venv.step(np.zeros((3, 1), np.float32))
        assert not trunc.any()
    obs, rew, term, trunc, info = venv.step(np.zeros((3, 1), np.float32))
    assert trunc.all() and not term.any()
    assert info["_final_obs"].all() and info["final_obs"][0].shape == (31,)
    assert info["final_info"]["distRaced"][0] > 10.0 and info["distRaced"][0] == 0.0
    np.testing.assert_allclose(obs[:, 25], 0.0)  # already the next episode's first observation
    assert venv.unwrapped.simulator.dist_raced.max() == 0.0


def test_render_rgb_array():
    env = gym.make(ID, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    assert (frame == np.array([220, 30, 30], np.uint8)).all(axis=-1).any()  # the car


def test_unknown_config_field_is_refused():
    with pytest.raises(TypeError, match="unknown EnvConfig"):
        gym.make(ID, no_such_field=1)


def test_run_demo_writes_both_figures(tmp_path):
    out = run_demo(tmp_path, threshold_g=0.3)
    assert out["success"] and out["comfortable"]
    assert (tmp_path / "lat_acc.png").stat().st_size > 0 and (tmp_path / "path.png").stat().st_size > 0


def test_mirror_map_is_the_physics_left_right_mirror():
    """Two cars started and steered as mirror images (offset, yaw and steering of opposite
    sign) stay mirror images: every car-state sensor exactly, the range finders as long as the
    track they see is symmetric (the Z course's first straight)."""
    from comfort_irl.sim.env import EnvConfig, build_simulator
    from comfort_irl.sim.observation import IDX_TRACK, mirror_map

    perm, sign = mirror_map()
    perm, sign = np.asarray(perm), np.asarray(sign)
    assert np.array_equal(perm[perm], np.arange(31)) and np.all(sign * sign[perm] == 1)  # an involution
    sim = build_simulator(EnvConfig(), 2)
    sim.reset(None, None, offset_m=np.array([0.3, -0.3]), yaw_rad=np.array([0.01, -0.01]), speed_kmh=80.0)
    track = np.zeros(31, dtype=bool)
    track[IDX_TRACK] = True
    for t in range(40):
        obs = sim.observe()
        mirrored = obs[0][perm] * sign
        np.testing.assert_array_equal(mirrored[~track], obs[1][~track])
        if t <= 5:
            np.testing.assert_array_equal(mirrored[track], obs[1][track])
        assert np.abs(obs[0] - obs[1]).max() > 1.0  # the two cars are not simply the same
        sim.step(np.array([0.02, -0.02]), np.array([0.3, 0.3]), np.array([0.0, 0.0]), np.array([4, 4]))
    with pytest.raises(ValueError, match="not symmetric"):
        mirror_map((-80.0, *mirror_map.__defaults__[0][1:]))
