"""Rewards and the episode-end rule of the driving task: the one implementation every face calls.

The fused vector step (``env._env_block``), ``Simulator.episode_end`` and the SCR client env
(``scr.client_env``) all decide an episode's end with :func:`episode_end` and its reward with
the scalar rewards and :func:`end_reward` below, so they cannot drift apart.

Episode end: off track (|offset| > half width, i.e. |trackPos| > 1), backwards (cos(angle) < 0
or distRaced < 0), no progress (speedX cos(angle) < ``no_progress_kmh`` after
``no_progress_steps`` steps) fail; reaching the course end without failing is success. A
failed step's reward is ``FAIL_REWARD[kind]``; a successful one's ``FINISH_REWARD[kind]``
where ``FINISH_BONUS[kind]`` (kai), else the step keeps its own reward (tutorial).
"""

from __future__ import annotations

import math

import numpy as np

from .jit import jit, jit_inline
from .layout import HT, PSI, S, S0, D
from .observation import IDX_ANGLE, IDX_SPEED_X, IDX_TRACK_POS, OBS_DIM
from .sensors import _wrap

__all__ = [
    "REWARD_KINDS", "KAI_TERMS", "TUTORIAL_TERMS", "ORACLE_TERMS", "ORACLE_REF_G", "ORACLE_LAT_WEIGHT",
    "ORACLE_EXCESS_G", "ORACLE_EXCESS_WEIGHT", "FAIL_REWARD", "FINISH_REWARD", "FINISH_BONUS",
    "kai_scalar", "tutorial_scalar", "oracle_scalar", "kai_reward", "tutorial_reward", "oracle_reward",
    "off_track", "backwards", "stalled", "episode_end", "end_reward", "state_episode_ends", "end_flags",
]

REWARD_KINDS = ("kai", "tutorial", "oracle")
KAI_TERMS = ("angle", "trackPos", "speed", "yac")
TUTORIAL_TERMS = ("progress", "lateral", "off_centre")
ORACLE_TERMS = ("progress", "lat_acc", "excess")
# The oracle (an upper-bound control, never the method): it reads the simulator's physical a_y,
# which no policy state and no learned reward sees. Its form and weights were chosen on tuning
# seeds 900-909 (docs/decisions.md, "The oracle and the discriminating trainer (issue 31)").
ORACLE_REF_G = 0.3  # the paper's comfort threshold: the quadratic price is ORACLE_LAT_WEIGHT there
ORACLE_LAT_WEIGHT = 1.0
ORACLE_EXCESS_G = 0.25  # above this |a_y| a linear price per 0.01 g is added: the peak is what the test judges
ORACLE_EXCESS_WEIGHT = 0.5
FAIL_REWARD = (-10.0, -1.0, -10.0)  # kai, tutorial, oracle: off track, backwards, no progress
FINISH_REWARD = (10.0, np.nan, 10.0)  # kai, oracle: +10 at the course end; tutorial: the step's own reward
# whether FINISH_REWARD replaces the step's reward; decided here in Python, because compiled code
# runs with fastmath "nnan", which folds isnan(x) to False
FINISH_BONUS = tuple(not math.isnan(r) for r in FINISH_REWARD)


# --- rewards: the per-car formulas (Numba) and array functions over them ----------------------
@jit_inline
def kai_scalar(angle, pos, speed, yac):
    """gym_torcs_kai (2019): (reward, r_angle, r_trackPos, r_speed, r_Yac)."""
    r_angle = 1.0 / ((angle / 0.01) ** 2 + 1.0)
    r_pos = 1.0 / ((pos / 0.01) ** 2 + 1.0)
    r_speed = min(speed / 100.0, 1.0) if speed >= 0.0 else 0.0
    r_yac = 1.0 / (yac * yac + 1.0)  # eta = 1 km/h/s
    reward = 0.2 * r_angle + 0.2 * r_pos + 0.3 * r_speed + 0.3 * r_yac
    if abs(yac) > 5.0:
        reward = -min(abs(yac) / 250.0, 1.0)
    return reward, r_angle, r_pos, r_speed, r_yac


