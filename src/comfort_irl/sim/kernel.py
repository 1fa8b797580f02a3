"""The one simulator kernel: physics and sensors of N cars at once (structure of arrays, Numba).

Everything the single env, the vector env and the SCR server step goes through ``Simulator``.

Physics (per car, ``physics_dt`` substeps inside each ``control_dt`` control step): a planar
single-track body (x, y, yaw; vx, vy in the car's frame; yaw rate r) carried by four wheels at
their car1-trb1 positions, each with its own spin velocity and TORCS's combined-slip magic
formula (``vehicle.py``); front steering rate-limited to 360 deg/s; rear-wheel drive from the
engine torque curve through the gearbox (engine inertia reflected to the rear wheels, no drive
torque for ``shift_time_s`` after a shift); brakes; aerodynamic drag and downforce; rolling
resistance; longitudinal load transfer; and a heave mode (CG height z, vertical speed vz) on
the suspension springs and dampers, driven by the downforce. Integration is semi-implicit
Euler: the wheel spin update treats the tyre force implicitly (linearised in the spin and the
hub speed) and the heave damper implicitly, so the stiff wheel and damper modes do not bound the
step; the tyres see the steering angle at mid-substep.

The physics step: 2 ms (TORCS's 500 Hz), chosen by ``test_physics_step_matches_a_much_finer_step``
against 0.25 ms over the Z course. Largest differences at 2 ms: smooth lane keeping 1.4 mm and
0.0008 g; lane keeping with +-0.2 uniform steering noise (the baseline trajectories) 4 mm and
0.017 g; a launch from rest 5 cm and 0.5 km/h. At 4 ms the noisy case doubles (0.036 g) and the
launch goes wrong (2.3 m, 3 km/h: the longitudinal slip mode near walking speed is stiff), so
4 ms is not used although it would halve the physics cost.

Sensors follow the SCR server (``scr_server.cpp`` and ``sensors.cpp`` of the SCR patch for
TORCS), checked against its sources:

* ``angle`` = track axis direction - car heading (``RtTrackSideTgAngleL - _yaw``), in [-pi, pi]:
  positive when the road points to the left of the car.
* ``trackPos`` = 2 toMiddle / width, toMiddle > 0 on the LEFT half: +1 at the left edge.
* range finders: a client angle a [deg] looks at car heading - a, i.e. positive angles look
  to the RIGHT (sensors.cpp passes -(track angle - yaw + a) to a routine where > 0 is left).
  So track1 (-90 deg) looks left, track19 (+90 deg) right, track10 straight ahead. They read
  the exact distance from the CG to the road edge (straight lines and circular arcs), capped at
  200 m, and all -1 while |trackPos| > 1.
* ``wheelSpinVel`` in TORCS's wheel order: front right, front left, rear right, rear left.
* speedX/Y/Z in km/h in the car's frame (Y left, Z up), ``z`` the CG height above the road,
  ``rpm`` the engine speed in 1/min, ``gear`` -1..6.

Lateral acceleration per control step: ``lat_acc_g`` is the physical a_y = dvy/dt + vx r
(the sum of lateral forces over the mass), averaged over the substeps, in g;
``lat_acc_proxy_g`` is what a TORCS client can compute, (vy_end - vy_start) / control_dt, in g.

Numba: ``@njit(cache=True, fastmath=..., error_model="numpy")``. Cars are processed in blocks
of ``BLOCK``; inside a block the innermost loops run over cars so LLVM vectorises them, which
takes ``error_model="numpy"`` (no division checks), unsigned loop indices (no negative-index
wraparound), polynomial atan/sin (float32 for the magic formula) and raised alias-check limits.
Batches of ``PARALLEL_MIN_CARS`` or more run their blocks on Numba's workqueue threads. No
reassociation is allowed, so a car gets bit-identical numbers alone or in any batch. If the Numba
cache directory is not writable the kernel compiles without caching.

``rpm`` is the engine speed in 1/min; TORCS's SCR server sends ``_enginerpm * 10`` (rad/s x 10,
4.7 % above 1/min), which an SCR bridge may reproduce.
"""

from __future__ import annotations

import math
import hashlib
import os
from pathlib import Path
from typing import Any

import llvmlite.binding as llvm
import numba
import numpy as np

from ..io import numba_cache_ok
from . import track as trk
from .observation import (
    IDX_ANGLE, IDX_GEAR, IDX_RPM, IDX_SPEED_X, IDX_SPEED_Y, IDX_SPEED_Z, IDX_TRACK, IDX_TRACK_POS,
    IDX_WHEEL_SPIN, IDX_Z, OBS_DIM, SCR_DEFAULT_TRACK_ANGLES_DEG, TRACK_MAX_RANGE_M,
)
from .vehicle import GRAVITY, P, VehicleParams

__all__ = ["Simulator", "DEFAULT_PHYSICS_DT", "DEFAULT_CONTROL_DT", "gear_for_speed"]

