"""A Gymnasium env that drives any SCR server: TORCS patched with ``scr_server``, or ours.

``SCRClientEnv`` has the built-in env's contract (``comfort_irl.sim.env.ZCourseEnv``): the same
observation (the 31 sensors, float32, or the last ``EnvConfig.frames`` of them) and action (steering in [-1, 1]) spaces, the same
speed/gear controller fed the observation, the same rewards and episode ends, the same info
keys. What differs is where the numbers come from:

* The state arrives as text with six significant digits (TORCS's ``ostream << float``), so
  observations, rewards and the controller's inputs agree with the built-in env to that
  printed precision. Controls go out with full precision.
* ``reset(seed=n)`` sends ``n`` in the init message as our ``(seed n)`` extension group: our
  server then draws the episode's start from ``default_rng(n)`` exactly as the built-in env
  does, and ``reset()`` without a seed continues the car's generator, as the built-in env
  continues its ``np_random``. TORCS ignores the group (its starts do not depend on a seed).
* Between episodes the env asks for a restart, ``(meta 1)``, waits (bounded) for
  ``***restart***`` and identifies again; after ``***shutdown***`` (the race is over) it just
  identifies again, retrying (every ``retry_s``, 0.1 s) until ``connect_timeout_s`` so that a
  supervisor may restart TORCS (``comfort-irl torcs serve`` starts a new race after each end).
* The course coordinate ``s`` is ``distFromStart`` where that lies on the course or its
  run-off (``[0, length + RUNOFF_M]``: always on our server, and on a TORCS export of the
  course once the car has crossed the start line, where both agree), else ``distRaced``: TORCS's
  car starts on the grid behind the line, where ``distFromStart`` is about the loop's length and
  ``distRaced`` slightly negative. The course ends at ``s >= course length``, whatever track
  the server runs (on a TORCS track that is not the course's export ``s`` is still the distance
  raced from the line, so a first step no longer reads as the course's end).
* ``info["lat_acc_g"]``, the physical a_y = dvy/dt + vx r, needs the yaw rate, which SCR does
  not send: it is estimated as dvy/dt + vx (d heading_track / dt - d angle / dt), the track's
  heading taken at ``s`` on the configured track (``EnvConfig.track``; a TORCS track
  exported from it by ``comfort_irl.torcs`` has the same geometry from the start line on); with
  ``track=None`` (an unknown TORCS track) it is NaN. ``lat_acc_proxy_g`` (Delta speedY / Delta
  t) is exact.  ``x`` and ``y`` are not in the protocol, so not in ``info``.
* Delta t is the server's clock, the change of ``curLapTime`` between the two states (TORCS
  calls its robots when at least 0.02 s of its 0.002 s steps have passed, which in float
  arithmetic gives 0.020 and 0.022 s alternately); where that change is not usable (a new lap
  resets the clock) it is ``control_dt`` times the control steps the transition spans.
* TORCS timing: when our reply is late (the server waits ``reply_timeout`` for it, TORCS 10 ms)
  the server steps on with the last controls; the env then reads past the queued states, uses
  the newest, computes the lateral accelerations over the steps it spans, and reports how many
  it skipped in ``info["scr_skipped_states"]``. Serve with a long reply timeout for training.
* ``success``: the configured course's end reached (``s >= its length``), or, with
  ``track=None``, the server's ``***shutdown***`` at the end of the race. When ``s``
  is within its printed precision of the end, the env waits up to ``finish_wait_s`` for the
  ``***shutdown***`` our server sends right after the final state, and decides by it.
* The built-in "behind the start" end (distRaced < 0) counts from the episode's first state
  when that lies behind the line (TORCS's grid), so the start itself is not an end.
* Off the road TORCS's robot and our server send every range finder as -1; the episode then
  ends as in the built-in env (|trackPos| > 1: failed).

Every wait is bounded: no answer to the identification within ``connect_timeout_s`` raises
:class:`~comfort_irl.scr.connection.SCRConnectionError` naming host:port.

A server that goes silent mid-episode (no state within ``step_timeout_s`` of our controls, or
its port unreachable: a TORCS race killed and restarted by its supervisor, a ``comfort-irl serve``
restarted on the same port) is identified again from a fresh socket, waiting up to
``connect_timeout_s``. The interrupted episode ends there as truncated: the step returns the
last observation, reward 0, and ``info["scr_reconnected"] = True`` with ``info["scr_reconnects"]``,
the env's count so far; the next ``reset()`` without a seed starts from the restarted race's
first state (with a seed it restarts the race, as always). At most ``max_reconnects`` in a row
without an answered step between them (0: never); a server that does not answer again within
``connect_timeout_s``, or keeps going silent, raises SCRConnectionError (one line).

Build envs for the pipeline with :func:`make_scr_env` / :func:`make_scr_vector_env` from a
``--simulator scr://HOST:PORT`` string (:func:`parse_simulator_uri`).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from ..sim.address import BUILTIN
from ..sim.controller import ControllerParams, speed_gear_control
from ..sim.env import EnvConfig, observation_space
# the built-in env's rewards and episode-end rule itself, so both faces cannot drift apart
from ..sim.episode import FAIL_REWARD, FINISH_BONUS, FINISH_REWARD, REWARD_KINDS, end_reward, episode_end, kai_reward, tutorial_reward

SCR_REWARDS = ("kai", "tutorial")  # the rewards the sensors a client receives are enough for
from ..sim.layout import KMH
from ..sim.track import RUNOFF_M
from ..sim.frames import FrameHistory
from ..sim.observation import IDX_ANGLE, IDX_GEAR, IDX_RPM, IDX_SPEED_X, IDX_SPEED_Y, IDX_TRACK_POS, OBS_DIM
from ..sim.vehicle import GRAVITY
from . import codec
from .codec import CarControl, CarState
from .connection import SCRConnection, SCRConnectionError, SCRServerSilent, parse_simulator_uri

__all__ = [
    "SCRClientEnv",
    "SCRConnectionError",
    "parse_simulator_uri",
    "is_scr_uri",
    "make_scr_env",
    "make_scr_vector_env",
]

log = logging.getLogger(__name__)



def _step_dt(t0: float, t1: float, nominal: float) -> float:
    """The time between two states: the server's clock (curLapTime) when it advanced by a
    plausible amount (more than 0, at most twice the nominal span), else ``nominal``."""
    dt = t1 - t0
    return dt if 0.0 < dt <= 2.0 * nominal else nominal


def is_scr_uri(simulator: str | None) -> bool:
    """Whether a ``--simulator`` value names an SCR server (``scr://...``)."""
    return isinstance(simulator, str) and simulator != BUILTIN


class SCRClientEnv(gym.Env):
    """The driving task of ``ZCourseEnv``, played on an SCR server at ``host:port``.

    Arguments: host, port of the car's server port; ``cfg`` the task (reward, target speed,
    control step, time limit via :func:`make_scr_env`, range-finder angles sent in the init,
    track used for the course end and the a_y estimate; ``track=None`` for an unknown TORCS
    track); ``controller`` the speed/gear controller's parameters; timeouts in seconds.

    Spaces, reward, episode ends and info keys: see ``comfort_irl.sim.env.ZCourseEnv`` and the
    module docstring here for what SCR changes.
    """

    metadata = {"render_modes": []}

    def __init__(self, host: str = "127.0.0.1", port: int = codec.DEFAULT_PORT, cfg: EnvConfig | None = None, *,
                 track: str | None | bool = True, controller: ControllerParams | None = None,
                 client_id: str = codec.CLIENT_ID, connect_timeout_s: float = 10.0, step_timeout_s: float = 10.0,
                 restart_timeout_s: float = 5.0, finish_wait_s: float = 0.02, retry_s: float = 0.1,
                 max_reconnects: int = 3) -> None:
        self.cfg = cfg or EnvConfig()
        if self.cfg.reward not in SCR_REWARDS:
            raise ValueError(f"SCRClientEnv: reward {self.cfg.reward!r} reads the built-in simulator's physical a_y, which "
                             f"an SCR server does not send; expected one of {list(SCR_REWARDS)}")
        self.controller = controller or ControllerParams()
        self.observation_space = observation_space(self.cfg.frames, self.cfg.frame_encoding)
        # the env steps on one 31-sensor frame; what it returns is the K-frame state of EnvConfig.frames
        self._history = FrameHistory(1, self.cfg.frames, self.cfg.frame_encoding)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.cfg.control_dt)}
        if track is True:
            track = self.cfg.track
        self.track = None
        if track:
            from ..sim.track import load_track

            self.track = load_track(track)
        self.restart_timeout_s = float(restart_timeout_s)
        if not isinstance(max_reconnects, int) or max_reconnects < 0:
            raise ValueError(f"SCRClientEnv.max_reconnects: expected an int >= 0, got {max_reconnects!r}")
        self.max_reconnects = max_reconnects
        self.reconnects = 0  # times the server went silent mid-episode and was identified again
        self._in_a_row = 0  # reconnections since the last answered step
        self._pending: CarState | None = None  # the restarted race's first state, for the next reset()
        self.finish_wait_s = float(finish_wait_s)
        self._conn = SCRConnection(host, port, angles_deg=self.cfg.track_angles_deg, client_id=client_id,
                                   connect_timeout_s=connect_timeout_s, step_timeout_s=step_timeout_s,
                                   retry_s=retry_s)
        # compile / load the controller and reward now: a slow first step would let a server
        # with TORCS timing (10 ms) run on without us
        dummy = np.zeros(OBS_DIM, np.float32)
        speed_gear_control(dummy[IDX_SPEED_X], dummy[IDX_RPM], dummy[IDX_GEAR], self.cfg.target_speed_kmh, self.controller)
        kai_reward(dummy, np.float64(0.0)) if self.cfg.reward == "kai" else tutorial_reward(dummy)
        episode_end(0.0, 1.0, 0.0, 0.0, 0, 0.0, 0, 0.0, False)
        end_reward(0.0, False, False, 0.0, 0.0, False)
        self._state: CarState | None = None
        self._obs: np.ndarray | None = None
        self._steps = 0
        self._ended = True  # no episode running on the server's side

    @property
    def address(self) -> str:
        return self._conn.where

    def _course_s(self, state: CarState) -> float:
        """The car's arc length on the course (module docstring): distFromStart on the course
        and its run-off, else distRaced (TORCS's grid behind the line)."""
        d = float(state.distFromStart)
        if self.track is not None and 0.0 <= d <= self.track.length_m + RUNOFF_M:
            return d
        return float(state.distRaced)

    def _heading(self, s: float) -> float:
        return float(self.track.pose_at(np.array([s]))[2][0]) if self.track is not None else math.nan

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        state, self._pending = self._pending, None
        if state is None or seed is not None:  # else: the race found by a reconnection is the new episode
            if self._conn.identified:  # the server's race still runs: TORCS only restarts on (meta 1)
                self._conn.restart(self.restart_timeout_s)
            state = self._conn.identify(seed)
        self._ended = False
        self._steps = 0
        self._set(state)
        self._prev_heading = self._heading(self._course_s(state))
        # the "behind the start" rule counts from where the episode started: the grid, which
        # on TORCS lies behind the line (distRaced < 0 there)
        self._d0 = min(0.0, float(state.distRaced))
        info = {"distRaced": state.distRaced, "lat_acc_g": 0.0, "lat_acc_proxy_g": 0.0, "success": False,
                "time": state.curLapTime}
        return self._history.reset(np.array([0]), self._obs[None])[0].copy(), info

    def _set(self, state: CarState) -> None:
        self._state = state
        self._obs = state.observation()

    _prev_heading = math.nan  # track heading at the last state's course coordinate [rad]
    _d0 = 0.0  # distRaced at the episode's start when negative (TORCS's grid), else 0 [m]

    def step(self, action: Any):
        if self._ended or self._obs is None:
            raise RuntimeError(f"SCRClientEnv({self.address}).step: call reset() first (the episode has ended)")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.size != 1 or not np.all(np.isfinite(a)):
            raise ValueError(f"expected one finite steering value, got {action!r}")
        steer = float(np.clip(a[0], -1.0, 1.0))
        cfg = self.cfg
        o0, s0 = self._obs, self._state
        accel, brake, gear = speed_gear_control(o0[IDX_SPEED_X], o0[IDX_RPM], o0[IDX_GEAR],
                                                cfg.target_speed_kmh, self.controller)
        ctrl = CarControl(accel=float(accel), brake=float(brake), gear=int(gear), steer=steer)
        try:
            state, event = self._conn.exchange(ctrl)
        except SCRServerSilent as exc:
            return self._reconnect(exc)
        self._in_a_row = 0
        self._steps += 1
        server_ended = event is not None
        if state is None:  # the race ended before a new state came: nothing moved
            state = s0
        self._set(state)
        obs = self._obs
        # TORCS timing: a late reply lets the server step on with the old controls; the states
        # read past since the last one tell how many control steps this transition spans
        skipped = self._conn.last_skipped
        dt = _step_dt(float(s0.curLapTime), float(state.curLapTime), cfg.control_dt * (1 + skipped))

        proxy_g = (float(obs[IDX_SPEED_Y]) - float(o0[IDX_SPEED_Y])) / KMH / dt / GRAVITY
        if self.track is not None:
            s_course = self._course_s(state)
            heading = self._heading(s_course)
            d_track = heading - self._prev_heading
            self._prev_heading = heading
            d_angle = math.remainder(float(obs[IDX_ANGLE]) - float(o0[IDX_ANGLE]), 2 * math.pi)
            yaw_rate = (d_track - d_angle) / dt
            vx = 0.5 * (float(obs[IDX_SPEED_X]) + float(o0[IDX_SPEED_X])) / KMH
            lat_g = proxy_g + vx * yaw_rate / GRAVITY
            length = self.track.length_m
            if event is None and abs(s_course - length) <= 10.0 ** (math.floor(math.log10(length)) - 5):
                # within the printed precision of the course end: our server says it with the
                # ***shutdown*** it sends right after the final state (TORCS: the race end)
                event = self._conn.peek_event(self.finish_wait_s)
                server_ended = event is not None
                finished = event == "shutdown"
            else:
                finished = s_course >= length
        else:
            lat_g = math.nan
            finished = event == "shutdown"

        angle = float(obs[IDX_ANGLE])
        progress = float(obs[IDX_SPEED_X]) * math.cos(angle)
        failed, success = episode_end(float(obs[IDX_TRACK_POS]), 1.0, angle, float(state.distRaced) - self._d0, self._steps,
                                      progress, int(cfg.no_progress_steps), float(cfg.no_progress_kmh), bool(finished))
        failed, success = bool(failed), bool(success)
        if cfg.reward == "kai":
            reward, terms = kai_reward(obs, np.float64(proxy_g * GRAVITY * KMH))
        else:
            reward, terms = tutorial_reward(obs)
        kind = REWARD_KINDS.index(cfg.reward)
        reward = float(end_reward(float(reward), failed, success, FAIL_REWARD[kind], FINISH_REWARD[kind],
                                      FINISH_BONUS[kind]))
        terminated = failed or success
        truncated = server_ended and not terminated  # the server stopped the race early
        self._ended = terminated or truncated or server_ended
        info = {
            "distRaced": state.distRaced,
            "lat_acc_g": lat_g,
            "lat_acc_proxy_g": proxy_g,
            "success": success,
            "time": state.curLapTime,
            "rewards": {k: float(v) for k, v in terms.items()},
        }
        if server_ended:
            info["scr_event"] = event
        if skipped:
            info["scr_skipped_states"] = skipped
        return self._history.push(obs[None])[0].copy(), reward, terminated, truncated, info

    def _reconnect(self, exc: SCRServerSilent):
        """The server went silent mid-episode: identify again (bounded) and end the episode as
        truncated at its last state (module docstring)."""
        if self._in_a_row >= self.max_reconnects:
            raise SCRConnectionError(f"{exc}; not reconnecting: {self._in_a_row} reconnection(s) in a row already "
                                     f"(max_reconnects = {self.max_reconnects})") from None
        self._in_a_row += 1
        self._ended = True
        try:
            self._pending = self._conn.reconnect()
        except SCRConnectionError as again:
            raise SCRConnectionError(f"{exc}; it did not come back: {again}") from None
        self.reconnects += 1
        log.warning("%s; identified again, the episode ends truncated (reconnection %d of this env)", exc, self.reconnects)
        self._steps += 1
        s0 = self._state
        _, terms = (kai_reward(self._obs, np.float64(0.0)) if self.cfg.reward == "kai" else tutorial_reward(self._obs))
        info = {"distRaced": s0.distRaced, "lat_acc_g": 0.0, "lat_acc_proxy_g": 0.0, "success": False,
                "time": s0.curLapTime, "rewards": {k: 0.0 for k in terms}, "scr_reconnected": True,
                "scr_reconnects": self.reconnects}
        return self._history.observation()[0].copy(), 0.0, False, True, info

    def close(self) -> None:
        self._conn.close()
        super().close()


