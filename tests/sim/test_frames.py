"""The K-frame state (``EnvConfig.frames``): in every face it equals the last K single-frame
observations (oldest first, padded with the first frame), the loader builds the same states from
a recorded episode, and the mirror, the normaliser and the spaces follow the frames."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from comfort_irl.rollout.normalization import ObsNormalizer
from comfort_irl.sim import EnvConfig, make_env, make_vector_env
from comfort_irl.sim.frames import (FrameHistory, current_frame, frame_count, frame_mirror_map, frame_sensor_names,
                                    stack_episode)
from comfort_irl.sim.observation import OBS_DIM, SENSOR_NAMES, mirror_map

sys.path.insert(0, str(Path(__file__).parents[1]))
from frame_states import drive, expected_state  # noqa: E402


@pytest.mark.parametrize("encoding", ["stack", "delta"])
@pytest.mark.parametrize("k", [2, 3])
def test_single_env_state_is_the_last_k_frames(k, encoding):
    one = drive(make_env(EnvConfig()), 60)
    many = drive(make_env(EnvConfig(frames=k, frame_encoding=encoding)), 60)
    assert many.shape == (len(one), k * OBS_DIM)
    for t in range(len(one)):
        np.testing.assert_array_equal(many[t], expected_state(list(one[: t + 1]), k, encoding))


def test_k1_is_the_paper_observation_bit_for_bit():
    np.testing.assert_array_equal(drive(make_env(EnvConfig()), 40), drive(make_env(EnvConfig(frames=1)), 40))


@pytest.mark.parametrize("encoding", ["stack", "delta"])
def test_vector_env_state_and_autoreset(encoding):
    k, n = 3, 2
    cfg1, cfgk = EnvConfig(max_episode_steps=15), EnvConfig(max_episode_steps=15, frames=k, frame_encoding=encoding)
    v1, vk = make_vector_env(cfg1, num_envs=n), make_vector_env(cfgk, num_envs=n)
    o1, _ = v1.reset(seed=5)
    ok, _ = vk.reset(seed=5)
    seen = [[o1[i]] for i in range(n)]
    ended = 0
    for t in range(40):
        a = np.array([[0.02], [-0.03]], np.float32) * np.cos(t / 5.0)
        o1, _, te1, tr1, info1 = v1.step(a)
        ok, _, tek, trk, infok = vk.step(a)
        np.testing.assert_array_equal(te1 | tr1, tek | trk)
        for i in range(n):
            if te1[i] or tr1[i]:
                ended += 1
                seen[i].append(info1["final_obs"][i])
                np.testing.assert_array_equal(infok["final_obs"][i], expected_state(seen[i], k, encoding))
                seen[i] = [o1[i]]  # the new episode's first frame, padded again
            else:
                seen[i].append(o1[i])
            np.testing.assert_array_equal(ok[i], expected_state(seen[i], k, encoding))
    assert ended >= n  # the autoreset path ran for every car


def test_observation_space_tiles_the_sensor_bounds():
    stack = make_env(EnvConfig(frames=3)).observation_space
    one = make_env(EnvConfig()).observation_space
    assert stack.shape == (93,)
    np.testing.assert_array_equal(stack.low, np.tile(one.low, 3))
    np.testing.assert_array_equal(stack.high, np.tile(one.high, 3))
    delta = make_env(EnvConfig(frames=3, frame_encoding="delta")).observation_space
    assert np.all(np.isinf(delta.low[:62])) and np.all(np.isinf(delta.high[:62]))
    np.testing.assert_array_equal(delta.low[62:], one.low)


def test_bad_frames_setting_names_it():
    with pytest.raises(ValueError, match="env.frames = 0"):
        EnvConfig(frames=0)
    with pytest.raises(ValueError, match="env.frame_encoding"):
        EnvConfig(frames=2, frame_encoding="fft")


@pytest.mark.parametrize("encoding", ["stack", "delta"])
def test_stack_episode_matches_a_hand_built_episode(encoding):
    rng = np.random.default_rng(0)
    ep = rng.normal(size=(6, OBS_DIM)).astype(np.float32)
    got = stack_episode(ep, 3, encoding)
    assert got.shape == (6, 3 * OBS_DIM)
    for t in range(6):
        np.testing.assert_array_equal(got[t], expected_state(list(ep[: t + 1]), 3, encoding))
    np.testing.assert_array_equal(current_frame(got), ep)
    np.testing.assert_array_equal(stack_episode(ep, 1), ep)


def test_mirror_of_a_k_frame_state_is_the_k_mirrored_frames():
    perm1, sign1 = mirror_map()
    perm, sign = frame_mirror_map(3)
    rng = np.random.default_rng(1)
    frames = rng.normal(size=(3, OBS_DIM))
    x = frames.reshape(-1)
    mirrored = np.asarray(sign) * x[list(perm)]
    want = np.concatenate([np.asarray(sign1) * f[list(perm1)] for f in frames])
    np.testing.assert_array_equal(mirrored, want)
    # linear, so the mirror of a delta state is the delta of the mirrored frames
    d = np.concatenate([frames[1] - frames[0], frames[2] - frames[1], frames[2]])
    md = np.concatenate([np.asarray(sign1) * (f[list(perm1)]) for f in (frames[1] - frames[0], frames[2] - frames[1], frames[2])])
    np.testing.assert_array_equal(np.asarray(sign) * d[list(perm)], md)


def test_torcs_normaliser_per_frame():
    one = ObsNormalizer.torcs()
    three = ObsNormalizer.torcs(frames=3)
    np.testing.assert_array_equal(three.offset, np.tile(one.offset, 3))
    np.testing.assert_array_equal(three.scale, np.tile(one.scale, 3))
    delta = ObsNormalizer.torcs(frames=2, encoding="delta")
    np.testing.assert_array_equal(delta.offset, np.r_[np.zeros(OBS_DIM), one.offset])  # a difference has no offset
    np.testing.assert_array_equal(delta.scale, np.tile(one.scale, 2))


def test_names_and_counts():
    names = frame_sensor_names(2)
    assert names[:OBS_DIM] == tuple(f"{n}@t-1" for n in SENSOR_NAMES) and names[OBS_DIM:] == SENSOR_NAMES
    assert frame_sensor_names(3, "delta")[OBS_DIM + 4] == "ΔspeedY"
    assert frame_sensor_names(3, "delta")[4] == "ΔspeedY@t-1"
    assert frame_count(93) == 3
    with pytest.raises(ValueError, match="whole number"):
        frame_count(40)


def test_frame_history_resets_one_car_only():
    h = FrameHistory(2, 2)
    h.reset(np.arange(2), np.stack([np.zeros(OBS_DIM), np.ones(OBS_DIM)]))
    h.push(np.stack([np.full(OBS_DIM, 2.0), np.full(OBS_DIM, 3.0)]))
    obs = h.reset(np.array([1]), np.full((1, OBS_DIM), 9.0))
    np.testing.assert_array_equal(obs[0], np.r_[np.zeros(OBS_DIM), np.full(OBS_DIM, 2.0)])
    np.testing.assert_array_equal(obs[1], np.full(2 * OBS_DIM, 9.0))
