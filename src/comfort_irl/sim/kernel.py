"""The one simulator kernel: physics and sensors of N cars at once (structure of arrays, Numba).

Everything the single env, the vector env and the SCR server step goes through ``Simulator``.
Its parts: ``layout`` (state rows, units), ``tyre`` (the magic formula), ``physics`` (controls
and substeps; the physics notes and the 2 ms step are documented there), ``sensors`` (Frenet
coordinates, range finders, the 31 SCR sensors as the SCR server computes them), ``episode``
(rewards and the episode-end rule) and ``jit`` (the Numba settings). This module holds the step
order of a block of cars (``step_block``, ``observe_block``: the envs' fused step in env.py runs
the same two), the batched drivers over blocks and the ``Simulator`` class.

Lateral acceleration per control step: ``lat_acc_g`` is the physical a_y = dvy/dt + vx r
(the sum of lateral forces over the mass), averaged over the substeps, in g;
``lat_acc_proxy_g`` is what a TORCS client can compute, (vy_end - vy_start) / control_dt, in g.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, NamedTuple

import numba
import numpy as np

from . import track as trk
from .episode import end_flags, state_episode_ends
from .jit import jit, jit_inline, jit_par
from .layout import (
    BLOCK, CPSI, D, DEFAULT_CONTROL_DT, DEFAULT_PHYSICS_DT, HT, KMH, LATACC, NC, NS, PARALLEL_MIN_CARS, PROXY,
    PSI, RPM, RPM_PER_RAD_S, S, S0, SPSI, TIME, VX, W0, W1, W2, W3, X, Y, Z,
)
from .observation import OBS_DIM, SCR_DEFAULT_TRACK_ANGLES_DEG, TRACK_MAX_RANGE_M
from .physics import _controls_block, _hinges, _physics_block, gear_for_speed
from .sensors import _frenet_update, _pack_block, _rays_block
from .vehicle import P, VehicleParams

__all__ = ["Simulator", "Cars", "Course", "Controls", "step_block", "observe_block", "torcs_clock_at_call",
           "torcs_control_periods", "torcs_next_call", "DEFAULT_PHYSICS_DT",
           "DEFAULT_CONTROL_DT", "PARALLEL_MIN_CARS", "num_threads", "threading_layer"]


def torcs_next_call(t: float, dt: float = DEFAULT_PHYSICS_DT, robot_dt: float = DEFAULT_CONTROL_DT) -> tuple[float, int]:
    """TORCS's race engine from a robot call with its clock at ``t`` to the next call:
    raceengine.cpp adds ``dt`` (a double) per simulation step and calls the robots once the
    clock has moved ``robot_dt`` since the last call. Returns (the clock then, the steps run)."""
    last, n = t, 0
    while True:
        t += dt
        n += 1
        if t - last >= robot_dt:
            return t, n


def torcs_clock_at_call(calls: int, dt: float = DEFAULT_PHYSICS_DT, robot_dt: float = DEFAULT_CONTROL_DT) -> float:
    """TORCS's race clock at its ``calls``-th robot call (0: the race start): the same sum in the
    same order, so the same double."""
    t = 0.0
    for _ in range(calls):
        t, _n = torcs_next_call(t, dt, robot_dt)
    return t


def torcs_control_periods(calls: int, steps: int, dt: float = DEFAULT_PHYSICS_DT,
                          robot_dt: float = DEFAULT_CONTROL_DT) -> list[int]:
    """The simulation steps between TORCS's robot calls ``calls`` and ``calls + 1``, then the
    next ``steps - 1`` periods: what a car handed over at call ``calls`` sees (10 or 11 each)."""
    t = torcs_clock_at_call(calls, dt, robot_dt)
    out = []
    for _ in range(steps):
        t, n = torcs_next_call(t, dt, robot_dt)
        out.append(n)
    return out


class Cars(NamedTuple):
    """The per-car arrays a step changes (``Simulator.cars``; one column, or row, per car)."""

    state: np.ndarray  # (NS, N) float64, the rows of layout.py
    ctl: np.ndarray  # (NC, N) float64, the controls latched for the current step
    gear: np.ndarray  # (N,) int64, the engaged gear
    seg: np.ndarray  # (N,) int64, each car's track segment (where the Frenet search starts)
    rays: np.ndarray  # (19, N) float64, the range finders before packing
    scratch: np.ndarray  # (3, N) float64, the ray casts' work rows
    obs: np.ndarray  # (N, 31) float32, the sensors observe() returns copies of


class Course(NamedTuple):
    """What a step reads and never changes (``Simulator.course``): the car, the time steps, the
    track and the range finders' set-up."""

    prm: np.ndarray  # VehicleParams.kernel_array(), indexed by vehicle.P
    gear_tab: np.ndarray  # VehicleParams.gear_table(): ratio and efficiency per gear -1..6
    hinge: np.ndarray  # the engine torque curve's knots (physics._hinges)
    n_sub: int  # physics substeps of this control step (clock "torcs": 10 or 11, set before each step)
    dt: float  # physics substep [s]
    z_offset: float  # added to the z sensor [m] (VehicleParams.z_sensor_offset_m)
    segs: np.ndarray  # track.geometry.segments
    pieces: np.ndarray  # track.geometry.pieces, the edges the range finders hit
    ray_c: np.ndarray  # cos of the 19 range-finder angles
    ray_s: np.ndarray  # sin of the 19 range-finder angles
    s_window: float  # arc length around a car that holds every edge a range finder reaches [m]
    half_width: float  # track half width [m]
    length: float  # course length [m]