@jit_inline
def tutorial_scalar(angle, pos, speed):
    """TORCS DDPG tutorials: (reward, progress, lateral, off_centre), speeds in km/h."""
    progress = speed * math.cos(angle)
    lateral = -abs(speed * math.sin(angle))
    off_centre = -speed * abs(pos)
    return progress + lateral + off_centre, progress, lateral, off_centre


@jit_inline
def oracle_scalar(angle, speed, lat_acc_g):
    """The oracle control: (reward, progress, lat_acc, excess). progress = speedX cos(angle) / 100
    km/h (0.8 per step at 80 km/h); lat_acc = ORACLE_LAT_WEIGHT (a_y / ORACLE_REF_G)^2; excess =
    ORACLE_EXCESS_WEIGHT per 0.01 g of |a_y| above ORACLE_EXCESS_G; reward = progress - lat_acc - excess.
    lat_acc_g: the physical lateral acceleration over the step [g]."""
    progress = speed * math.cos(angle) / 100.0
    a = abs(lat_acc_g)
    lat = ORACLE_LAT_WEIGHT * (a / ORACLE_REF_G) ** 2
    excess = ORACLE_EXCESS_WEIGHT * max(a - ORACLE_EXCESS_G, 0.0) / 0.01
    return progress - lat - excess, progress, lat, excess


@jit
def _oracle_loop(angle, speed, lat, out):
    for i in range(angle.shape[0]):
        out[0, i], out[1, i], out[2, i], out[3, i] = oracle_scalar(angle[i], speed[i], lat[i])


@jit
def _kai_loop(angle, pos, speed, yac, out):
    for i in range(angle.shape[0]):
        out[0, i], out[1, i], out[2, i], out[3, i], out[4, i] = kai_scalar(angle[i], pos[i], speed[i], yac[i])


@jit
def _tutorial_loop(angle, pos, speed, out):
    for i in range(angle.shape[0]):
        out[0, i], out[1, i], out[2, i], out[3, i] = tutorial_scalar(angle[i], pos[i], speed[i])


def _obs_columns(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, ...]]:
    o = np.asarray(obs, dtype=np.float64)
    shape = o.shape[:-1]
    flat = o.reshape(-1, OBS_DIM)
    return (np.ascontiguousarray(flat[:, IDX_ANGLE]), np.ascontiguousarray(flat[:, IDX_TRACK_POS]),
            np.ascontiguousarray(flat[:, IDX_SPEED_X]), shape)