DEFAULT_CONTROL_DT = 0.02  # s, stock TORCS driver step (50 Hz)
DEFAULT_PHYSICS_DT = 0.002  # s, TORCS simulation step (500 Hz); see the accuracy test
KMH = 3.6
RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
V_MIN = 1.0  # m/s; slip denominators never go below this (stability near standstill)
MAX_HINGES = 12  # inner knots of the engine torque curve the kernel evaluates
BLOCK = 256  # cars per block: a block's state rows stay in L1/L2 over the substeps
PARALLEL_MIN_CARS = 2 * BLOCK  # smaller batches run on the calling thread
_TRACK0 = IDX_TRACK.start
_WHEEL0 = IDX_WHEEL_SPIN.start


def _invalidate_stale_cache() -> None:
    """Drop Numba's cache of this package when any ``sim/*.py`` source changed.

    Numba keys a cached function on the timestamp of the file it is defined in only; the env's
    fused step (env.py) inlines kernel.py's physics, so editing kernel.py alone would keep the
    old physics running from the cache. A hash of all sim sources, stored beside the cache,
    catches that: when it differs, this package's ``*.nbi``/``*.nbc`` files are removed.
    """
    here = Path(__file__).parent
    digest = hashlib.sha256()
    for src in sorted(here.glob("*.py")):
        digest.update(src.name.encode() + b"\0" + src.read_bytes())
    want = digest.hexdigest()
    env_dir = os.environ.get("NUMBA_CACHE_DIR")
    roots = [Path(env_dir)] if env_dir else [here / "__pycache__"]
    stamp = roots[0] / "comfort_irl_sim_sources.sha256"
    try:
        if stamp.exists() and stamp.read_text().strip() == want:
            return
        for root in roots:
            for f in [*root.rglob("*.nbi"), *root.rglob("*.nbc")]:
                if env_dir is None or "comfort_irl" in str(f):
                    f.unlink(missing_ok=True)
        tmp = stamp.with_name(f".{stamp.name}.{os.getpid()}.tmp")
        tmp.write_text(want + "\n")
        os.replace(tmp, stamp)
    except OSError:
        pass  # an unwritable cache is handled by _cache_ok (no caching)


_CACHE = numba_cache_ok(__file__)
if _CACHE:
    _invalidate_stale_cache()
# The parallel drivers are short calls (a few ms) made thousands of times: Numba's "workqueue"
# layer starts them cheaply, its OpenMP layer measured far slower here. An explicit NUMBA_THREADING_LAYER still wins.
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"


def _prefer_wide_vectors() -> None:
    """On AVX-512 hosts let LLVM use 512-bit vectors (its default tuning stops at 256 bits):
    measured 20 % less time per physics substep here. Only the vector width changes, never the
    arithmetic. Applies to code compiled after this import; an explicit NUMBA_CPU_FEATURES wins."""
    if os.environ.get("NUMBA_CPU_FEATURES") or numba.config.CPU_FEATURES:
        return
    try:
        llvm.initialize_native_target()
        features = llvm.get_host_cpu_features().flatten()
    except RuntimeError:
        return
    if "+avx512f" in features.split(","):
        numba.config.CPU_FEATURES = features + ",-prefer-256-bit"


_prefer_wide_vectors()
# The physics loop reads and writes ~25 state rows per car; LLVM's default limits on runtime
# alias checks (8 pointer pairs) would leave it scalar. Raising them only changes how loops are
# vectorised (measured: see benchmarks/sim_throughput.py), not what they compute.
for _opt in ("-runtime-memory-check-threshold=4096", "-memory-check-merge-threshold=4096",
             "-vectorize-memory-check-threshold=4096"):
    llvm.set_option("", _opt)
# No reassociation: the scalar remainder and the vector body of a loop then round alike, so a
# car gives the same numbers alone (single env) and in a batch (vector env).
_FASTMATH = {"nnan", "ninf", "nsz", "arcp", "contract", "afn"}
_jit = numba.njit(cache=_CACHE, fastmath=_FASTMATH, error_model="numpy")
_jit_inline = numba.njit(cache=_CACHE, fastmath=_FASTMATH, error_model="numpy", inline="always")

# State rows of Simulator.state (float64, shape (NS, N)).
(X, Y, PSI, CPSI, SPSI, VX, VY, R, Z, VZ, W0, W1, W2, W3, DELTA, AX, SHIFT_T, AY_SUM, RPM,
 S, D, HT, S0, TIME, LATACC, PROXY, VY0) = range(27)
NS = 27
# Per-step control rows (float64, shape (NC, N)), filled by Simulator.step.
C_DELTA, C_THR, C_BRK, C_G, C_EFF, C_IR = range(6)
NC = 6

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


@_jit_inline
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


@_jit_inline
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


@_jit_inline
def _magic32(bx, mf_c, mf_e):
    """sin(C atan(Bx (1 - E) + E atan(Bx))) in float32 (bx, mf_c, mf_e float32)."""
    return _sin_0_pi32(mf_c * _atan_pos32(bx * (F_ONE - mf_e) + mf_e * _atan_pos32(bx)))


@_jit_inline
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