class Controls(NamedTuple):
    """One step's controls, arrays of shape (N,) or (1,) (one value for every car)."""

    steer: np.ndarray  # float64, [-1, 1], + left
    accel: np.ndarray  # float64, [0, 1]
    brake: np.ndarray  # float64, [0, 1]
    gear: np.ndarray  # int64, -1..6


# --- the step order, written once: Simulator.step/observe and the envs' fused step run these ----
@jit_inline
def step_block(cars, course, controls, b0, b1):
    """One control step of cars b0..b1: controls latched, physics substeps, Frenet coordinates."""
    _controls_block(cars.state, cars.ctl, cars.gear, course.prm, course.gear_tab, controls.steer, controls.accel,
                    controls.brake, controls.gear, b0, b1)
    _physics_block(cars.state, cars.ctl, course.prm, course.hinge, course.n_sub, course.dt, b0, b1)
    _frenet_update(cars.state, cars.seg, course.segs, b0, b1)


@jit_inline
def observe_block(cars, course, b0, b1):
    """The sensors of cars b0..b1 (range finders, then the 31 values) into cars.obs."""
    _rays_block(cars.state, course.pieces, course.ray_c, course.ray_s, course.s_window, cars.rays,
                cars.scratch[0], cars.scratch[1], cars.scratch[2], b0, b1)
    _pack_block(cars.state, cars.gear, cars.rays, course.half_width, course.z_offset, cars.obs, b0, b1)


# The drivers run the blocks over all cars, on the calling thread or on Numba's. They take plain
# tuples and name them inside: Numba types a plain tuple argument in C, a namedtuple in Python
# (measured ~4 us more per call, a quarter of a single env's kernel step), so callers keep them
# as plain tuples, built once.
@jit
def _step_serial(cars_t, course_t, controls_t, block):
    cars, course, controls = Cars(*cars_t), Course(*course_t), Controls(*controls_t)
    n = cars.state.shape[1]
    for b0 in range(0, n, block):
        step_block(cars, course, controls, b0, min(b0 + block, n))


