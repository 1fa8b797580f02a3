"""The three faces of the episode-end rule agree: the fused vector step (ZCourseEnv),
``Simulator.episode_end`` and the SCR client env, on each case (normal step, off track,
backwards, no progress, finished), for both rewards. Each case puts the car into a state by
``Simulator.reset`` right after the episode's reset, on the env's simulator and on the server's
car alike, then steps once with steering 0."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from comfort_irl.scr.client_env import SCRClientEnv
from comfort_irl.scr.server import SCRServer, ServerConfig
from comfort_irl.sim import EnvConfig, ZCourseEnv
from comfort_irl.scr.client_env import SCR_REWARDS
from comfort_irl.sim.episode import FAIL_REWARD, FINISH_BONUS, FINISH_REWARD, REWARD_KINDS
from comfort_irl.sim.track import load_track

TRACK = load_track("zcourse")
CASES = {  # name: (EnvConfig overrides, Simulator.reset pose, expected (terminated, success))
    "normal": ({}, None, (False, False)),
    "off_track": ({}, dict(offset_m=TRACK.half_width_m + 0.3, speed_kmh=80.0), (True, False)),
    "backwards": ({}, dict(yaw_rad=3.0, speed_kmh=80.0), (True, False)),
    "no_progress": ({"no_progress_steps": 0}, dict(speed_kmh=0.0), (True, False)),
    "finished": ({}, dict(s_m=TRACK.length_m - 0.2, speed_kmh=80.0), (True, True)),
}


@pytest.fixture(scope="module")
def server():
    rng = np.random.default_rng()
    for _ in range(50):
        try:
            srv = SCRServer(ServerConfig(port=int(rng.integers(20000, 60000)), reply_timeout_s=5.0,
                                         client_timeout_s=60.0, seed=0), env_config=EnvConfig()).start()
            break
        except OSError:
            continue
    yield srv
    srv.close()


def _put(sim, pose) -> None:
    if pose is not None:
        sim.reset(np.array([0]), **pose)


@pytest.mark.parametrize("reward", SCR_REWARDS)  # the oracle reads the physical a_y: built-in only
@pytest.mark.parametrize("case", list(CASES))
def test_the_three_faces_agree(server, case, reward):
    overrides, pose, expected = CASES[case]
    cfg = dataclasses.replace(EnvConfig(reward=reward), **overrides)

    env = ZCourseEnv(cfg)  # the fused vector step, one car
    env.reset(seed=0)
    _put(env.simulator, pose)
    _, r_env, term_env, _, info_env = env.step(np.zeros(1, np.float32))
    face_env = (term_env, bool(info_env["success"]))

    steps = env.unwrapped._core.steps
    term_sim, ok_sim = env.simulator.episode_end(steps, cfg.no_progress_steps, cfg.no_progress_kmh)
    face_sim = (bool(term_sim[0]), bool(ok_sim[0]))

    client = SCRClientEnv("127.0.0.1", server.ports[0], cfg, connect_timeout_s=30.0, step_timeout_s=30.0)
    try:
        client.reset(seed=0)
        _put(server._cars[0].sim.sim, pose)  # the server waits for our controls: its car is ours to set
        _, r_scr, term_scr, _, info_scr = client.step(np.zeros(1, np.float32))
    finally:
        client.close()
    face_scr = (term_scr, bool(info_scr["success"]))

    assert face_env == face_sim == face_scr == expected
    kind = REWARD_KINDS.index(reward)
    if expected == (True, False):
        assert r_env == r_scr == FAIL_REWARD[kind]
    elif expected == (True, True) and FINISH_BONUS[kind]:
        assert r_env == r_scr == FINISH_REWARD[kind]
    else:  # the step's own reward, to the protocol's printed precision
        # tol: empirical, not derived: one step's reward from the printed observation (6 significant
        # digits) against the built-in one: the kai terms' slopes reach 13 per rad or trackPos unit,
        # and its Yac is a difference of two printed speedY over 20 ms
        assert np.isfinite(r_env) and r_scr == pytest.approx(r_env, rel=1e-4, abs=1e-4)


def test_the_scr_client_refuses_the_oracle():
    """No SCR server sends the physical a_y, so a client cannot pay the oracle's reward."""
    with pytest.raises(ValueError, match="physical a_y"):
        SCRClientEnv("127.0.0.1", 1, EnvConfig(reward="oracle"))