def kai_reward(obs: np.ndarray, yac_kmh_s: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """gym_torcs_kai (2019): 0.2 r_angle + 0.2 r_trackPos + 0.3 r_speed + 0.3 r_Yac, each of r_angle,
    r_trackPos, r_Yac = 1 / ((x / eta)^2 + 1) with eta = 0.01, 0.01, 1 km/h/s; r_speed =
    min(speedX / 100, 1) (0 when speedX < 0); |Yac| > 5 km/h/s gives -min(|Yac| / 250, 1) instead.
    Episode ends (off track, backwards, no progress: -10; course end: +10) are applied by
    :func:`end_reward`. obs: (..., 31); yac_kmh_s: Delta speedY / Delta t [km/h/s], broadcastable
    to obs[..., 0]."""
    angle, pos, speed, shape = _obs_columns(obs)
    yac = np.ascontiguousarray(np.broadcast_to(np.asarray(yac_kmh_s, dtype=np.float64), shape).reshape(-1))
    out = np.empty((5, angle.shape[0]))
    _kai_loop(angle, pos, speed, yac, out)
    return out[0].reshape(shape), {k: out[j + 1].reshape(shape) for j, k in enumerate(KAI_TERMS)}


def tutorial_reward(obs: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """TORCS DDPG tutorials: speedX cos(angle) - |speedX sin(angle)| - speedX |trackPos| (km/h).
    Episode ends (off track, backwards, no progress) give -1, applied by :func:`end_reward`."""
    angle, pos, speed, shape = _obs_columns(obs)
    out = np.empty((4, angle.shape[0]))
    _tutorial_loop(angle, pos, speed, out)
    return out[0].reshape(shape), {k: out[j + 1].reshape(shape) for j, k in enumerate(TUTORIAL_TERMS)}


def oracle_reward(obs: np.ndarray, lat_acc_g: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The oracle control's per-step reward (:func:`oracle_scalar`) from the sensors (speedX,
    angle) and the physical lateral acceleration [g] of each step, broadcastable to obs[..., 0].
    Episode ends (-10 failed, +10 at the course end) are applied by :func:`end_reward`."""
    angle, _, speed, shape = _obs_columns(obs)
    lat = np.ascontiguousarray(np.broadcast_to(np.asarray(lat_acc_g, dtype=np.float64), shape).reshape(-1))
    out = np.empty((4, angle.shape[0]))
    _oracle_loop(angle, speed, lat, out)
    return out[0].reshape(shape), {k: out[j + 1].reshape(shape) for j, k in enumerate(ORACLE_TERMS)}


# --- the episode-end rule ----------------------------------------------------------------------
@jit_inline
def off_track(offset, half_width):
    """The CG beyond an edge: |offset| > half_width (or |trackPos| > 1 with half_width 1)."""
    return abs(offset) > half_width


@jit_inline
def backwards(angle, dist_raced):
    """Facing against the track direction or behind the start."""
    return math.cos(angle) < 0.0 or dist_raced < 0.0


@jit_inline
def stalled(steps, progress_kmh, no_progress_steps, no_progress_kmh):
    """No progress: after ``no_progress_steps`` steps, speedX cos(angle) below ``no_progress_kmh``."""
    return steps > no_progress_steps and progress_kmh < no_progress_kmh


@jit_inline
def episode_end(offset, half_width, angle, dist_raced, steps, progress_kmh, no_progress_steps, no_progress_kmh,
                at_end):
    """(failed, success) of a step: failed = off track, backwards or stalled; success = the course
    end reached (``at_end``) without failing. The episode terminates when either is true.

    offset/half_width: the lateral position and the road's half width in one unit (the client
    passes trackPos and 1); angle: track direction - heading [rad]; progress_kmh: speedX cos(angle)
    as the sensors read it; steps: control steps since the reset, this one included."""
    failed = off_track(offset, half_width) or backwards(angle, dist_raced)
    failed = failed or stalled(steps, progress_kmh, no_progress_steps, no_progress_kmh)
    return failed, at_end and not failed


@jit_inline
def end_reward(reward, failed, success, fail_reward, finish_reward, finish_bonus):
    """The step's reward after the episode end: ``fail_reward`` when failed, ``finish_reward``
    on success when ``finish_bonus`` (``FINISH_BONUS[kind]``), else ``reward`` unchanged."""
    if failed:
        return fail_reward
    if success and finish_bonus:
        return finish_reward
    return reward


@jit
def state_episode_ends(st, obs, half_width, length, steps, no_progress_steps, no_progress_kmh, failed, success,
                       b0, b1):
    """:func:`episode_end` of cars b0..b1-1 read from the kernel state (offset, heading, distance,
    course end) and the float32 sensors ``obs`` (speedX, angle: the progress a client sees)."""
    for i in range(b0, b1):
        angle = float(obs[i, IDX_ANGLE])
        speed = float(obs[i, IDX_SPEED_X])
        failed[i], success[i] = episode_end(
            st[D, i], half_width, _wrap(st[HT, i] - st[PSI, i]), st[S, i] - st[S0, i], steps[i],
            speed * math.cos(angle), no_progress_steps, no_progress_kmh, st[S, i] >= length)


@jit
def end_flags(st, half_width, length, off, back, fin):
    """Per car: off track, backwards, at the course end (the parts of the rule that need no step count)."""
    for i in range(st.shape[1]):
        off[i] = off_track(st[D, i], half_width)
        back[i] = backwards(_wrap(st[HT, i] - st[PSI, i]), st[S, i] - st[S0, i])
        fin[i] = st[S, i] >= length