@jit_par
def _step_parallel(cars_t, course_t, controls_t, block):
    cars, course, controls = Cars(*cars_t), Course(*course_t), Controls(*controls_t)
    n = cars.state.shape[1]
    for b in numba.prange((n + block - 1) // block):
        b0 = b * block
        step_block(cars, course, controls, b0, min(b0 + block, n))


@jit
def _observe_serial(cars_t, course_t, block):
    cars, course = Cars(*cars_t), Course(*course_t)
    n = cars.state.shape[1]
    for b0 in range(0, n, block):
        observe_block(cars, course, b0, min(b0 + block, n))


@jit_par
def _observe_parallel(cars_t, course_t, block):
    cars, course = Cars(*cars_t), Course(*course_t)
    n = cars.state.shape[1]
    for b in numba.prange((n + block - 1) // block):
        b0 = b * block
        observe_block(cars, course, b0, min(b0 + block, n))


class Simulator:
    """N cars on one track, stepped together; the one kernel behind every environment.

    ``step(steer, accel, brake, gear)`` takes explicit controls (the SCR server drives it so;
    the envs compute accel, brake and gear with ``controller.speed_gear_control`` from the
    observation first). ``observe()`` returns the (N, 31) float32 SCR sensors of Table I.
    Per-car quantities are read-only NumPy views or arrays (see the properties).
    """

    def __init__(
        self,
        track: trk.Track | str = "zcourse",
        params: VehicleParams | None = None,
        num_cars: int = 1,
        control_dt: float = DEFAULT_CONTROL_DT,
        physics_dt: float = DEFAULT_PHYSICS_DT,
        track_angles_deg: tuple[float, ...] | np.ndarray = SCR_DEFAULT_TRACK_ANGLES_DEG,
        clock: str = "fixed",
        clock_start_calls: int = 0,
    ) -> None:
        """``clock``: "fixed" (every control step is control_dt / physics_dt substeps) or "torcs"
        (as many as TORCS's race engine runs between two robot calls, 10 or 11:
        ``torcs_control_periods``). The TORCS clock is one for the batch: a reset of every car
        starts it where TORCS's is at its ``clock_start_calls``-th robot call (the rolling start's
        handover), so a batch reset together, and a single car, step exactly as TORCS does; a car
        reset alone goes on with the batch's clock (the same pattern of periods, at another phase)."""
        if clock not in ("fixed", "torcs"):
            raise ValueError(f"clock must be 'fixed' or 'torcs', got {clock!r}")
        if clock_start_calls < 0:
            raise ValueError(f"clock_start_calls must be >= 0, got {clock_start_calls}")
        self.track = trk.load_track(track) if isinstance(track, (str, Path)) else track
        self.params = params or VehicleParams()
        if num_cars < 1:
            raise ValueError(f"num_cars must be >= 1, got {num_cars}")
        if not (control_dt > 0 and physics_dt > 0):
            raise ValueError("control_dt and physics_dt must be > 0")
        n_sub = round(control_dt / physics_dt)
        if n_sub < 1 or abs(n_sub * physics_dt - control_dt) > 1e-9 * control_dt:
            raise ValueError(f"control_dt {control_dt} must be a whole multiple of physics_dt {physics_dt}")
        angles = np.asarray(track_angles_deg, dtype=float)
        if angles.shape != (19,) or not np.all(np.isfinite(angles)):
            raise ValueError(f"track_angles_deg needs 19 finite angles, got {angles.shape}")
        self.num_cars = int(num_cars)
        self._parallel = self.num_cars >= PARALLEL_MIN_CARS and numba.config.NUMBA_NUM_THREADS > 1
        self.control_dt = float(control_dt)
        self.physics_dt = float(physics_dt)
        self.n_sub = int(n_sub)
        self.track_angles_deg = tuple(float(a) for a in angles)
        self.clock = clock
        self._clock0 = torcs_clock_at_call(clock_start_calls, self.physics_dt, self.control_dt) if clock == "torcs" else 0.0
        self._clock = self._clock0  # TORCS's currentTime, at a robot call (so also the time of the last one)
        geo = self.track.geometry
        radii = [s.radius_m for s in self.track.segments if s.kind == "arc"]
        stretch = max([r / (r - self.track.half_width_m) for r in radii], default=1.0)
        self._course = Course(
            prm=self.params.kernel_array(), gear_tab=self.params.gear_table(),
            hinge=_hinges(self.params.torque_table()), n_sub=self.n_sub, dt=self.physics_dt,
            z_offset=float(self.params.z_sensor_offset_m),
            segs=geo.segments, pieces=geo.pieces, ray_c=np.cos(np.radians(angles)), ray_s=np.sin(np.radians(angles)),
            s_window=TRACK_MAX_RANGE_M * stretch + self.track.width_m, half_width=self.track.half_width_m,
            length=self.track.length_m)

        n = self.num_cars
        state = np.zeros((NS, n))
        state[CPSI] = 1.0
        self._cars = Cars(state=state, ctl=np.zeros((NC, n)), gear=np.ones(n, dtype=np.int64),
                          seg=np.zeros(n, dtype=np.int64), rays=np.zeros((19, n)), scratch=np.zeros((3, n)),
                          obs=np.zeros((n, OBS_DIM), dtype=np.float32))
        self._plain = (tuple(self._cars), tuple(self._course))  # as the drivers take them (see _step_serial)
        self._obs_fresh = False
        self.reset()

    # --- control ----------------------------------------------------------------------------
    def _index(self, which: Any) -> np.ndarray:
        if which is None:
            return np.arange(self.num_cars)
        idx = np.asarray(which)
        if idx.dtype == bool:
            if idx.shape != (self.num_cars,):
                raise ValueError(f"mask must have shape ({self.num_cars},), got {idx.shape}")
            return np.flatnonzero(idx)
        return np.atleast_1d(idx).astype(np.int64)

    def reset(
        self,
        which: Any = None,
        rng: np.random.Generator | None = None,
        *,
        s_m: float = 0.0,
        offset_m: Any = 0.0,
        yaw_rad: Any = 0.0,
        speed_kmh: Any = 0.0,
        gear: Any = None,
        offset_noise_m: float = 0.0,
        yaw_noise_rad: float = 0.0,
        speed_noise_kmh: float = 0.0,
    ) -> None:
        """Put the cars ``which`` (indices, a boolean mask or None for all) on the track.

        Pose: arc length ``s_m``, lateral ``offset_m`` (left +) and yaw ``yaw_rad`` relative to
        the track direction; ``speed_kmh`` forward, wheels rolling, at rest on the springs, in
        ``gear`` (default: ``gear_for_speed``). Values are scalars or one per car reset. The
        noise arguments add uniform noise of that half-width drawn from ``rng``.
        """
        idx = self._index(which)
        k = idx.size
        if k == 0:
            return
        off = np.broadcast_to(np.asarray(offset_m, float), (k,)).copy()
        yaw = np.broadcast_to(np.asarray(yaw_rad, float), (k,)).copy()
        spd = np.broadcast_to(np.asarray(speed_kmh, float), (k,)).copy()
        if rng is not None:
            if offset_noise_m:
                off += rng.uniform(-offset_noise_m, offset_noise_m, k)
            if yaw_noise_rad:
                yaw += rng.uniform(-yaw_noise_rad, yaw_noise_rad, k)
            if speed_noise_kmh:
                spd += rng.uniform(-speed_noise_kmh, speed_noise_kmh, k)
        x, y, h = self.track.pose_at(np.full(k, float(s_m)), off)
        psi = h + yaw
        v = spd / KMH
        st = self.state
        st[:, idx] = 0.0
        st[X, idx] = x
        st[Y, idx] = y
        st[PSI, idx] = psi
        st[CPSI, idx] = np.cos(psi)
        st[SPSI, idx] = np.sin(psi)
        st[VX, idx] = v
        st[W0, idx] = st[W1, idx] = v / self.params.front_tyre_radius_m
        st[W2, idx] = st[W3, idx] = v / self.params.rear_tyre_radius_m
        prm = self._course.prm
        st[Z, idx] = prm[P.CG_H] - (prm[P.K_LIFT_F] + prm[P.K_LIFT_R]) * v * v / prm[P.K_HEAVE]
        if len(np.unique(idx)) == self.num_cars:
            self._clock = self._clock0
        self.gear[idx] = gear if gear is not None else gear_for_speed(spd, self.params)
        w_rear = v / self.params.rear_tyre_radius_m
        ratio = self._course.gear_tab[self.gear[idx] + 1, 0]
        st[RPM, idx] = np.maximum(np.abs(w_rear * ratio) * RPM_PER_RAD_S, prm[P.IDLE_RPM])
        segs, seg = self._course.segs, self._cars.seg
        seg[idx] = np.searchsorted(segs[:, trk.SEG_S0], s_m, side="right") - 1
        sub = np.zeros((NS, k))
        sub[X], sub[Y] = x, y
        seg_sub = seg[idx].copy()
        _frenet_update(sub, seg_sub, segs, 0, k)
        seg[idx] = seg_sub
        st[S, idx], st[D, idx], st[HT, idx] = sub[S], sub[D], sub[HT]
        st[S0, idx] = st[S, idx]
        self._obs_fresh = False

    def _controls(self, value: Any, dtype: Any, name: str) -> np.ndarray:
        a = np.asarray(value, dtype=dtype).reshape(-1)
        if a.shape[0] not in (1, self.num_cars):
            raise ValueError(f"{name}: expected a scalar or {self.num_cars} values, got shape {np.shape(value)}")
        return a

    def step(self, steer: Any, accel: Any, brake: Any, gear: Any) -> None:
        """One control step for every car: steer in [-1, 1] (+ left, x 21 deg), accel and brake
        in [0, 1], gear in -1..6 (all clipped to those ranges; arrays of shape (N,) or scalars).
        Non-finite values are the caller's to refuse (the envs do)."""
        controls = (self._controls(steer, np.float64, "steer"), self._controls(accel, np.float64, "accel"),
                    self._controls(brake, np.float64, "brake"), self._controls(gear, np.int64, "gear"))  # a Controls
        self._tick()
        self._run(_step_serial, _step_parallel, controls)
        self._obs_fresh = False

    def step_fused(self, serial: Callable, parallel: Callable, *parts: tuple) -> np.ndarray:
        """One control step by a caller's compiled driver ``f(cars, course, *parts, BLOCK)``,
        ``parallel`` where this simulator runs its blocks on threads, else ``serial``. ``f`` must
        run ``step_block`` and then ``observe_block`` on every block of cars (the envs' fused step
        adds the controller before and the episode ends and rewards after). ``parts`` are plain
        tuples, as ``cars`` and ``course`` are passed (see ``_step_serial``). Returns
        ``cars.obs``, the new sensors (the array itself)."""
        self._tick()
        self._run(serial, parallel, *parts)
        self._obs_fresh = True
        return self._cars.obs

    def _tick(self) -> None:
        """With the TORCS clock: run it to its next robot call and give this step that many
        substeps (the drivers read n_sub from the course tuple; its type stays, so nothing recompiles)."""
        if self.clock != "torcs":
            return
        t, n = torcs_next_call(self._clock, self.physics_dt, self.control_dt)
        self._clock = t
        if n != self._course.n_sub:
            self._course = self._course._replace(n_sub=n)
            self._plain = (self._plain[0], tuple(self._course))

    def _run(self, serial: Callable, parallel: Callable, *parts: tuple) -> None:
        (parallel if self._parallel else serial)(*self._plain, *parts, BLOCK)

    # --- sensors ----------------------------------------------------------------------------
    def observe(self) -> np.ndarray:
        """The (N, 31) float32 SCR sensors (``observation.SENSOR_NAMES``); a fresh copy."""
        if not self._obs_fresh:
            self._run(_observe_serial, _observe_parallel)
            self._obs_fresh = True
        return self._cars.obs.copy()

    # --- the kernel's arrays (read-only references; the arrays themselves are the live state) --
    @property
    def cars(self) -> Cars:
        """The per-car arrays a step changes (``state`` and ``gear`` among them)."""
        return self._cars

    @property
    def course(self) -> Course:
        """The constants a step reads: vehicle parameters, time steps, track, range finders."""
        return self._course

    @property
    def state(self) -> np.ndarray:
        """(NS, N) float64, the rows of ``layout.py``."""
        return self._cars.state

    @property
    def gear(self) -> np.ndarray:
        """(N,) int64, the engaged gear of each car."""
        return self._cars.gear

    @property
    def parallel(self) -> bool:
        """Whether steps run their blocks of cars on Numba's threads (N >= PARALLEL_MIN_CARS)."""
        return self._parallel

    # --- per-car quantities -----------------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        return self.state[X]

    @property
    def y(self) -> np.ndarray:
        return self.state[Y]

    @property
    def yaw(self) -> np.ndarray:
        """Car heading [rad], counter-clockwise, in [-pi, pi]."""
        return self.state[PSI]

    @property
    def speed_x_kmh(self) -> np.ndarray:
        return self.state[VX] * KMH

    @property
    def dist_from_start(self) -> np.ndarray:
        """Arc length of the car along the track [m] (SCR distFromStart on an open course)."""
        return self.state[S]

    @property
    def dist_raced(self) -> np.ndarray:
        """Distance along the track since the reset [m] (SCR distRaced)."""
        return self.state[S] - self.state[S0]

    @property
    def lateral_offset(self) -> np.ndarray:
        """Signed distance of the CG from the centreline [m], left +."""
        return self.state[D]

    @property
    def track_pos(self) -> np.ndarray:
        return self.state[D] / self.track.half_width_m

    @property
    def angle(self) -> np.ndarray:
        """SCR angle: track direction - car heading [rad], in [-pi, pi]."""
        a = self.state[HT] - self.state[PSI]
        return (a + np.pi) % (2 * np.pi) - np.pi

    @property
    def lat_acc_g(self) -> np.ndarray:
        """Physical lateral acceleration a_y = dvy/dt + vx r over the last control step [g]."""
        return self.state[LATACC]

    @property
    def lat_acc_proxy_g(self) -> np.ndarray:
        """Delta speedY / Delta t over the last control step [g] (what a TORCS client sees)."""
        return self.state[PROXY]

    @property
    def time_s(self) -> np.ndarray:
        """Time since the reset [s] (SCR curLapTime on an open course)."""
        return self.state[TIME]

    @property
    def lap_time(self) -> np.ndarray:
        return self.state[TIME]

    # --- episode ends: the rule of episode.py, as the envs apply it ----------------------------
    def _end_flags(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = self.num_cars
        off, back, fin = np.zeros(n, np.bool_), np.zeros(n, np.bool_), np.zeros(n, np.bool_)
        end_flags(self.state, self.track.half_width_m, self.track.length_m, off, back, fin)
        return off, back, fin

    @property
    def off_track(self) -> np.ndarray:
        """|trackPos| > 1: the CG is beyond an edge (SCR's range finders then read -1)."""
        return self._end_flags()[0]

    @property
    def backwards(self) -> np.ndarray:
        """Facing against the track direction (cos(angle) < 0) or behind the start (distRaced < 0)."""
        return self._end_flags()[1]

    @property
    def finished(self) -> np.ndarray:
        """The CG has reached the end of the course."""
        return self._end_flags()[2]

    def episode_end(self, steps: Any, no_progress_steps: int = 500,
                    no_progress_kmh: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
        """(terminated, success) per car by ``episode.episode_end``, the envs' rule, after
        ``steps`` control steps since each car's reset (scalar or (N,)); the no-progress
        defaults are ``EnvConfig``'s."""
        n = self.num_cars
        steps = np.ascontiguousarray(np.broadcast_to(np.asarray(steps, dtype=np.int64), (n,)))
        failed, success = np.zeros(n, np.bool_), np.zeros(n, np.bool_)
        obs = self.observe()
        state_episode_ends(self.state, obs, self.track.half_width_m, self.track.length_m, steps,
                           int(no_progress_steps), float(no_progress_kmh), failed, success, 0, n)
        return failed | success, success


def num_threads() -> int:
    """Threads the parallel kernels use (``NUMBA_NUM_THREADS``, default: the CPU count)."""
    return int(numba.get_num_threads())


def threading_layer() -> str:
    """Numba's threading layer in use ("serial" before any parallel kernel ran)."""
    try:
        return str(numba.threading_layer())
    except ValueError:
        return "serial"