# Parameter indices as module constants (Numba reads module-level ints, not class attributes).
_P_BRAKE_F = P.BRAKE_F
_P_STEER_LOCK = P.STEER_LOCK
_P_SHIFT_TIME = P.SHIFT_TIME
_P_I_ENGINE = P.I_ENGINE
_P_BRAKE_R = P.BRAKE_R
_P_CG_H = P.CG_H
_P_C_HEAVE = P.C_HEAVE
_P_ENGINE_BRAKE = P.ENGINE_BRAKE
_P_FZ_F = P.FZ_F
_P_FZ_R = P.FZ_R
_P_IDLE_RPM = P.IDLE_RPM
_P_IWF = P.IWF
_P_IWR = P.IWR
_P_IZ = P.IZ
_P_K_DRAG = P.K_DRAG
_P_K_HEAVE = P.K_HEAVE
_P_K_LIFT_F = P.K_LIFT_F
_P_K_LIFT_R = P.K_LIFT_R
_P_LF = P.LF
_P_LIMITER_RPM = P.LIMITER_RPM
_P_LR = P.LR
_P_MASS = P.MASS
_P_MF_B = P.MF_B
_P_MF_C = P.MF_C
_P_MF_E = P.MF_E
_P_MU_F = P.MU_F
_P_MU_R = P.MU_R
_P_RF = P.RF
_P_ROLL_RES = P.ROLL_RES
_P_RR = P.RR
_P_STEER_RATE = P.STEER_RATE
_P_YF = P.YF
_P_YR = P.YR


