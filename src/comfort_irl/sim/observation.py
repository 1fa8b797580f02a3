"""The 31-sensor state of the paper's Table I: names, order, units (SCR conventions).

This is the one definition of the observation layout; the simulator, the SCR bridge, the
datasets, LogReg-IRL's gradient analysis and the report all read names and indices from here.

=====  ================  ==========  ==================================================
index  name              unit        meaning (SCR)
=====  ================  ==========  ==================================================
0      angle             rad         track axis direction minus car heading, [-pi, pi]
1      gear              -           current gear, -1 (reverse), 0 (neutral), 1..6
2      rpm               1/min       engine speed
3      speedX            km/h        longitudinal speed (car frame, forward +)
4      speedY            km/h        lateral speed (car frame, left +)
5      speedZ            km/h        vertical speed of the centre of gravity (up +)
6-24   track1..track19   m           range finders at TRACK_ANGLES_DEG, 200 m max, -1 off track
25     trackPos          -           0 on the axis, +1 at the left edge, -1 at the right edge
26-29  wheelSpinVel1..4  rad/s       wheel spin: front-right, front-left, rear-right, rear-left
30     z                 m           height of the centre of gravity above the road
=====  ================  ==========  ==================================================
"""

from __future__ import annotations

SCR_DEFAULT_TRACK_ANGLES_DEG: tuple[float, ...] = (
    -90.0, -75.0, -60.0, -45.0, -30.0, -20.0, -15.0, -10.0, -5.0, 0.0,
    5.0, 10.0, 15.0, 20.0, 30.0, 45.0, 60.0, 75.0, 90.0,
)
"""Range-finder angles the SCR example clients send in ``SCR(init ...)`` (paper Fig. 4)."""

TRACK_MAX_RANGE_M = 200.0

SENSOR_NAMES: tuple[str, ...] = (
    "angle", "gear", "rpm", "speedX", "speedY", "speedZ",
    *(f"track{i}" for i in range(1, 20)),
    "trackPos",
    *(f"wheelSpinVel{i}" for i in range(1, 5)),
    "z",
)
SENSOR_UNITS: tuple[str, ...] = (
    "rad", "-", "rpm", "km/h", "km/h", "km/h", *("m",) * 19, "-", *("rad/s",) * 4, "m",
)
OBS_DIM = len(SENSOR_NAMES)
SENSOR_INDEX: dict[str, int] = {name: i for i, name in enumerate(SENSOR_NAMES)}

IDX_ANGLE = SENSOR_INDEX["angle"]
IDX_GEAR = SENSOR_INDEX["gear"]
IDX_RPM = SENSOR_INDEX["rpm"]
IDX_SPEED_X = SENSOR_INDEX["speedX"]
IDX_SPEED_Y = SENSOR_INDEX["speedY"]
IDX_SPEED_Z = SENSOR_INDEX["speedZ"]
IDX_TRACK = slice(SENSOR_INDEX["track1"], SENSOR_INDEX["track19"] + 1)
IDX_TRACK_POS = SENSOR_INDEX["trackPos"]
IDX_WHEEL_SPIN = slice(SENSOR_INDEX["wheelSpinVel1"], SENSOR_INDEX["wheelSpinVel4"] + 1)
IDX_Z = SENSOR_INDEX["z"]

assert OBS_DIM == 31


def mirror_map(track_angles_deg: tuple[float, ...] = SCR_DEFAULT_TRACK_ANGLES_DEG) -> tuple[tuple[int, ...], tuple[float, ...]]:
    """The left-right mirror of the 31 sensors as ``(perm, sign)``: the mirrored observation is
    ``sign[i] * obs[perm[i]]``.

    Reflecting the world in the car's vertical longitudinal plane flips the sign of angle,
    speedY and trackPos, swaps range finder k with the one at the opposite angle (track_k ↔
    track_{20-k} for angles symmetric about 0) and the left and right wheels (1 ↔ 2, 3 ↔ 4), and
    leaves gear, rpm, speedX, speedZ and z as they are; the steering action changes sign. The
    car (car1-trb1) and its physics are left-right symmetric, so the mirror of a trajectory is a
    trajectory. The range-finder angles must be symmetric (``angles[k] == -angles[18 - k]``);
    otherwise there is no mirror and ``ValueError`` names the angles.
    """
    angles = tuple(float(a) for a in track_angles_deg)
    if len(angles) != 19 or any(angles[k] != -angles[18 - k] for k in range(19)):
        raise ValueError(f"mirror_map: the range-finder angles {list(angles)} are not symmetric about 0 "
                         "(need angles[k] == -angles[18 - k]); the sensors have no left-right mirror")
    perm = list(range(OBS_DIM))
    sign = [1.0] * OBS_DIM
    for name in ("angle", "speedY", "trackPos"):
        sign[SENSOR_INDEX[name]] = -1.0
    for k in range(1, 20):
        perm[SENSOR_INDEX[f"track{k}"]] = SENSOR_INDEX[f"track{20 - k}"]
    for a, b in ((1, 2), (3, 4)):
        perm[SENSOR_INDEX[f"wheelSpinVel{a}"]] = SENSOR_INDEX[f"wheelSpinVel{b}"]
        perm[SENSOR_INDEX[f"wheelSpinVel{b}"]] = SENSOR_INDEX[f"wheelSpinVel{a}"]
    return tuple(perm), tuple(sign)
