"""Gymnasium environments of the driving task: two thin faces of the one kernel.

``ZCourseEnv`` (one car, ``gymnasium.make("comfort_irl/ZCourse-v0")``) and
``ZCourseVectorEnv`` (N cars stepped in one kernel call,
``gymnasium.make_vec("comfort_irl/ZCourse-v0", num_envs=N)``) share ``_EnvCore``: it turns
steering actions into kernel controls (the built-in speed/gear controller reads the
observation), steps ``kernel.Simulator`` and applies the rewards and episode ends of
``episode.py``. The contract is in ``ZCourseEnv``'s docstring. These are the built-in
simulator's envs only: ``comfort_irl.rollout.envs`` picks them or an SCR client from
``EnvConfig.simulator``.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal, NamedTuple

import gymnasium as gym
import numba
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import VectorEnv

try:
    from gymnasium.vector import AutoresetMode
except ImportError:  # gymnasium 0.29 (imitation 1.0.1's pin, benchmarks/peers): the single env only
    AutoresetMode = None

from .address import SimulatorAddress
from ..config import field
from .controller import ControllerParams, speed_gear_scalar
from .frames import FrameHistory, check_frames
from .episode import (
    FAIL_REWARD, FINISH_BONUS, FINISH_REWARD, KAI_TERMS, ORACLE_TERMS, REWARD_KINDS, TUTORIAL_TERMS, end_reward, kai_scalar,
    oracle_scalar, state_episode_ends,
    tutorial_scalar,
)
from .jit import jit, jit_par
from .kernel import Cars, Controls, Course, Simulator, observe_block, step_block
from .layout import DEFAULT_CONTROL_DT, DEFAULT_PHYSICS_DT, KMH, LATACC, PROXY, S, S0, TIME, X, Y
from .observation import IDX_ANGLE, IDX_GEAR, IDX_RPM, IDX_SPEED_X, IDX_TRACK_POS, SCR_DEFAULT_TRACK_ANGLES_DEG, SENSOR_INDEX, TRACK_MAX_RANGE_M, OBS_DIM
from .track import load_track
from .vehicle import GRAVITY, VehicleParams

__all__ = [
    "EnvConfig",
    "ZCourseEnv",
    "ZCourseVectorEnv",
    "make_env",
    "make_vector_env",
    "build_simulator",
    "reset_simulator",
    "observation_space",
    "ENV_ID",
]

ENV_ID = "comfort_irl/ZCourse-v0"


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Configuration of the driving task (the paper's §IV: a straight course with a Z bend at 80 km/h)."""

    track: str = field("zcourse", "track name (sim/tracks/NAME.toml) or path to a track TOML file")
    reward: Literal["kai", "tutorial", "oracle"] = field(
        "kai", "the env's hand-written reward: kai (gym_torcs_kai, the experts'), tutorial, or oracle (a control that "
               "reads the physical a_y no policy sees: sim/episode.py oracle_scalar; built-in simulator only)")
    target_speed_kmh: float = field(80.0, "target speed of the built-in speed/gear controller [km/h]")
    control_dt: float = field(DEFAULT_CONTROL_DT, "control step [s] (stock TORCS 0.02; vtorcs-RL 0.2)")
    physics_dt: float = field(DEFAULT_PHYSICS_DT, "physics substep [s]; control_dt must be a whole multiple")
    max_episode_steps: int = field(2500, "time limit in control steps (truncation)")
    start_speed_kmh: float | None = field(None, "speed at reset [km/h]; None: the target speed (flying start)")
    start_offset_noise_m: float = field(0.0, "half-width of uniform noise on the start offset [m]")
    start_yaw_noise_rad: float = field(0.0, "half-width of uniform noise on the start yaw [rad]")
    no_progress_steps: int = field(500, "after this many steps, speedX*cos(angle) below no_progress_kmh ends the episode")
    no_progress_kmh: float = field(5.0, "progress threshold [km/h] (gym_torcs_kai termination_limit_progress)")
    track_angles_deg: tuple[float, ...] = field(SCR_DEFAULT_TRACK_ANGLES_DEG, "the 19 range-finder angles [deg], + looks right")
    simulator: str = field("builtin", "'builtin' (this package's kernel) or 'scr://HOST:PORT': drive a TORCS with scr_server "
                           "(or any SCR server) through comfort_irl.scr.client_env; comfort_irl.rollout.envs dispatches on it")
    frames: int = field(1, "K: the observation is the last K sensor frames, K*31 values, oldest first, padded at reset by "
                           "repeating the first (1: the paper's 31 sensors; sim/frames.py)")
    frame_encoding: Literal["stack", "delta"] = field(
        "stack", "how the K frames are given: stack (raw frames) or delta (the older blocks as frame differences "
                 "x_t - x_{t-1}, the newest frame raw and last)")
    dynamics: Literal["nominal", "torcs"] = field(
        "nominal", "the built-in simulator's set-up: nominal (car1-trb1 from its car file, a fixed 20 ms control step) or "
                   "torcs (identified against TORCS 1.3.7: its control clock, z sensor, handover speed and the fitted "
                   "values of sim/torcs_fit.toml)", added=True)

    def __post_init__(self) -> None:
        # one parsed form (sim/address.py): scr://HOST is written with its port, 3001
        object.__setattr__(self, "simulator", str(SimulatorAddress.parse(self.simulator)))
        if self.reward not in REWARD_KINDS:
            raise ValueError(f"reward must be one of {list(REWARD_KINDS)}, got {self.reward!r}")
        if self.reward == "oracle" and self.simulator != "builtin":
            raise ValueError(f"reward 'oracle' reads the built-in simulator's physical a_y, which an SCR server does not "
                             f"send: it cannot drive {self.simulator}")
        if self.target_speed_kmh <= 0:
            raise ValueError("target_speed_kmh must be > 0")
        if self.max_episode_steps < 1:
            raise ValueError("max_episode_steps must be >= 1")
        if self.start_offset_noise_m < 0 or self.start_yaw_noise_rad < 0:
            raise ValueError("start noise half-widths must be >= 0")
        if len(self.track_angles_deg) != 19:
            raise ValueError("track_angles_deg needs 19 angles")
        if self.dynamics not in ("nominal", "torcs"):
            raise ValueError(f"dynamics must be 'nominal' or 'torcs', got {self.dynamics!r}")
        check_frames(self.frames, self.frame_encoding)

    @property
    def start_speed(self) -> float:
        """start_speed_kmh, else TORCS's handover speed (dynamics torcs), else the target speed."""
        if self.start_speed_kmh is not None:
            return self.start_speed_kmh
        if self.dynamics == "torcs":
            from .torcs_fit import load_torcs_fit

            return load_torcs_fit().handover_speed_kmh
        return self.target_speed_kmh


