"""Where each car is on the track (Frenet coordinates) and what it sees: the 31 SCR sensors (Numba).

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

``rpm`` is the engine speed in 1/min; TORCS's SCR server sends ``_enginerpm * 10`` (rad/s x 10,
4.7 % above 1/min), which an SCR bridge may reproduce.
"""

from __future__ import annotations

import math

import numba

from . import track as trk
from .jit import jit
from .layout import CPSI, D, HT, KMH, PSI, RPM, S, SPSI, VX, VY, VZ, W0, W1, W2, W3, X, Y, Z
from .observation import (
    IDX_ANGLE, IDX_GEAR, IDX_RPM, IDX_SPEED_X, IDX_SPEED_Y, IDX_SPEED_Z, IDX_TRACK, IDX_TRACK_POS,
    IDX_WHEEL_SPIN, IDX_Z, TRACK_MAX_RANGE_M,
)

_TRACK0 = IDX_TRACK.start
_WHEEL0 = IDX_WHEEL_SPIN.start


@jit
def _wrap(a):
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@jit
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


@jit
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


@jit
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


@jit
def _pack_block(st, gear, rays, half_width, z_offset, obs, b0, b1):
    """The 31 SCR sensors of cars b0..b1-1 into the float32 rows of ``obs`` (z: the heave state
    plus ``z_offset``, VehicleParams.z_sensor_offset_m)."""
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
        obs[i, IDX_Z] = st[Z, i] + z_offset



@jit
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


@jit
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
