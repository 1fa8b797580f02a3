"""The physics of N cars: controls latched, then substeps of the single-track body (Numba).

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
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from .jit import jit
from .layout import (
    AX, AY_SUM, C_BRK, C_DELTA, C_EFF, C_G, C_IR, C_THR, CPSI, DELTA, KMH, LATACC, PROXY, PSI, R, RPM,
    RPM_PER_RAD_S, SHIFT_T, SPSI, TIME, VX, VY, VY0, VZ, W0, W1, W2, W3, X, Y, Z,
)
from .tyre import _tyre
from .vehicle import GRAVITY, P, VehicleParams

__all__ = ["gear_for_speed", "MAX_HINGES"]

MAX_HINGES = 12  # inner knots of the engine torque curve the kernel evaluates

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


@jit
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



@jit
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