def _config(cfg: EnvConfig | None, overrides: dict[str, Any]) -> EnvConfig:
    cfg = cfg or EnvConfig()
    if overrides:
        known = {f.name for f in dataclasses.fields(EnvConfig)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise TypeError(f"unknown EnvConfig field(s) {unknown}; known: {sorted(known)}")
        cfg = dataclasses.replace(cfg, **overrides)
    return cfg


# --- the fused env step: controller, kernel step, sensors, episode ends and reward in one call ---
class Task(NamedTuple):
    """The fused step's constants: the speed/gear controller, the episode-end rule, the reward."""

    controller: np.ndarray  # ControllerParams.as_tuple()
    target_kmh: float
    no_progress_steps: int
    no_progress_kmh: float
    kind: int  # index into episode.REWARD_KINDS
    fail_reward: float
    finish_reward: float
    finish_bonus: bool


class Outcome(NamedTuple):
    """What the fused step writes per car besides the simulator."""

    steps: np.ndarray  # (N,) int64, control steps since the car's reset (incremented)
    reward: np.ndarray  # (N,) float64
    terminated: np.ndarray  # (N,) bool, failed or succeeded
    success: np.ndarray  # (N,) bool
    terms: np.ndarray  # (terms, N) float64, the reward's terms (KAI_TERMS, TUTORIAL_TERMS or ORACLE_TERMS)


@jit
def _env_block(cars, course, controls, task, out, b0, b1):
    obs = cars.obs
    p = task.controller
    # the built-in controller reads the observation a client reads (float32 sensors)
    for i in range(b0, b1):
        controls.accel[i], controls.brake[i], controls.gear[i] = speed_gear_scalar(
            obs[i, IDX_SPEED_X], obs[i, IDX_RPM], obs[i, IDX_GEAR], task.target_kmh, p[0], p[1], p[2], p[3], p[4])
    step_block(cars, course, controls, b0, b1)
    observe_block(cars, course, b0, b1)
    for i in range(b0, b1):
        out.steps[i] += 1
    # episode ends by the one rule (episode.py): failed into ``terminated``, success into ``success``
    terminated, success, terms = out.terminated, out.success, out.terms
    state_episode_ends(cars.state, obs, course.half_width, course.length, out.steps, task.no_progress_steps,
                       task.no_progress_kmh, terminated, success, b0, b1)
    for i in range(b0, b1):
        angle = float(obs[i, IDX_ANGLE])
        pos = float(obs[i, IDX_TRACK_POS])
        speed = float(obs[i, IDX_SPEED_X])
        failed = terminated[i]
        done_ok = success[i]
        if task.kind == 0:
            yac = cars.state[PROXY, i] * GRAVITY * KMH  # km/h/s, gym_torcs_kai's Yac
            r, terms[0, i], terms[1, i], terms[2, i], terms[3, i] = kai_scalar(angle, pos, speed, yac)
        elif task.kind == 1:
            r, terms[0, i], terms[1, i], terms[2, i] = tutorial_scalar(angle, pos, speed)
        else:
            r, terms[0, i], terms[1, i], terms[2, i] = oracle_scalar(angle, speed, cars.state[LATACC, i])
        out.reward[i] = end_reward(r, failed, done_ok, task.fail_reward, task.finish_reward, task.finish_bonus)
        terminated[i] = failed or done_ok


# Drivers over the blocks, called through Simulator.step_fused with plain tuples (see kernel._step_serial).
@jit
def _env_step_serial(cars_t, course_t, controls_t, task_t, out_t, block):
    cars, course, controls = Cars(*cars_t), Course(*course_t), Controls(*controls_t)
    task, out = Task(*task_t), Outcome(*out_t)
    n = cars.state.shape[1]
    for b0 in range(0, n, block):
        _env_block(cars, course, controls, task, out, b0, min(b0 + block, n))


@jit_par
def _env_step_parallel(cars_t, course_t, controls_t, task_t, out_t, block):
    cars, course, controls = Cars(*cars_t), Course(*course_t), Controls(*controls_t)
    task, out = Task(*task_t), Outcome(*out_t)
    n = cars.state.shape[1]
    for b in numba.prange((n + block - 1) // block):
        b0 = b * block
        _env_block(cars, course, controls, task, out, b0, min(b0 + block, n))


def observation_space(frames: int = 1, encoding: str = "stack") -> gym.spaces.Box:
    """The observation's Box: the 31 sensors' bounds (angle in [-pi, pi], gear -1..6, rpm >= 0,
    range finders -1..200 m) for each of the K frames; a "delta" block (a frame difference) is
    unbounded."""
    check_frames(frames, encoding)
    low = np.full(OBS_DIM, -np.inf, dtype=np.float32)
    high = np.full(OBS_DIM, np.inf, dtype=np.float32)
    low[IDX_ANGLE], high[IDX_ANGLE] = -np.pi, np.pi
    low[IDX_GEAR], high[IDX_GEAR] = -1, 6
    low[IDX_RPM] = 0.0
    for i in range(1, 20):
        j = SENSOR_INDEX[f"track{i}"]
        low[j], high[j] = -1.0, TRACK_MAX_RANGE_M
    older = (np.full(OBS_DIM, -np.inf, np.float32), np.full(OBS_DIM, np.inf, np.float32)) if encoding == "delta" else (low, high)
    return gym.spaces.Box(np.concatenate([older[0]] * (frames - 1) + [low]),
                          np.concatenate([older[1]] * (frames - 1) + [high]), dtype=np.float32)


def build_simulator(cfg: EnvConfig, num_cars: int = 1, *, track: str | None = None,
                    track_angles_deg: tuple[float, ...] | None = None,
                    vehicle: VehicleParams | None = None, torcs_fit: Any = None) -> Simulator:
    """The kernel the envs use for ``cfg`` (track and range-finder angles overridable, as the
    SCR server needs: a client picks its own angles)."""
    if cfg.dynamics == "torcs":
        from .torcs_fit import load_torcs_fit

        fit = torcs_fit or load_torcs_fit()  # torcs_fit: a candidate of `comfort-irl torcs fit`
        return Simulator(load_track(track or cfg.track), vehicle or fit.vehicle(), num_cars, cfg.control_dt,
                         cfg.physics_dt, track_angles_deg or cfg.track_angles_deg, clock="torcs",
                         clock_start_calls=fit.handover_calls)
    return Simulator(load_track(track or cfg.track), vehicle or VehicleParams(), num_cars, cfg.control_dt,
                     cfg.physics_dt, track_angles_deg or cfg.track_angles_deg)


def reset_simulator(sim: Simulator, cfg: EnvConfig, rng: np.random.Generator | list[np.random.Generator],
                    idx: np.ndarray | None = None) -> None:
    """Start episodes of cars ``idx`` (default: all) as the envs do: on the axis at s = 0,
    aligned, at ``cfg.start_speed``, plus the start noise of ``cfg``. Car idx[j] draws its noise
    from rng[j] (a single Generator serves every car in turn), offset first, then yaw."""
    idx = np.arange(sim.num_cars) if idx is None else np.asarray(idx, dtype=np.int64)
    rngs = rng if isinstance(rng, (list, tuple)) else [rng] * len(idx)
    off = np.empty(len(idx))
    yaw = np.empty(len(idx))
    for j, r in enumerate(rngs):
        off[j] = r.uniform(-cfg.start_offset_noise_m, cfg.start_offset_noise_m)
        yaw[j] = r.uniform(-cfg.start_yaw_noise_rad, cfg.start_yaw_noise_rad)
    sim.reset(idx, None, offset_m=off, yaw_rad=yaw, speed_kmh=cfg.start_speed)


class _EnvCore:
    """What both faces share: the simulator, the controller, rewards and episode ends."""

    def __init__(self, cfg: EnvConfig, num_cars: int, vehicle: VehicleParams | None = None,
                 controller: ControllerParams | None = None, torcs_fit: Any = None) -> None:
        self.cfg = cfg
        self.sim = build_simulator(cfg, num_cars, vehicle=vehicle, torcs_fit=torcs_fit)
        self.track = self.sim.track
        self.controller = controller or ControllerParams()
        kind = REWARD_KINDS.index(cfg.reward)
        self._task = Task(np.array(self.controller.as_tuple()), float(cfg.target_speed_kmh), int(cfg.no_progress_steps),
                          float(cfg.no_progress_kmh), kind, FAIL_REWARD[kind], FINISH_REWARD[kind], FINISH_BONUS[kind])
        self._term_names = (KAI_TERMS, TUTORIAL_TERMS, ORACLE_TERMS)[kind]
        self.steps = np.zeros(num_cars, dtype=np.int64)
        self._out = Outcome(self.steps, np.zeros(num_cars), np.zeros(num_cars, dtype=np.bool_),
                            np.zeros(num_cars, dtype=np.bool_), np.zeros((len(self._term_names), num_cars)))
        # the controller's accel, brake and gear, written by the fused step
        self._controls = (np.zeros(num_cars), np.zeros(num_cars), np.zeros(num_cars, dtype=np.int64))
        self._plain = (tuple(self._task), tuple(self._out))  # as Simulator.step_fused passes them
        self.obs = self.sim.observe()

    def reset(self, idx: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """Reset cars ``idx``, car idx[j] drawing its start noise from rngs[j]."""
        reset_simulator(self.sim, self.cfg, rngs, idx)
        self.steps[idx] = 0
        self.obs = self.sim.observe()

    def step(self, steer: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One control step of every car (steer already checked and clipped); returns
        (obs, reward, terminated, info) with the per-car arrays of the info contract."""
        out = self._out
        controls = (steer, *self._controls)  # a kernel.Controls
        self.obs = self.sim.step_fused(_env_step_serial, _env_step_parallel, controls, *self._plain)
        st = self.sim.state
        info = {
            "distRaced": st[S] - st[S0],
            "lat_acc_g": st[LATACC].copy(),
            "lat_acc_proxy_g": st[PROXY].copy(),
            "success": out.success.copy(),
            "time": st[TIME].copy(),
            "x": st[X].copy(),
            "y": st[Y].copy(),
            "rewards": {k: out.terms[j].copy() for j, k in enumerate(self._term_names)},
        }
        return self.obs.copy(), out.reward.copy(), out.terminated.copy(), info


def _check_action(action: Any, n: int) -> np.ndarray:
    a = np.asarray(action, dtype=np.float64)
    if a.size != n:
        raise ValueError(f"expected {n} steering value(s), got an action of shape {a.shape}")
    a = a.reshape(n)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite, got {action!r}")
    return np.clip(a, -1.0, 1.0)


def _reset_info(core: _EnvCore) -> dict[str, Any]:
    sim = core.sim
    n = sim.num_cars
    return {"distRaced": sim.dist_raced.copy(), "lat_acc_g": np.zeros(n), "lat_acc_proxy_g": np.zeros(n),
            "success": np.zeros(n, dtype=bool), "time": sim.time_s.copy(), "x": sim.x.copy(), "y": sim.y.copy()}


class ZCourseEnv(gym.Env):
    """Steering on a TORCS-like course (default: the paper's 600 m Z course) at a set speed.

    ## Description
    The car (TORCS car1-trb1 parameters) starts on the track axis, aligned, at the target speed
    (``EnvConfig.start_speed_kmh``); the agent steers, a built-in controller
    (``controller.speed_gear_control``, fed the observation as an SCR client would be) holds the
    target speed with throttle, brake and an automatic gearbox. Physics: dynamic single-track
    body on four magic-formula tyres with wheel spin, engine, gearbox and a heave mode, 10
    substeps of 2 ms per 20 ms control step (``kernel.py``).

    ## Action space
    ``Box(-1, 1, (1,), float32)``: steering, +1 = full LEFT (21 deg of wheel angle), as SCR's
    ``steer``. Values outside [-1, 1] are clipped; NaN or infinite values raise ``ValueError``.

    ## Observation space
    ``Box(31,)`` float32, the paper's Table I in SCR's units and signs (agents normalise; see
    ``rollout/normalization.py``); with ``EnvConfig.frames = K`` the last K such frames,
    ``Box(K*31,)``, oldest first, padded at reset by repeating the first (``sim/frames.py``):

    | index | name            | unit  | meaning                                                   |
    |-------|-----------------|-------|-----------------------------------------------------------|
    | 0     | angle           | rad   | track direction - car heading, [-pi, pi] (+: road to the left) |
    | 1     | gear            | -     | -1 reverse, 0 neutral, 1..6                               |
    | 2     | rpm             | 1/min | engine speed                                              |
    | 3-5   | speedX/Y/Z      | km/h  | car frame: forward, left, up                              |
    | 6-24  | track1..track19 | m     | range finders at -90..90 deg (+ looks RIGHT), 200 m max, -1 off track |
    | 25    | trackPos        | -     | 0 on the axis, +1 left edge, -1 right edge                |
    | 26-29 | wheelSpinVel1-4 | rad/s | front right, front left, rear right, rear left            |
    | 30    | z               | m     | CG height above the road                                  |

    ## Rewards (``EnvConfig.reward``)
    * ``"kai"`` (default; gym_torcs_kai 2019): 0.2 r_angle + 0.2 r_trackPos + 0.3 r_speed +
      0.3 r_Yac (see ``episode.kai_reward``); -min(|Yac|/250, 1) when |Yac| > 5 km/h/s; -10 on leaving
      the track, running backwards or making no progress; +10 on reaching the course end.
    * ``"tutorial"``: speedX cos(angle) - |speedX sin(angle)| - speedX |trackPos|; -1 on
      leaving the track, running backwards or making no progress.

    ## Episode end
    ``terminated``: |trackPos| > 1 (off track), cos(angle) < 0 or distRaced < 0 (backwards),
    speedX cos(angle) < 5 km/h after 500 steps (no progress), or the course end reached
    (``info["success"] = True``). ``truncated``: the time limit, ``max_episode_steps`` at
    registration (2500 steps = 50 s) through Gymnasium's ``TimeLimit``.

    ## Info
    ``distRaced`` [m], ``lat_acc_g`` (physical a_y = dvy/dt + vx r over the step, g),
    ``lat_acc_proxy_g`` (Delta speedY / Delta t, g), ``success``, ``time`` [s], ``x``, ``y``
    [m], ``rewards``: the reward's terms by name.

    ## Arguments
    ``gymnasium.make("comfort_irl/ZCourse-v0", cfg=EnvConfig(...), render_mode="rgb_array")``,
    or EnvConfig fields as keyword arguments (``reward="tutorial"``).

    ## Version history
    * v0: first version (SCR sensors, car1-trb1 single-track physics, kai and tutorial rewards).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, cfg: EnvConfig | None = None, render_mode: str | None = None, *,
                 torcs_fit: Any = None, **overrides: Any) -> None:
        self.cfg = _config(cfg, overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.cfg.control_dt)}
        self._core = _EnvCore(self.cfg, 1, torcs_fit=torcs_fit)  # torcs_fit: the parameter fit's candidates
        self._frames = FrameHistory(1, self.cfg.frames, self.cfg.frame_encoding)
        self.observation_space = observation_space(self.cfg.frames, self.cfg.frame_encoding)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)

    @property
    def simulator(self) -> Simulator:
        return self._core.sim

    @property
    def track(self):
        return self._core.track

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._core.reset(np.array([0]), [self.np_random])
        info = {k: (v[0].item() if isinstance(v, np.ndarray) else v) for k, v in _reset_info(self._core).items()}
        return self._frames.reset(np.array([0]), self._core.obs[:1])[0].copy(), info

    def step(self, action: Any):
        steer = _check_action(action, 1)
        obs, reward, terminated, info = self._core.step(steer)
        out = {k: v[0].item() for k, v in info.items() if k != "rewards"}
        out["rewards"] = {k: float(v[0]) for k, v in info["rewards"].items()}
        return self._frames.push(obs)[0].copy(), float(reward[0]), bool(terminated[0]), False, out

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from .render import render_topdown

        sim = self._core.sim
        return render_topdown(self._core.track, sim.x[0], sim.y[0], sim.yaw[0])


class ZCourseVectorEnv(VectorEnv):
    """N cars of ``ZCourseEnv`` stepped in one kernel call (same contract, arrays of shape (N,)).

    Autoreset ``SAME_STEP``: when car i's episode ends (terminated or truncated at
    ``max_episode_steps``) the returned observation is already its next episode's first and
    info[key][i] its reset info (``rewards`` keeps the ended step's terms);
    ``info["final_obs"]`` (object array, None where not ended) holds the final observation and
    ``info["final_info"]`` that step's info, with ``_final_obs`` / ``_final_info`` masks.
    ``reset(seed=s)`` seeds car i with s + i, as ``SyncVectorEnv`` seeds its copies, so the
    cars match N single envs seeded alike.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP if AutoresetMode is not None else "same-step"}

    def __init__(self, num_envs: int = 1, cfg: EnvConfig | None = None, max_episode_steps: int | None = None,
                 render_mode: str | None = None, **overrides: Any) -> None:
        if AutoresetMode is None:
            raise RuntimeError(f"ZCourseVectorEnv needs gymnasium >= 1.0 (its vector API); this is gymnasium "
                               f"{gym.__version__}, where only the single env ZCourseEnv works")
        self.cfg = _config(cfg, overrides)
        if render_mode is not None:
            raise ValueError("ZCourseVectorEnv has no render modes")
        self.num_envs = int(num_envs)
        self.max_episode_steps = int(max_episode_steps or self.cfg.max_episode_steps)
        self._core = _EnvCore(self.cfg, self.num_envs)
        self._frames = FrameHistory(self.num_envs, self.cfg.frames, self.cfg.frame_encoding)
        self.single_observation_space = observation_space(self.cfg.frames, self.cfg.frame_encoding)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]

    @property
    def simulator(self) -> Simulator:
        return self._core.sim

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            seeds = list(seed) if isinstance(seed, (list, tuple)) else [seed + i for i in range(self.num_envs)]
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        idx = np.arange(self.num_envs)
        self._core.reset(idx, self._rngs)
        return self._frames.reset(idx, self._core.obs).copy(), _reset_info(self._core)

    def step(self, actions: Any):
        steer = _check_action(actions, self.num_envs)
        core = self._core
        obs, reward, terminated, info = core.step(steer)
        obs = self._frames.push(obs)
        truncated = (core.steps >= self.max_episode_steps) & ~terminated
        done = terminated | truncated
        if done.any():
            idx = np.flatnonzero(done)
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in idx:
                final_obs[i] = obs[i].copy()
            final_info = {k: (v.copy() if isinstance(v, np.ndarray) else {kk: vv.copy() for kk, vv in v.items()})
                          for k, v in info.items()}
            for k in list(final_info):
                final_info[f"_{k}"] = done.copy()
            core.reset(idx, [self._rngs[i] for i in idx])
            obs = self._frames.reset(idx, core.obs[idx])
            for k, v in _reset_info(core).items():  # as SyncVectorEnv: the new episode's reset info
                info[k][idx] = v[idx]
            info = {**info, "final_obs": final_obs, "_final_obs": done.copy(),
                    "final_info": final_info, "_final_info": done.copy()}
        return obs.copy(), reward, terminated, truncated, info


def make_env(cfg: EnvConfig | None = None, render_mode: str | None = None) -> gym.Env:
    """The registered single env with ``cfg`` and its time limit (``cfg.max_episode_steps``)."""
    cfg = _builtin(cfg or EnvConfig())
    return gym.make(ENV_ID, cfg=cfg, render_mode=render_mode, max_episode_steps=cfg.max_episode_steps)


def make_vector_env(cfg: EnvConfig | None = None, num_envs: int = 1, seed: int | None = None) -> ZCourseVectorEnv:
    """The registered vector env (one kernel call per step for all ``num_envs`` cars); reset with
    ``seed`` when given."""
    cfg = _builtin(cfg or EnvConfig())
    env = gym.make_vec(ENV_ID, num_envs=num_envs, cfg=cfg, max_episode_steps=cfg.max_episode_steps)
    if seed is not None:
        env.reset(seed=seed)
    return env


def _builtin(cfg: EnvConfig) -> EnvConfig:
    if cfg.simulator != "builtin":  # the SCR choice is made above sim/, where envs are built for the pipeline
        raise ValueError(f"EnvConfig.simulator = {cfg.simulator!r}: sim builds the built-in simulator's envs only; "
                         "use comfort_irl.rollout.envs.make_env / make_vector_env")
    return cfg