def make_scr_env(simulator: str, cfg: EnvConfig | None = None, **kwargs: Any) -> gym.Env:
    """One :class:`SCRClientEnv` for ``simulator = "scr://HOST:PORT"``, with the built-in env's
    time limit (``cfg.max_episode_steps``, Gymnasium's ``TimeLimit``). kwargs go to the env."""
    host, port = parse_simulator_uri(simulator)
    cfg = cfg or EnvConfig()
    env = SCRClientEnv(host, port, cfg, **kwargs)
    return gym.wrappers.TimeLimit(env, max_episode_steps=cfg.max_episode_steps)


def make_scr_vector_env(simulator: str, cfg: EnvConfig | None = None, num_envs: int = 1, seed: int | None = None,
                        **kwargs: Any) -> SyncVectorEnv:
    """``num_envs`` SCR clients on ports PORT, PORT+1, ... (one car each, as ``scr_server``
    numbers its cars), as a ``SyncVectorEnv`` with SAME_STEP autoreset, so it looks like the
    built-in vector env (``info["final_obs"]``, ``info["final_info"]``). Reset with ``seed``
    when given: client i sends seed + i, as the built-in vector env seeds car i."""
    host, port = parse_simulator_uri(simulator)
    cfg = cfg or EnvConfig()

    def factory(p: int):
        return lambda: gym.wrappers.TimeLimit(SCRClientEnv(host, p, cfg, **kwargs), max_episode_steps=cfg.max_episode_steps)

    venv = SyncVectorEnv([factory(port + i) for i in range(num_envs)], autoreset_mode=AutoresetMode.SAME_STEP)
    venv.cfg = cfg  # as ZCourseVectorEnv: rollouts read the control step and time limit here
    venv.max_episode_steps = cfg.max_episode_steps
    if seed is not None:
        venv.reset(seed=seed)
    return venv