@_jit
def _physics_block(st, ctl, prm, hinge, n_sub, dt, b0, b1):
    """Advance cars b0..b1-1 by ``n_sub`` substeps of ``dt`` (the control values held)."""
    m = prm[_P_MASS]
    inv_m = 1.0 / m
    inv_iz = 1.0 / prm[_P_IZ]
    lf = prm[_P_LF]
    lr = prm[_P_LR]
    wb = lf + lr
    yf = prm[_P_YF]
    yr = prm[_P_YR]
    rf = prm[_P_RF]
    rr = prm[_P_RR]
    rf2 = rf * rf
    rr2 = rr * rr
    inv_iwf = 1.0 / prm[_P_IWF]
    mf_b = prm[_P_MF_B]
    mf_c = np.float32(prm[_P_MF_C])
    mf_e = np.float32(prm[_P_MF_E])
    mu_f = prm[_P_MU_F]
    mu_r = prm[_P_MU_R]
    fz_f0 = prm[_P_FZ_F]
    fz_r0 = prm[_P_FZ_R]
    c_rr = prm[_P_ROLL_RES]
    k_drag = prm[_P_K_DRAG]
    k_lf = prm[_P_K_LIFT_F]
    k_lr = prm[_P_K_LIFT_R]
    idle = prm[_P_IDLE_RPM]
    limiter = prm[_P_LIMITER_RPM]
    eb = prm[_P_ENGINE_BRAKE]
    steer_rate = prm[_P_STEER_RATE] * dt
    brk_f = prm[_P_BRAKE_F]
    brk_r = prm[_P_BRAKE_R]
    k_h = prm[_P_K_HEAVE]
    c_h = prm[_P_C_HEAVE]
    h_cg = prm[_P_CG_H]
    hinge_t0 = hinge[0, 0]
    hinge_s0 = hinge[1, 0]
    hinge_last = hinge[2, 0]
    # MAX_HINGES inner knots, written out so the car loop stays the innermost loop
    h_r0, h_r1, h_r2, h_r3, h_r4, h_r5 = hinge[0, 1], hinge[0, 2], hinge[0, 3], hinge[0, 4], hinge[0, 5], hinge[0, 6]
    h_r6, h_r7, h_r8, h_r9, h_r10, h_r11 = hinge[0, 7], hinge[0, 8], hinge[0, 9], hinge[0, 10], hinge[0, 11], hinge[0, 12]
    h_c0, h_c1, h_c2, h_c3, h_c4, h_c5 = hinge[1, 1], hinge[1, 2], hinge[1, 3], hinge[1, 4], hinge[1, 5], hinge[1, 6]
    h_c6, h_c7, h_c8, h_c9, h_c10, h_c11 = hinge[1, 7], hinge[1, 8], hinge[1, 9], hinge[1, 10], hinge[1, 11], hinge[1, 12]
    iwr_free = prm[_P_IWR]
    heave_den = 1.0 / (1.0 + dt * c_h * inv_m)

    for i in range(numba.uint64(b0), numba.uint64(b1)):  # unsigned: no negative-index wraparound, so LLVM vectorises
        st[AY_SUM, i] = 0.0
        st[VY0, i] = st[VY, i]

    for _ in range(n_sub):
        for i in range(numba.uint64(b0), numba.uint64(b1)):  # unsigned: no negative-index wraparound, so LLVM vectorises
            x = st[X, i]
            y = st[Y, i]
            psi = st[PSI, i]
            cp = st[CPSI, i]
            sp = st[SPSI, i]
            vx = st[VX, i]
            vy = st[VY, i]
            r = st[R, i]
            z = st[Z, i]
            vz = st[VZ, i]
            w0 = st[W0, i]
            w1 = st[W1, i]
            w2 = st[W2, i]
            w3 = st[W3, i]
            delta = st[DELTA, i]
            ax_prev = st[AX, i]
            shift_t = st[SHIFT_T, i]
            g_ratio = ctl[C_G, i]
            eff = ctl[C_EFF, i]
            iwr = ctl[C_IR, i]
            thr = ctl[C_THR, i]
            brk = ctl[C_BRK, i]

            # steering, rate-limited (TORCS steer.cpp)
            # the tyres see the wheel angle at mid-substep (a first-order sample of the steering
            # ramp would bias a_y by C_alpha * rate * dt / 2m, ~0.1 g at dt = 2 ms)
            dd = min(max(ctl[C_DELTA, i] - delta, -steer_rate), steer_rate)
            dm = delta + 0.5 * dd
            delta = delta + dd
            d2 = dm * dm
            cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)))
            sd = dm * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))))

            # wheel loads: static + downforce, longitudinal transfer
            vx2 = vx * vx
            transfer = m * ax_prev * h_cg / wb
            fzf = max(0.5 * (fz_f0 + k_lf * vx2 - transfer), 0.0)
            fzr = max(0.5 * (fz_r0 + k_lr * vx2 + transfer), 0.0)

            # engine on the rear wheels
            w_rear = 0.5 * (w2 + w3)
            rpm = max(abs(w_rear * g_ratio) * RPM_PER_RAD_S, idle)
            # full-load torque: the car file's piecewise-linear curve as a sum of hinges
            # (no table lookup, so the loop vectorises); constant beyond the last point
            rc = min(rpm, hinge_last)
            tmax = (hinge_t0 + hinge_s0 * rc
                    + h_c0 * max(rc - h_r0, 0.0) + h_c1 * max(rc - h_r1, 0.0) + h_c2 * max(rc - h_r2, 0.0)
                    + h_c3 * max(rc - h_r3, 0.0) + h_c4 * max(rc - h_r4, 0.0) + h_c5 * max(rc - h_r5, 0.0)
                    + h_c6 * max(rc - h_r6, 0.0) + h_c7 * max(rc - h_r7, 0.0) + h_c8 * max(rc - h_r8, 0.0)
                    + h_c9 * max(rc - h_r9, 0.0) + h_c10 * max(rc - h_r10, 0.0) + h_c11 * max(rc - h_r11, 0.0))
            thr_eff = thr if rpm < limiter else 0.0
            t_eng = thr_eff * tmax - (1.0 - thr_eff) * eb * tmax * (1.0 if rpm > idle + 50.0 else 0.0)
            engaged = 1.0 if shift_t <= 0.0 else 0.0
            t_wheel = 0.5 * t_eng * g_ratio * eff * engaged
            iwr_eff = iwr if shift_t <= 0.0 else iwr_free
            shift_t = shift_t - dt

            # tyres: hub velocities (wheel at (xw, yw): vx - r yw, vy + r xw)
            fx0, fy0, ft0, k0, inv_den0 = _tyre(vx + r * yf, vy + r * lf, cd, sd, w0, rf, fzf, mu_f, mf_b, mf_c, mf_e)
            fx1, fy1, ft1, k1, inv_den1 = _tyre(vx - r * yf, vy + r * lf, cd, sd, w1, rf, fzf, mu_f, mf_b, mf_c, mf_e)
            fx2, fy2, ft2, k2, inv_den2 = _tyre(vx + r * yr, vy - r * lr, 1.0, 0.0, w2, rr, fzr, mu_r, mf_b, mf_c, mf_e)
            fx3, fy3, ft3, k3, inv_den3 = _tyre(vx - r * yr, vy - r * lr, 1.0, 0.0, w3, rr, fzr, mu_r, mf_b, mf_c, mf_e)

            # wheel spin: I dw/dt = T_drive - Ft R, the tyre term implicit; then the brake
            b_f = brk * brk_f * dt
            b_r = brk * brk_r * dt
            # Linearised in both the spin and the hub speed: Ft(w + dw, v + dv) ~ Ft + k R/den dw
            # - k/den dv with dv = ax dt (the last substep's acceleration). Leaving dv out would
            # lag the slip behind an accelerating car (force short by k ax dt / den per wheel).
            inv_ir = 1.0 / iwr_eff
            dv = ax_prev * dt
            w0 = w0 + dt * (-ft0 + k0 * inv_den0 * dv) * rf * inv_iwf / (1.0 + dt * k0 * rf2 * inv_den0 * inv_iwf)
            w1 = w1 + dt * (-ft1 + k1 * inv_den1 * dv) * rf * inv_iwf / (1.0 + dt * k1 * rf2 * inv_den1 * inv_iwf)
            w2 = w2 + dt * (t_wheel + (-ft2 + k2 * inv_den2 * dv) * rr) * inv_ir / (1.0 + dt * k2 * rr2 * inv_den2 * inv_ir)
            w3 = w3 + dt * (t_wheel + (-ft3 + k3 * inv_den3 * dv) * rr) * inv_ir / (1.0 + dt * k3 * rr2 * inv_den3 * inv_ir)
            bw = b_f * inv_iwf
            w0 = w0 - bw if w0 > bw else (w0 + bw if w0 < -bw else 0.0)
            w1 = w1 - bw if w1 > bw else (w1 + bw if w1 < -bw else 0.0)
            bw = b_r * inv_ir
            w2 = w2 - bw if w2 > bw else (w2 + bw if w2 < -bw else 0.0)
            w3 = w3 - bw if w3 > bw else (w3 + bw if w3 < -bw else 0.0)

            # body forces: tyres, drag, rolling resistance (smoothed sign)
            speed = math.sqrt(vx2 + vy * vy)
            f_rr = c_rr * 2.0 * (fzf + fzr) * min(max(vx * 10.0, -1.0), 1.0)  # sign(vx), linear below 0.1 m/s
            fx = fx0 + fx1 + fx2 + fx3 - k_drag * vx * speed - f_rr
            fy = fy0 + fy1 + fy2 + fy3 - k_drag * vy * speed
            mz = lf * (fy0 + fy1) - lr * (fy2 + fy3) + yf * (fx0 - fx1) + yr * (fx2 - fx3)
            ax = fx * inv_m
            ay = fy * inv_m

            vx = vx + dt * (ax + r * vy)
            vy = vy + dt * (ay - r * vx)
            r = r + dt * mz * inv_iz

            # heading: rotate (cos, sin) by r dt (small angle) and integrate the position
            ph = r * dt
            ph2 = ph * ph
            cph = 1.0 - ph2 * (0.5 - ph2 * (1.0 / 24.0))
            sph = ph * (1.0 - ph2 * (1.0 / 6.0 - ph2 * (1.0 / 120.0)))
            cp2 = cp * cph - sp * sph
            sp = sp * cph + cp * sph
            cp = cp2
            psi = psi + ph
            x = x + dt * (vx * cp - vy * sp)
            y = y + dt * (vx * sp + vy * cp)

            # heave: m z'' = -k (z - h) - c z' - downforce (damper implicit)
            down = (k_lf + k_lr) * vx2
            vz = (vz + dt * (-k_h * (z - h_cg) - down) * inv_m) * heave_den
            z = z + dt * vz

            st[X, i] = x
            st[Y, i] = y
            st[PSI, i] = psi
            st[CPSI, i] = cp
            st[SPSI, i] = sp
            st[VX, i] = vx
            st[VY, i] = vy
            st[R, i] = r
            st[Z, i] = z
            st[VZ, i] = vz
            st[W0, i] = w0
            st[W1, i] = w1
            st[W2, i] = w2
            st[W3, i] = w3
            st[DELTA, i] = delta
            st[AX, i] = ax
            st[SHIFT_T, i] = shift_t
            st[AY_SUM, i] = st[AY_SUM, i] + ay
            st[RPM, i] = rpm

    inv_ctrl = 1.0 / (n_sub * dt)
    for i in range(numba.uint64(b0), numba.uint64(b1)):  # unsigned: no negative-index wraparound, so LLVM vectorises
        # renormalise the heading's (cos, sin) and wrap the yaw into [-pi, pi]
        cp = st[CPSI, i]
        sp = st[SPSI, i]
        nrm = 1.0 / math.sqrt(cp * cp + sp * sp)
        st[CPSI, i] = cp * nrm
        st[SPSI, i] = sp * nrm
        psi = st[PSI, i]
        st[PSI, i] = psi - 2.0 * math.pi * math.floor((psi + math.pi) / (2.0 * math.pi))
        st[LATACC, i] = st[AY_SUM, i] / n_sub / GRAVITY
        st[PROXY, i] = (st[VY, i] - st[VY0, i]) * inv_ctrl / GRAVITY
        st[TIME, i] = st[TIME, i] + n_sub * dt


