"""Built-in controllers, pure functions over arrays of SCR sensor values.

``speed_gear_control`` is the throttle, brake and gear controller behind the steering-only
task (as in the gym_torcs family, where only steering is learned). The envs call it on the
OBSERVATION of each control step (speedX, rpm, gear as a client reads them) before stepping the
kernel, so an SCR client that runs the same function over UDP reproduces the built-in env.

``lane_keeping_steer`` is a simple PD lane keeper on angle and trackPos for demos and tests.
"""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np

from .jit import CACHE
from .frames import current_frame
from .observation import IDX_ANGLE, IDX_SPEED_X, IDX_TRACK_POS

__all__ = ["ControllerParams", "speed_gear_control", "speed_gear_scalar", "lane_keeping_steer", "LaneKeepingParams"]


@dataclasses.dataclass(frozen=True)
class ControllerParams:
    """Gains and thresholds of ``speed_gear_control``.

    Throttle: accel = clip(accel_gain * (target - speedX), 0, 1) [per km/h]. Brake:
    clip(brake_gain * (speedX - target - brake_deadband_kmh), 0, 1). Gears: up one above
    upshift_rpm, down one below downshift_rpm (the ratio steps of car1-trb1 keep the rpm after
    a shift inside the band, so it does not hunt); neutral or reverse go to first.
    """

    accel_gain: float = 0.2
    brake_gain: float = 0.05
    brake_deadband_kmh: float = 3.0
    upshift_rpm: float = 7000.0
    downshift_rpm: float = 3000.0

    def __post_init__(self) -> None:
        if self.accel_gain <= 0 or self.brake_gain < 0 or self.brake_deadband_kmh < 0:
            raise ValueError("accel_gain must be > 0, brake_gain and brake_deadband_kmh >= 0")
        if not self.downshift_rpm < self.upshift_rpm:
            raise ValueError("downshift_rpm must be below upshift_rpm")


    def as_tuple(self) -> tuple[float, float, float, float, float]:
        """The values in the order ``speed_gear_scalar`` takes them."""
        return (self.accel_gain, self.brake_gain, self.brake_deadband_kmh, self.upshift_rpm, self.downshift_rpm)


DEFAULT_CONTROLLER = ControllerParams()


@numba.njit(cache=CACHE, inline="always")
def speed_gear_scalar(speed_x_kmh, rpm, gear, target_kmh, accel_gain, brake_gain, deadband_kmh, up_rpm, down_rpm):
    """The control law for one car: (accel, brake, gear). Numba-compiled; the envs' fused step
    and ``speed_gear_control`` both call it, so there is one implementation."""
    err = target_kmh - speed_x_kmh
    accel = min(max(accel_gain * err, 0.0), 1.0)
    brake = min(max(brake_gain * (-err - deadband_kmh), 0.0), 1.0)
    g = int(round(gear))
    if g < 1:
        g_cmd = 1
    elif rpm > up_rpm and g < 6:
        g_cmd = g + 1
    elif rpm < down_rpm and g > 1:
        g_cmd = g - 1
    else:
        g_cmd = g
    return accel, brake, g_cmd


@numba.njit(cache=CACHE)
def _speed_gear_loop(v, rpm, gear, target, p, accel, brake, g_out):
    for i in range(v.shape[0]):
        accel[i], brake[i], g_out[i] = speed_gear_scalar(v[i], rpm[i], gear[i], target[i], p[0], p[1], p[2], p[3], p[4])


def speed_gear_control(
    speed_x_kmh, rpm, gear, target_speed_kmh, params: ControllerParams = DEFAULT_CONTROLLER
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(accel in [0, 1], brake in [0, 1], gear in 1..6) from the sensors speedX, rpm, gear.

    Stateless and elementwise over scalars or arrays of any broadcastable shape.
    """
    cols = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (speed_x_kmh, rpm, gear, target_speed_kmh)))
    shape = cols[0].shape
    v, r, g, t = (np.array(c, dtype=np.float64).reshape(-1) for c in cols)
    accel = np.empty(v.size)
    brake = np.empty(v.size)
    g_cmd = np.empty(v.size, dtype=np.int64)
    _speed_gear_loop(v, r, g, t, np.array(params.as_tuple()), accel, brake, g_cmd)
    return accel.reshape(shape), brake.reshape(shape), g_cmd.reshape(shape)


@dataclasses.dataclass(frozen=True)
class LaneKeepingParams:
    """steer [rad] = angle - atan(pos_gain * lateral error [m] / max(speed, 5 m/s)),
    then divided by the 21 deg steer lock and clipped to [-1, 1]."""

    pos_gain: float = 0.5  # 1/s
    half_width_m: float = 6.0
    steer_lock_rad: float = math.radians(21.0)


def lane_keeping_steer(obs, params: LaneKeepingParams = LaneKeepingParams()) -> np.ndarray:
    """Steering command in [-1, 1] from observations of shape (K·31,) or (N, K·31) (it reads the
    present frame, the last 31 values: ``sim.frames``).

    SCR signs: angle > 0 means the road points to the car's left (steer left, +); trackPos > 0
    means the car is left of the axis (steer right, -).
    """
    o = current_frame(np.asarray(obs, dtype=np.float64))
    angle = o[..., IDX_ANGLE]
    err_m = o[..., IDX_TRACK_POS] * params.half_width_m
    v = np.maximum(o[..., IDX_SPEED_X] / 3.6, 5.0)
    delta = angle - np.arctan(params.pos_gain * err_m / v)
    return np.clip(delta / params.steer_lock_rad, -1.0, 1.0)
