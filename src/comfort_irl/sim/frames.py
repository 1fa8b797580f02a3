"""The state with history: the last K sensor frames as one observation (``EnvConfig.frames``).

LogReg-IRL's identity ln π(x′|x)/b(x′|x) = −q(x) − γV(x′) + V(x) holds for any Markov state x. One
31-sensor frame holds neither the steering rate nor the lateral acceleration; K ≥ 2 frames do
(Δ speedY / Δt is the paper's own a_y proxy), so a state cost q̃(x) can price them.

Layout of a K-frame observation, K·31 float32 values, **oldest frame first** and the newest last,
so ``current_frame(x)`` (the last 31 values) is always the car's present sensors:

* ``encoding = "stack"``: [x_{t−K+1}, …, x_{t−1}, x_t].
* ``encoding = "delta"``: [x_{t−K+2} − x_{t−K+1}, …, x_t − x_{t−1}, x_t]: the same information,
  the older blocks as differences (the rate of each sensor over a control step, oldest first).

At an episode's start the history is padded by repeating the first frame (so a "delta" block is
0 there). One function builds the K-frame states: the envs (``FrameHistory``), the SCR client and
the dataset loader (``stack_episode``) all call it, so a state built from a recorded 31-sensor
episode equals the one the env returned while driving it.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .observation import OBS_DIM, mirror_map

__all__ = ["ENCODINGS", "FrameHistory", "stack_episode", "current_frame", "frame_mirror_map", "frame_count",
           "check_frames", "frame_sensor_names"]

ENCODINGS = ("stack", "delta")


def check_frames(frames: int, encoding: str) -> None:
    """``ValueError`` naming the bad setting unless ``frames`` ≥ 1 and ``encoding`` is known."""
    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1:
        raise ValueError(f"env.frames = {frames!r}: expected a whole number of sensor frames >= 1 (1: the paper's 31 sensors)")
    if encoding not in ENCODINGS:
        raise ValueError(f"env.frame_encoding = {encoding!r}: expected one of {list(ENCODINGS)}")


def _encode(window: np.ndarray, encoding: str) -> np.ndarray:
    """(..., K, D) frames oldest first → (..., K·D) in ``encoding``."""
    if encoding == "delta" and window.shape[-2] > 1:
        window = np.concatenate([np.diff(window, axis=-2), window[..., -1:, :]], axis=-2)
    return window.reshape(*window.shape[:-2], -1)


def stack_episode(frames_obs: np.ndarray, frames: int, encoding: str = "stack") -> np.ndarray:
    """The K-frame states of one recorded episode: (T+1, D) frames → (T+1, K·D) float32, row t the
    state after frame t (padded at the start by repeating frame 0), as the env returned them."""
    check_frames(frames, encoding)
    obs = np.asarray(frames_obs, dtype=np.float32)
    if obs.ndim != 2 or obs.shape[0] < 1:
        raise ValueError(f"stack_episode: expected (T+1, D) frames, got shape {obs.shape}")
    if frames == 1:
        return obs.copy()
    padded = np.concatenate([np.repeat(obs[:1], frames - 1, axis=0), obs])
    idx = np.arange(obs.shape[0])[:, None] + np.arange(frames)[None, :]
    return _encode(padded[idx], encoding).astype(np.float32)


def current_frame(x: np.ndarray, dim: int = OBS_DIM) -> np.ndarray:
    """The present sensors (the last ``dim`` values) of K-frame states of shape (..., K·dim)."""
    x = np.asarray(x)
    if x.shape[-1] % dim:
        raise ValueError(f"current_frame: {x.shape[-1]} values are not whole frames of {dim} sensors")
    return x[..., -dim:]


def frame_count(obs_dim: int, dim: int = OBS_DIM) -> int:
    """K for an observation of ``obs_dim`` values; ``ValueError`` unless it is whole frames."""
    if obs_dim < dim or obs_dim % dim:
        raise ValueError(f"an observation of {obs_dim} values is not a whole number of {dim}-sensor frames")
    return obs_dim // dim


def frame_mirror_map(frames: int, track_angles_deg: Sequence[float] | None = None) -> tuple[tuple[int, ...], tuple[float, ...]]:
    """The left-right mirror of a K-frame state as ``(perm, sign)``: each frame (or difference of
    frames: the mirror is linear) mirrored by ``observation.mirror_map`` within its own block."""
    perm1, sign1 = mirror_map(*(() if track_angles_deg is None else (tuple(track_angles_deg),)))
    perm = tuple(k * OBS_DIM + p for k in range(frames) for p in perm1)
    return perm, tuple(sign1) * frames


def frame_sensor_names(frames: int, encoding: str = "stack") -> tuple[str, ...]:
    """Names of the K·31 values: the present frame's are the sensors' own (``speedY``); an older
    frame's carry its lag (``speedY@t-1``), a difference block a Δ (``ΔspeedY`` is x_t − x_{t−1},
    ``ΔspeedY@t-1`` is x_{t−1} − x_{t−2})."""
    from .observation import SENSOR_NAMES

    check_frames(frames, encoding)
    out = []
    for k in range(frames - 1):
        lag = frames - 1 - k  # the block's newest frame is t - (lag - 1) for a difference, t - lag for a raw frame
        for n in SENSOR_NAMES:
            out.append(f"{n}@t-{lag}" if encoding == "stack" else (f"Δ{n}" if lag == 1 else f"Δ{n}@t-{lag - 1}"))
    return (*out, *SENSOR_NAMES)


class FrameHistory:
    """The last K frames of N cars and their K-frame observations (module docstring).

    ``reset(idx, first)`` fills the history of cars ``idx`` with their first frame repeated;
    ``push(frames)`` appends every car's new frame. Both return the (N, K·D) observations.
    """

    def __init__(self, num_cars: int, frames: int, encoding: str = "stack", dim: int = OBS_DIM) -> None:
        check_frames(frames, encoding)
        self.frames, self.encoding, self.dim = int(frames), encoding, int(dim)
        self._window = np.zeros((int(num_cars), self.frames, self.dim), dtype=np.float32)

    def reset(self, idx: np.ndarray, first: np.ndarray) -> np.ndarray:
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        first = np.asarray(first, dtype=np.float32).reshape(len(idx), self.dim)
        self._window[idx] = first[:, None, :]
        return self.observation()

    def push(self, frames: np.ndarray) -> np.ndarray:
        f = np.asarray(frames, dtype=np.float32).reshape(self._window.shape[0], self.dim)
        if self.frames > 1:
            self._window[:, :-1] = self._window[:, 1:]
        self._window[:, -1] = f
        return self.observation()

    def observation(self) -> np.ndarray:
        return _encode(self._window, self.encoding).astype(np.float32, copy=False)
