"""The tyre: TORCS simuv2's combined-slip magic formula for one wheel (Numba, inlined).

The magic formula's transcendental part runs in float32 through polynomial atan and sin, so the
car loop that calls it vectorises; the slip itself stays float64.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import jit_inline

V_MIN = 1.0  # m/s; slip denominators never go below this (stability near standstill)

# The magic formula's transcendental part in float32 (the slip itself stays float64): polynomial
# atan and sin so the loop vectorises, float32 for half the vector cost and a cheaper division
# (measured 19 % less physics time); |error| < 3e-7 on F / (mu Fz), far below the model's.
_F32 = np.float32
_A32 = tuple(_F32(c) for c in (0.9999961256980896, -0.3331736922264099, 0.19807815551757812, -0.1323334276676178,
                               0.07962366938591003, -0.0336042195558548, 0.006811792962253094))
F_A0, F_A1, F_A2, F_A3, F_A4, F_A5, F_A6 = _A32
_S32 = tuple(_F32(c) for c in (1.0, -0.16666647791862488, 0.008332899771630764, -0.00019800897280219942,
                               2.5904885205818573e-06))
F_S0, F_S1, F_S2, F_S3, F_S4 = _S32
F_ONE = _F32(1.0)
F_HALF_PI = _F32(0.5 * math.pi)
F_PI = _F32(math.pi)


@jit_inline
def _atan_pos32(x):
    """atan(x) for float32 x >= 0, |error| < 3e-7."""
    big = x > F_ONE
    t = F_ONE / x if big else x
    t2 = t * t
    p = F_A6
    p = p * t2 + F_A5
    p = p * t2 + F_A4
    p = p * t2 + F_A3
    p = p * t2 + F_A2
    p = p * t2 + F_A1
    p = p * t2 + F_A0
    p = p * t
    return F_HALF_PI - p if big else p


@jit_inline
def _sin_0_pi32(x):
    """sin(x) for float32 x in [0, pi], |error| < 1e-7."""
    t = F_PI - x if x > F_HALF_PI else x
    t2 = t * t
    p = F_S4
    p = p * t2 + F_S3
    p = p * t2 + F_S2
    p = p * t2 + F_S1
    p = p * t2 + F_S0
    return p * t


@jit_inline
def _magic32(bx, mf_c, mf_e):
    """sin(C atan(Bx (1 - E) + E atan(Bx))) in float32 (bx, mf_c, mf_e float32)."""
    return _sin_0_pi32(mf_c * _atan_pos32(bx * (F_ONE - mf_e) + mf_e * _atan_pos32(bx)))


@jit_inline
def _tyre(vwx, vwy, cd, sd, omega, radius, fz, mu, mf_b, mf_c, mf_e):
    """TORCS simuv2 wheel force (combined slip, magic formula) for one wheel.

    vwx, vwy: wheel hub velocity in the car's frame; cd, sd: cos/sin of the wheel's steer;
    returns (Fx, Fy) in the car's frame, Ft along the wheel, k = F / slip (>= 0), the secant
    stiffness the implicit spin update uses, and 1 / the slip denominator.
    """
    vt = vwx * cd + vwy * sd
    vn = -vwx * sd + vwy * cd
    v = math.sqrt(vwx * vwx + vwy * vwy)
    inv_den = 1.0 / max(v, V_MIN)
    sx = (vt - omega * radius) * inv_den
    sy = vn * inv_den  # = sin(slip angle) above V_MIN
    s = math.sqrt(sx * sx + sy * sy)
    stmp = min(s, 1.5)
    f = np.float64(_magic32(np.float32(mf_b * stmp), mf_c, mf_e)) * fz * mu
    k = f / max(s, 1e-12)
    ft = -k * sx
    fn = -k * sy
    return ft * cd - fn * sd, ft * sd + fn * cd, ft, k, inv_den
