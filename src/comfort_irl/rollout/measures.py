"""Comfort measures of a course run beside max |a_y|: what ride-comfort engineers read.

Pure functions on arrays, and ``comfort_measures(traj, threshold_g)`` that returns all of them
as one flat, JSON-ready dict (``MEASURE_KEYS``; ``None`` where a measure is undefined, e.g. a
run whose a_y was never read, or a trajectory without its control step in ``meta``):

* ``max_lat_acc_g`` / ``rms_lat_acc_g`` and ``max_lat_acc_proxy_g`` / ``rms_lat_acc_proxy_g``:
  max and RMS |a_y| of the physical a_y (v̇_y + v_x ψ̇) and of the proxy Δ speedY/Δt [g].
* ``rms_lat_jerk_g_s`` / ``max_lat_jerk_g_s``: lateral jerk of the physical a_y [g/s]
  (``lateral_jerk``): a centred moving average over ``JERK_WINDOW`` = 5 steps (0.1 s at the
  50 Hz control rate), then central differences. Not the unfiltered one-step difference the
  shaped stage's metrics call ``max_lat_jerk_g_s``.
* ``iso2631_wd_rms_m_s2``: the ISO 2631-1 frequency-weighted RMS of the lateral acceleration,
  weighting W_d (horizontal axes) with its band limiting (``wd_weighting``, ``wd_weighted_rms``),
  and ``iso2631_band``, the comfort reaction of ISO 2631-1 Annex C it falls in (``iso2631_band``).
* ``time_above_0p1g_frac`` / ``time_above_threshold_frac``: share of the run's control steps
  with |a_y| physical >= 0.1 g and >= the comfort threshold (>= as the comfort test fails at
  max |a_y| >= threshold, so a finished run passes exactly when the second share is 0).
* ``rms_steer_rate_deg_s`` / ``max_steer_rate_deg_s``: rate of the road-wheel steering angle
  [deg/s] (``steering_angle_deg``, ``steering_rate_deg_s``).

Sources and choices (filters, cut-offs, band rule): docs/decisions.md, "Comfort measures
(issue 14)".
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..sim.vehicle import GRAVITY, VehicleParams
from .schema import Trajectory

__all__ = [
    "MEASURE_KEYS", "NUMERIC_MEASURE_KEYS", "JERK_WINDOW", "WD_TAPER_S", "WD_PAD_S", "ISO2631_BANDS",
    "rms", "max_abs", "share_at_or_above", "lateral_jerk", "wd_weighting", "wd_weighted", "wd_weighted_rms",
    "iso2631_band", "steering_angle_deg", "steering_rate_deg_s", "comfort_measures", "measures_from_arrays",
    "summarize_measures",
]

NUMERIC_MEASURE_KEYS = (
    "max_lat_acc_g", "rms_lat_acc_g", "max_lat_acc_proxy_g", "rms_lat_acc_proxy_g",
    "rms_lat_jerk_g_s", "max_lat_jerk_g_s", "iso2631_wd_rms_m_s2",
    "time_above_0p1g_frac", "time_above_threshold_frac", "rms_steer_rate_deg_s", "max_steer_rate_deg_s",
)
MEASURE_KEYS = NUMERIC_MEASURE_KEYS + ("iso2631_band",)

JERK_WINDOW = 5
"""Samples of the centred moving average before differentiating a_y (0.1 s at 50 Hz): first
zero at 10 Hz, gain 0.94 at 2 Hz and about 0.71 at 4.4 Hz. A steering change is applied within
one 20 ms control step, so a_y moves in one-sample steps whose raw differences (content up to
the 25 Hz Nyquist frequency) would make the jerk a measure of the control rate; W_d, the
weighting for lateral comfort, falls to 0.25 at 8 Hz and 0.1 at 20 Hz."""

WD_TAPER_S = 5.0
WD_PAD_S = 30.0
"""What follows the record in the FFT of the W_d weighting: a raised-cosine taper from the last
value to 0 over ``WD_TAPER_S`` [s], then ``WD_PAD_S`` [s] of zeros. The weighting is causal, so
nothing after the record changes it, except through the one non-causal effect of a sampled
filter: W_d still passes 8 % at the 25 Hz Nyquist frequency, and the band-limited filter rings
(a Gibbs tail, decaying as 1/k) on both sides of a jump. A taper instead of a jump to zero keeps
that ringing out of the record's last samples. The zeros let the filter's slowest pole (the
0.4 Hz high-pass, decay time 1/(ζ ω₁) = 0.56 s) decay by e⁻⁵³ before the circular FFT wraps."""

# ISO 2631-1:1997 Annex A (the same parameters in ISO 8041's table of weightings): W_d, x and y axes
_WD_F1, _WD_F2 = 0.4, 100.0   # band limiting: 2nd-order Butterworth high- and low-pass [Hz], Q = 1/√2
_WD_F3, _WD_F4, _WD_Q4 = 2.0, 2.0, 0.63  # acceleration-velocity transition; W_d has no upward step

ISO2631_BANDS = (  # ISO 2631-1 Annex C (C.2.3): comfort reactions, by the band's lower limit [m/s²]
    (0.0, "not uncomfortable"),
    (0.315, "a little uncomfortable"),
    (0.5, "fairly uncomfortable"),
    (0.8, "uncomfortable"),
    (1.25, "very uncomfortable"),
    (2.0, "extremely uncomfortable"),
)


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _array(values: Any, name: str) -> np.ndarray:
    a = np.asarray(values, dtype=np.float64)
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"{name}: expected a non-empty 1-D array, got shape {a.shape}")
    return a


def _dt(control_dt_s: float) -> float:
    if not (isinstance(control_dt_s, (int, float)) and control_dt_s > 0 and math.isfinite(control_dt_s)):
        raise ValueError(f"control_dt_s must be a positive number [s], got {control_dt_s!r}")
    return float(control_dt_s)


def rms(values: Any) -> float:
    """Root mean square over the samples (NaN if any is NaN)."""
    a = _array(values, "rms")
    return float(np.sqrt(np.mean(a * a)))


def max_abs(values: Any) -> float:
    """max |values| (NaN if any is NaN)."""
    a = _array(values, "max_abs")
    return float(np.max(np.abs(a))) if np.all(np.isfinite(a)) else float("nan")


def share_at_or_above(values: Any, level: float) -> float:
    """Share of the samples with |value| >= ``level`` (each sample is one control step, so this
    is the share of the run's time); NaN if any sample is NaN."""
    a = _array(values, "share_at_or_above")
    if not np.all(np.isfinite(a)):
        return float("nan")
    return float(np.mean(np.abs(a) >= level))


def lateral_jerk(lat_acc: Any, control_dt_s: float, window: int = JERK_WINDOW) -> np.ndarray:
    """The derivative of ``lat_acc`` [unit/s]: a centred ``window``-sample moving average
    (zero-phase; only where the whole window lies inside the record, so ``len - window + 1``
    samples), then central differences (one-sided at the two ends, ``np.gradient``). The jerk of a
    ramp is its slope; a step of height H gives a triangle of height H/(window·dt) whose integral
    is H. Empty when the record is shorter than ``window + 1`` samples."""
    dt = _dt(control_dt_s)
    if not (isinstance(window, int) and window >= 1):
        raise ValueError(f"lateral_jerk: window must be an int >= 1, got {window!r}")
    a = _array(lat_acc, "lateral_jerk")
    if a.size < window + 1:
        return np.zeros(0)
    smooth = np.convolve(a, np.full(window, 1.0 / window), mode="valid")
    return np.gradient(smooth, dt)


def wd_weighting(f_hz: Any) -> np.ndarray:
    """The complex ISO 2631-1 W_d transfer function H(j2πf) = H_h · H_l · H_t (Annex A):
    band-limiting high-pass 1/(1 + √2 ω₁/p + (ω₁/p)²) with f₁ = 0.4 Hz, low-pass
    1/(1 + √2 p/ω₂ + (p/ω₂)²) with f₂ = 100 Hz, a-v transition (1 + p/ω₃)/(1 + p/(Q₄ω₄) + (p/ω₄)²)
    with f₃ = f₄ = 2 Hz, Q₄ = 0.63; no upward step; gain 1. |H| at 1 Hz is 1.011, as Table 3 lists."""
    f = np.asarray(f_hz, dtype=np.float64)
    p = 2j * np.pi * f
    w1, w2, w3, w4 = (2 * np.pi * x for x in (_WD_F1, _WD_F2, _WD_F3, _WD_F4))
    with np.errstate(divide="ignore", invalid="ignore"):
        hh = p * p / (p * p + math.sqrt(2) * w1 * p + w1 * w1)  # = 1/(1 + √2 ω₁/p + (ω₁/p)²), 0 at f = 0
    hl = 1.0 / (1.0 + math.sqrt(2) * p / w2 + (p / w2) ** 2)
    ht = (1.0 + p / w3) / (1.0 + p / (_WD_Q4 * w4) + (p / w4) ** 2)
    return hh * hl * ht


def wd_weighted(acc: Any, control_dt_s: float) -> np.ndarray:
    """``acc`` [any unit] weighted with W_d, applied in the frequency domain: FFT of the record
    followed by a taper to 0 and zeros (``WD_TAPER_S``, ``WD_PAD_S``), times H(j2πf) at each bin up
    to the Nyquist frequency (1/(2 dt), 25 Hz at 50 Hz), inverse FFT, first ``len(acc)`` samples.
    This is the analog filter (causal, with the standard's phase) acting on the sampled record,
    as if the car had no lateral acceleration before it; no bilinear transform, so no frequency
    warping (2 % at 4 Hz, 9 % at 8 Hz at this rate) and no pre-warping problem with f₂ = 100 Hz
    above Nyquist: its in-band effect (|H_l| >= 0.998 below 25 Hz) is kept, and what lies above
    Nyquist is not in a 50 Hz record to weight."""
    dt = _dt(control_dt_s)
    a = _array(acc, "wd_weighted")
    n = a.size
    k = np.arange(1, int(math.ceil(WD_TAPER_S / dt)) + 1)
    taper = a[-1] * 0.5 * (1.0 + np.cos(np.pi * k / k.size))
    padded = np.concatenate([a, taper, np.zeros(int(math.ceil(WD_PAD_S / dt)))])
    spec = np.fft.rfft(padded)
    spec *= wd_weighting(np.fft.rfftfreq(padded.size, dt))
    return np.fft.irfft(spec, n=padded.size)[:n]


def wd_weighted_rms(lat_acc_g: Any, control_dt_s: float) -> float:
    """The weighted r.m.s. acceleration a_w = (1/T ∫ a_w(t)² dt)^½ [m/s²] of ISO 2631-1
    (clause 6.1, eq. 1) with W_d, of a lateral acceleration given in g; NaN if any sample is NaN."""
    a = _array(lat_acc_g, "wd_weighted_rms")
    if not np.all(np.isfinite(a)):
        return float("nan")
    return rms(wd_weighted(a * GRAVITY, control_dt_s))


def iso2631_band(a_w_m_s2: float | None) -> str | None:
    """The ISO 2631-1 Annex C comfort reaction of a weighted r.m.s. acceleration [m/s²]. The
    standard's ranges overlap (0.315–0.63, 0.5–1.0, 0.8–1.6, 1.25–2.5, > 2); the rule here is the
    band whose lower limit is the greatest one at or below the value, so a band ends where the
    next begins: < 0.315 not uncomfortable, [0.315, 0.5) a little, [0.5, 0.8) fairly, [0.8, 1.25)
    uncomfortable, [1.25, 2.0) very, >= 2.0 extremely uncomfortable. None for None or NaN."""
    if a_w_m_s2 is None or not math.isfinite(a_w_m_s2):
        return None
    if a_w_m_s2 < 0:
        raise ValueError(f"iso2631_band: a weighted r.m.s. acceleration is >= 0, got {a_w_m_s2!r}")
    return [name for lower, name in ISO2631_BANDS if a_w_m_s2 >= lower][-1]


def steering_angle_deg(steer: Any, control_dt_s: float, vehicle: VehicleParams | None = None) -> np.ndarray:
    """The road-wheel steering angle at the end of each control step [deg], from the applied
    steering commands in [-1, 1]: the simulator's target is command × steer lock (21°), reached
    at the rate limit (360°/s, TORCS steer.cpp) from the previous angle, starting from 0 at the
    reset. Within a control step the target is constant, so the 2 ms substeps' limit adds up to
    rate × dt per step: δ_k = δ_{k-1} + clip(u_k·lock − δ_{k-1}, ±rate·dt). Below 0.34 of the lock
    per step (every policy here; the ±0.2 baseline noise can exceed it) δ_k = u_k·lock."""
    dt = _dt(control_dt_s)
    v = vehicle or VehicleParams()
    u = np.clip(_array(steer, "steering_angle_deg"), -1.0, 1.0)
    target = u * v.steer_lock_deg
    step = v.max_steer_speed_deg_s * dt
    out = np.empty_like(target)
    prev = 0.0
    for k, want in enumerate(target):  # a rate limit is a recursion; T is about 1,400 steps
        prev = prev + min(max(want - prev, -step), step)
        out[k] = prev
    return out


def steering_rate_deg_s(steer: Any, control_dt_s: float, vehicle: VehicleParams | None = None) -> np.ndarray:
    """The road-wheel steering rate of each control step [deg/s]: (δ_k − δ_{k-1})/dt with δ_{-1} = 0
    (the car starts with the wheels straight), δ from ``steering_angle_deg``."""
    delta = steering_angle_deg(steer, control_dt_s, vehicle)
    return np.diff(delta, prepend=0.0) / _dt(control_dt_s)


def measures_from_arrays(lat_acc_g: Any, lat_acc_proxy_g: Any, steer: Any, control_dt_s: float | None,
                         threshold_g: float) -> dict[str, Any]:
    """Every measure of ``MEASURE_KEYS`` from a run's arrays (one value per control step: physical
    and proxy a_y [g], applied steering command in [-1, 1]); ``control_dt_s`` None leaves the
    time-based measures (jerk, W_d, steering rate) None."""
    if not (threshold_g > 0 and math.isfinite(threshold_g)):
        raise ValueError(f"comfort measures: threshold_g must be a positive number, got {threshold_g!r}")
    lat = _array(lat_acc_g, "lat_acc_g")
    proxy = _array(lat_acc_proxy_g, "lat_acc_proxy_g")
    u = _array(steer, "steer")
    if not (lat.size == proxy.size == u.size):
        raise ValueError(f"comfort measures: lat_acc_g, lat_acc_proxy_g and steer need one value per step, "
                         f"got {lat.size}, {proxy.size} and {u.size}")
    out: dict[str, Any] = {
        "max_lat_acc_g": _finite(max_abs(lat)), "rms_lat_acc_g": _finite(rms(lat)),
        "max_lat_acc_proxy_g": _finite(max_abs(proxy)), "rms_lat_acc_proxy_g": _finite(rms(proxy)),
        "rms_lat_jerk_g_s": None, "max_lat_jerk_g_s": None, "iso2631_wd_rms_m_s2": None,
        "time_above_0p1g_frac": _finite(share_at_or_above(lat, 0.1)),
        "time_above_threshold_frac": _finite(share_at_or_above(lat, threshold_g)),
        "rms_steer_rate_deg_s": None, "max_steer_rate_deg_s": None,
    }
    if control_dt_s is not None:
        if np.all(np.isfinite(lat)):
            jerk = lateral_jerk(lat, control_dt_s)
            if jerk.size:
                out["rms_lat_jerk_g_s"], out["max_lat_jerk_g_s"] = _finite(rms(jerk)), _finite(max_abs(jerk))
            out["iso2631_wd_rms_m_s2"] = _finite(wd_weighted_rms(lat, control_dt_s))
        if np.all(np.isfinite(u)):
            rate = steering_rate_deg_s(u, control_dt_s)
            out["rms_steer_rate_deg_s"], out["max_steer_rate_deg_s"] = _finite(rms(rate)), _finite(max_abs(rate))
    out["iso2631_band"] = iso2631_band(out["iso2631_wd_rms_m_s2"])
    return out


def comfort_measures(traj: Trajectory, threshold_g: float) -> dict[str, Any]:
    """Every comfort measure of ``traj`` (``MEASURE_KEYS``) from its physical and proxy a_y, its
    applied steering (``traj.actions``) and its control step (``traj.meta["control_dt_s"]``;
    without it the time-based measures are None)."""
    dt = traj.meta.get("control_dt_s")
    return measures_from_arrays(traj.lat_acc_g, traj.lat_acc_proxy_g, np.asarray(traj.actions)[:, 0],
                                None if dt is None else float(dt), threshold_g)


def _basic_summary(values: list[float]) -> dict[str, Any]:
    x = np.asarray(values, dtype=np.float64)
    return {"n": int(x.size), "median": float(np.median(x)), "min": float(x.min()), "max": float(x.max()),
            "mean": float(x.mean())}


def summarize_measures(measures: list[dict[str, Any]], summarize: Any = None) -> dict[str, Any]:
    """Per numeric measure over several runs' ``comfort_measures`` dicts: ``summarize(values)``
    (default: n, median, min, max, mean); a measure missing or None in any run is left out.
    ``iso2631_band_of_median``: the comfort band of the median W_d RMS; ``iso2631_bands``: how
    many runs fell in each band. Empty for no runs."""
    if not measures:
        return {}
    fn = summarize or _basic_summary
    out: dict[str, Any] = {}
    for key in NUMERIC_MEASURE_KEYS:
        values = [m.get(key) for m in measures]
        if all(v is not None for v in values):
            out[key] = fn([float(v) for v in values])
    wd = out.get("iso2631_wd_rms_m_s2")
    if wd is not None:
        out["iso2631_band_of_median"] = iso2631_band(wd["median"])
        bands = [m.get("iso2631_band") for m in measures]
        out["iso2631_bands"] = {name: bands.count(name) for _, name in ISO2631_BANDS if name in bands}
    return out