@_jit
def _wrap(a):
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@_jit
def _local(row, x, y):
    """(u along the segment, offset, track heading) of a point for one geometry row."""
    h0 = row[trk.SEG_H0]
    if row[trk.SEG_KIND] == trk.KIND_STRAIGHT:
        dx = x - row[trk.SEG_X0]
        dy = y - row[trk.SEG_Y0]
        c = math.cos(h0)
        s = math.sin(h0)
        return dx * c + dy * s, -dx * s + dy * c, h0
    sigma = row[trk.SEG_SIGMA]
    radius = row[trk.SEG_R]
    vx = x - row[trk.SEG_CX]
    vy = y - row[trk.SEG_CY]
    rho = math.sqrt(vx * vx + vy * vy)
    d = sigma * (radius - rho)
    h = math.atan2(sigma * vx, -sigma * vy)
    half = 0.5 * row[trk.SEG_LEN] / radius
    theta = sigma * _wrap(h - h0 - sigma * half) + half
    return radius * theta, d, h0 + sigma * theta


@_jit
def _frenet_update(st, seg_idx, segs, b0, b1):
    """Per-car (s, offset, track heading), walking each car's segment index to its neighbours."""
    last = segs.shape[0] - 1
    for i in range(numba.uint64(b0), numba.uint64(b1)):  # unsigned: no negative-index wraparound, so LLVM vectorises
        j = seg_idx[i]
        x = st[X, i]
        y = st[Y, i]
        u, d, h = _local(segs[j], x, y)
        for _ in range(segs.shape[0]):
            if u < 0.0 and j > 0:
                j -= 1
            elif u > segs[j, trk.SEG_LEN] and j < last:
                j += 1
            else:
                break
            u, d, h = _local(segs[j], x, y)
        seg_idx[i] = j
        st[S, i] = segs[j, trk.SEG_S0] + u
        st[D, i] = d
        st[HT, i] = _wrap(h)


