"""Hand-built K-frame states and a short drive, for the tests of ``EnvConfig.frames`` in every face
(tests/sim/test_frames.py, tests/scr/test_scr_client_env.py)."""

from __future__ import annotations

import numpy as np

from comfort_irl.sim import lane_keeping_steer


def expected_state(frames_seen: list[np.ndarray], k: int, encoding: str) -> np.ndarray:
    """The K-frame state after the frames seen so far, built by hand (independent of sim.frames)."""
    window = [frames_seen[max(0, len(frames_seen) - k + j)] for j in range(k)]  # pads with frame 0
    if encoding == "delta":
        window = [window[j + 1] - window[j] for j in range(k - 1)] + [window[-1]]
    return np.concatenate(window).astype(np.float32)


def drive(env, steps: int, seed: int = 3) -> np.ndarray:
    """The observations of one episode (at most ``steps`` steps) under the lane keeper plus a slow sine."""
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for t in range(steps):
        obs, _, te, tr, _ = env.step(np.array([0.04 * np.sin(t / 7.0) + float(lane_keeping_steer(obs))], np.float32))
        out.append(obs)
        if te or tr:
            break
    return np.array(out)