@_jit
def _rays_block(st, pieces, ray_c, ray_s, s_window, out, dx, dy, best, b0, b1):
    """Range finders of cars b0..b1-1: exact first hit of each ray on the road edges, capped.

    out: (K, N) float64, row k for ray k; ray k of car i points along heading - angle_k; dx, dy,
    best are scratch arrays of length N. Pieces whose s-range is further than ``s_window`` from
    every car of the block are skipped (a 200 m ray inside the road cannot reach them).
    """
    n_rays = ray_c.shape[0]
    n_pc = pieces.shape[0]
    px = st[X]
    py = st[Y]
    cps = st[CPSI]
    sps = st[SPSI]
    ss = st[S]
    s_lo = 1e300
    s_hi = -1e300
    for i in range(numba.uint64(b0), numba.uint64(b1)):  # unsigned: no negative-index wraparound, so LLVM vectorises
        s_lo = min(s_lo, ss[i])
        s_hi = max(s_hi, ss[i])
    for k in range(n_rays):
        ca = ray_c[k]
        sa = ray_s[k]
        for i in range(numba.uint64(b0), numba.uint64(b1)):  # unsigned: no negative-index wraparound, so LLVM vectorises
            dx[i] = cps[i] * ca + sps[i] * sa  # cos(psi - a)
            dy[i] = sps[i] * ca - cps[i] * sa  # sin(psi - a)
            best[i] = TRACK_MAX_RANGE_M
        for p in range(n_pc):
            if pieces[p, trk.PC_S1] < s_lo - s_window or pieces[p, trk.PC_S0] > s_hi + s_window:
                continue
            if pieces[p, trk.PC_KIND] == trk.KIND_STRAIGHT:
                _ray_line(pieces[p, trk.PC_AX], pieces[p, trk.PC_AY], pieces[p, trk.PC_BX] - pieces[p, trk.PC_AX],
                          pieces[p, trk.PC_BY] - pieces[p, trk.PC_AY], px, py, dx, dy, best, b0, b1)
            else:
                sg = pieces[p, trk.PC_SIGMA]
                _ray_arc(pieces[p, trk.PC_CX], pieces[p, trk.PC_CY], pieces[p, trk.PC_R],
                         pieces[p, trk.PC_U0X] * sg, pieces[p, trk.PC_U0Y] * sg,
                         pieces[p, trk.PC_U1X] * sg, pieces[p, trk.PC_U1Y] * sg, px, py, dx, dy, best, b0, b1)
        row = out[k]
        for i in range(numba.uint64(b0), numba.uint64(b1)):  # unsigned: no negative-index wraparound, so LLVM vectorises
            row[i] = best[i]


@_jit
def _pack_block(st, gear, rays, half_width, obs, b0, b1):
    """The 31 SCR sensors of cars b0..b1-1 into the float32 rows of ``obs``."""
    inv_half = 1.0 / half_width
    for i in range(numba.uint64(b0), numba.uint64(b1)):  # unsigned: no negative-index wraparound, so LLVM vectorises
        tp = st[D, i] * inv_half
        off = abs(tp) > 1.0
        obs[i, IDX_ANGLE] = _wrap(st[HT, i] - st[PSI, i])
        obs[i, IDX_GEAR] = gear[i]
        obs[i, IDX_RPM] = st[RPM, i]
        obs[i, IDX_SPEED_X] = st[VX, i] * KMH
        obs[i, IDX_SPEED_Y] = st[VY, i] * KMH
        obs[i, IDX_SPEED_Z] = st[VZ, i] * KMH
        for k in range(19):
            obs[i, _TRACK0 + k] = -1.0 if off else rays[k, i]
        obs[i, IDX_TRACK_POS] = tp
        obs[i, _WHEEL0] = st[W0, i]
        obs[i, _WHEEL0 + 1] = st[W1, i]
        obs[i, _WHEEL0 + 2] = st[W2, i]
        obs[i, _WHEEL0 + 3] = st[W3, i]
        obs[i, IDX_Z] = st[Z, i]


@_jit
def _controls_block(st, ctl, gear, prm, gear_tab, steer, accel, brake, gear_cmd, b0, b1):
    """Clip and latch the controls of cars b0..b1-1: steer in [-1, 1] (x steer lock), accel and
    brake in [0, 1], gear in -1..6 (a change starts the shift time). Each control array holds
    one value per car or a single value for all."""
    lock = prm[_P_STEER_LOCK]
    shift = prm[_P_SHIFT_TIME]
    iwr = prm[_P_IWR]
    i_eng = prm[_P_I_ENGINE]
    one_s = steer.shape[0] == 1
    one_a = accel.shape[0] == 1
    one_b = brake.shape[0] == 1
    one_g = gear_cmd.shape[0] == 1
    for i in range(b0, b1):
        s = steer[0] if one_s else steer[i]
        a = accel[0] if one_a else accel[i]
        b = brake[0] if one_b else brake[i]
        g = gear_cmd[0] if one_g else gear_cmd[i]
        ctl[C_DELTA, i] = min(max(s, -1.0), 1.0) * lock
        ctl[C_THR, i] = min(max(a, 0.0), 1.0)
        ctl[C_BRK, i] = min(max(b, 0.0), 1.0)
        g = min(max(g, -1), 6)
        if g != gear[i]:
            st[SHIFT_T, i] = shift
            gear[i] = g
        ratio = gear_tab[g + 1, 0]
        ctl[C_G, i] = ratio
        ctl[C_EFF, i] = gear_tab[g + 1, 1]
        ctl[C_IR, i] = iwr + 0.5 * i_eng * ratio * ratio  # engine inertia shared by the rear wheels


_jit_par = numba.njit(cache=_CACHE, fastmath=_FASTMATH, error_model="numpy", parallel=True)


@_jit
def _step_serial(st, ctl, gear, prm, gear_tab, hinge, n_sub, dt, seg_idx, segs, steer, accel, brake, gear_cmd, block):
    n = st.shape[1]
    for b0 in range(0, n, block):
        b1 = min(b0 + block, n)
        _controls_block(st, ctl, gear, prm, gear_tab, steer, accel, brake, gear_cmd, b0, b1)
        _physics_block(st, ctl, prm, hinge, n_sub, dt, b0, b1)
        _frenet_update(st, seg_idx, segs, b0, b1)


@_jit_par
def _step_parallel(st, ctl, gear, prm, gear_tab, hinge, n_sub, dt, seg_idx, segs, steer, accel, brake, gear_cmd, block):
    n = st.shape[1]
    for b in numba.prange((n + block - 1) // block):
        b0 = b * block
        b1 = min(b0 + block, n)
        _controls_block(st, ctl, gear, prm, gear_tab, steer, accel, brake, gear_cmd, b0, b1)
        _physics_block(st, ctl, prm, hinge, n_sub, dt, b0, b1)
        _frenet_update(st, seg_idx, segs, b0, b1)


@_jit
def _observe_serial(st, gear, pieces, ray_c, ray_s, s_window, rays, scratch, half_width, obs, block):
    n = st.shape[1]
    for b0 in range(0, n, block):
        b1 = min(b0 + block, n)
        _rays_block(st, pieces, ray_c, ray_s, s_window, rays, scratch[0], scratch[1], scratch[2], b0, b1)
        _pack_block(st, gear, rays, half_width, obs, b0, b1)


@_jit_par
def _observe_parallel(st, gear, pieces, ray_c, ray_s, s_window, rays, scratch, half_width, obs, block):
    n = st.shape[1]
    for b in numba.prange((n + block - 1) // block):
        b0 = b * block
        b1 = min(b0 + block, n)
        _rays_block(st, pieces, ray_c, ray_s, s_window, rays, scratch[0], scratch[1], scratch[2], b0, b1)
        _pack_block(st, gear, rays, half_width, obs, b0, b1)


@_jit
def _ray_line(ax_, ay_, ex, ey, px, py, dx, dy, best, b0, b1):
    """best[i] = min(best[i], t) where ray i meets the segment A + u E, u in [0, 1], at t > 0."""
    for i in range(numba.uint64(b0), numba.uint64(b1)):  # unsigned: no negative-index wraparound, so LLVM vectorises
        qx = ax_ - px[i]
        qy = ay_ - py[i]
        dxi = dx[i]
        dyi = dy[i]
        den = dxi * ey - dyi * ex
        den = den if abs(den) > 1e-12 else 1e-12
        inv = 1.0 / den
        t = (qx * ey - qy * ex) * inv
        u = (qx * dyi - qy * dxi) * inv
        ok = (t > 1e-9) & (u >= 0.0) & (u <= 1.0)
        bi = best[i]
        best[i] = min(bi, t) if ok else bi


@_jit
def _ray_arc(cx, cy, rad, u0x, u0y, u1x, u1y, px, py, dx, dy, best, b0, b1):
    """best[i] = min(best[i], t) where ray i meets the circle (C, rad) inside the wedge from the
    radial U0 to U1 (signs folded in for the arc's direction; the wedge spans <= 90 deg)."""
    r2 = rad * rad
    for i in range(numba.uint64(b0), numba.uint64(b1)):  # unsigned: no negative-index wraparound, so LLVM vectorises
        mx = px[i] - cx
        my = py[i] - cy
        dxi = dx[i]
        dyi = dy[i]
        bb = mx * dxi + my * dyi
        disc = bb * bb - (mx * mx + my * my - r2)
        sq = math.sqrt(max(disc, 0.0))
        t1 = -bb - sq
        t2 = -bb + sq
        h1x = mx + t1 * dxi
        h1y = my + t1 * dyi
        h2x = mx + t2 * dxi
        h2y = my + t2 * dyi
        ok1 = (disc >= 0.0) & (t1 > 1e-9) & (u0x * h1y - u0y * h1x >= 0.0) & (h1x * u1y - h1y * u1x >= 0.0)
        ok2 = (disc >= 0.0) & (t2 > 1e-9) & (u0x * h2y - u0y * h2x >= 0.0) & (h2x * u1y - h2y * u1x >= 0.0)
        bi = best[i]
        bi = min(bi, t1) if ok1 else bi
        bi = min(bi, t2) if ok2 else bi
        best[i] = bi


def _hinges(curve: np.ndarray) -> np.ndarray:
    """A piecewise-linear curve (rows rpm, value; rpm increasing) as
    T(r) = t0 + s0 r + sum_k c_k max(r - r_k, 0) for r <= r_last (the kernel clamps r).

    Returns (3, 1 + K): column 0 holds (t0, s0, r_last), columns 1.. hold (r_k, c_k, 0) for the
    inner knots, c_k the change of slope there."""
    r, t = curve[:, 0], curve[:, 1]
    if np.any(np.diff(r) <= 0):
        raise ValueError("torque curve rpm values must increase")
    if len(r) - 2 > MAX_HINGES:
        raise ValueError(f"the kernel takes torque curves of at most {MAX_HINGES + 2} points, got {len(r)}")
    slopes = np.diff(t) / np.diff(r)
    out = np.zeros((3, 1 + MAX_HINGES))
    out[0, 1:] = r[-1]  # unused knots: at the clamp, zero slope change
    out[0, 0] = t[0] - slopes[0] * r[0]
    out[1, 0] = slopes[0]
    out[2, 0] = r[-1]
    out[0, 1:len(r) - 1] = r[1:-1]
    out[1, 1:len(r) - 1] = np.diff(slopes)
    return out


def gear_for_speed(speed_kmh: Any, params: VehicleParams, upshift_rpm: float = 7000.0) -> np.ndarray:
    """The lowest forward gear whose engine speed at ``speed_kmh`` stays at or below
    ``upshift_rpm`` (elementwise; 6 when none does)."""
    w = np.abs(np.asarray(speed_kmh, float)) / KMH / params.rear_tyre_radius_m
    rpm = w[..., None] * np.array([params.total_ratio(g) for g in range(1, 7)]) * RPM_PER_RAD_S
    return np.where(rpm <= upshift_rpm, np.arange(1, 7), 7).min(axis=-1).clip(max=6)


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
    ) -> None:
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
        self._ray_c = np.cos(np.radians(angles))
        self._ray_s = np.sin(np.radians(angles))
        self._prm = self.params.kernel_array()
        self._gear_tab = self.params.gear_table()
        self._hinge = _hinges(self.params.torque_table())
        geo = self.track.geometry
        self._segs = geo.segments
        self._pieces = geo.pieces
        radii = [s.radius_m for s in self.track.segments if s.kind == "arc"]
        stretch = max([r / (r - self.track.half_width_m) for r in radii], default=1.0)
        self._s_window = TRACK_MAX_RANGE_M * stretch + self.track.width_m

        n = self.num_cars
        self.state = np.zeros((NS, n))
        self.state[CPSI] = 1.0
        self._ctl = np.zeros((NC, n))
        self.gear = np.ones(n, dtype=np.int64)
        self._seg = np.zeros(n, dtype=np.int64)
        self._rays_out = np.zeros((19, n))
        self._scratch = np.zeros((3, n))
        self._obs = np.zeros((n, OBS_DIM), dtype=np.float32)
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
        prm = self._prm
        st[Z, idx] = prm[P.CG_H] - (prm[P.K_LIFT_F] + prm[P.K_LIFT_R]) * v * v / prm[P.K_HEAVE]
        self.gear[idx] = gear if gear is not None else gear_for_speed(spd, self.params)
        w_rear = v / self.params.rear_tyre_radius_m
        ratio = self._gear_tab[self.gear[idx] + 1, 0]
        st[RPM, idx] = np.maximum(np.abs(w_rear * ratio) * RPM_PER_RAD_S, prm[P.IDLE_RPM])
        self._seg[idx] = np.searchsorted(self._segs[:, trk.SEG_S0], s_m, side="right") - 1
        sub = np.zeros((NS, k))
        sub[X], sub[Y] = x, y
        seg_sub = self._seg[idx].copy()
        _frenet_update(sub, seg_sub, self._segs, 0, k)
        self._seg[idx] = seg_sub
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
        step = _step_parallel if self._parallel else _step_serial
        step(self.state, self._ctl, self.gear, self._prm, self._gear_tab, self._hinge, self.n_sub, self.physics_dt,
             self._seg, self._segs, self._controls(steer, np.float64, "steer"), self._controls(accel, np.float64, "accel"),
             self._controls(brake, np.float64, "brake"), self._controls(gear, np.int64, "gear"), BLOCK)
        self._obs_fresh = False

    # --- sensors ----------------------------------------------------------------------------
    def observe(self) -> np.ndarray:
        """The (N, 31) float32 SCR sensors (``observation.SENSOR_NAMES``); a fresh copy."""
        if not self._obs_fresh:
            observe = _observe_parallel if self._parallel else _observe_serial
            observe(self.state, self.gear, self._pieces, self._ray_c, self._ray_s, self._s_window, self._rays_out,
                    self._scratch, self.track.half_width_m, self._obs, BLOCK)
            self._obs_fresh = True
        return self._obs.copy()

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

    @property
    def off_track(self) -> np.ndarray:
        """|trackPos| > 1: the CG is beyond an edge (SCR's range finders then read -1)."""
        return np.abs(self.state[D]) > self.track.half_width_m

    @property
    def backwards(self) -> np.ndarray:
        """Facing against the track direction (cos(angle) < 0) or behind the start (distRaced < 0)."""
        return (np.cos(self.angle) < 0.0) | (self.dist_raced < 0.0)

    @property
    def finished(self) -> np.ndarray:
        """The CG has reached the end of the course."""
        return self.state[S] >= self.track.length_m


def num_threads() -> int:
    """Threads the parallel kernels use (``NUMBA_NUM_THREADS``, default: the CPU count)."""
    return int(numba.get_num_threads())


def threading_layer() -> str:
    """Numba's threading layer in use ("serial" before any parallel kernel ran)."""
    try:
        return str(numba.threading_layer())
    except ValueError:
        return "serial"
