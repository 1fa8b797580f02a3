"""Known answers of the comfort measures (rollout/measures.py): hand-computed values, the
standard's tabulated W_d weights, ramps, steps and sines."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from comfort_irl.rollout import Trajectory
from comfort_irl.rollout.comfort import comfort_test
from comfort_irl.rollout.measures import (
    ISO2631_BANDS, JERK_WINDOW, MEASURE_KEYS, comfort_measures, iso2631_band, lateral_jerk, max_abs,
    measures_from_arrays, rms, share_at_or_above, steering_angle_deg, steering_rate_deg_s, wd_weighted,
    wd_weighted_rms, wd_weighting,
)
from comfort_irl.sim.observation import OBS_DIM
from comfort_irl.sim.vehicle import GRAVITY

sys.path.insert(0, str(Path(__file__).parents[1]))
from float_bounds import LIBM_ULPS, U32, U64, gamma  # noqa: E402

DT = 0.02  # the 50 Hz control step

# ISO 2631-1:1997 Table 3, W_d factors (x 1000 in the table) at nominal one-third-octave frequencies
WD_TABLE = {0.5: 0.853, 1.0: 1.011, 2.0: 0.890, 4.0: 0.512, 8.0: 0.253}


def _traj(lat, steer, proxy=None, dt=DT, success=True):
    lat = np.asarray(lat, dtype=np.float64)
    T = lat.size
    return Trajectory(
        observations=np.zeros((T + 1, OBS_DIM), np.float32),
        actions_policy=np.asarray(steer, np.float32).reshape(T, 1),
        actions=np.asarray(steer, np.float32).reshape(T, 1),
        rewards=np.zeros(T, np.float32), terminated=np.zeros(T, bool), truncated=np.zeros(T, bool),
        dist_raced=np.linspace(1.0, 600.0, T), lat_acc_g=lat,
        lat_acc_proxy_g=np.zeros(T) if proxy is None else np.asarray(proxy, np.float64),
        success=success, meta={"control_dt_s": dt} if dt else {},
    )


def test_rms_and_max_of_a_sine():
    t = np.arange(5000) * DT  # 100 s, whole periods of 0.5 Hz
    a = 0.2 * np.sin(2 * np.pi * 0.5 * t)
    # 100 samples a period, 50 periods: the mean of the sampled sin² is 1/2 exactly, the peak is
    # sample 25; so only float64 rounding is left.
    # tol: sin's argument (<= 314 rad, 3 roundings) is within 314·gamma(3) absolute, the sine
    # within that plus LIBM_ULPS ulps (e_sin), each square within 2·0.2·0.2·e_sin of 0.04 sin²,
    # relative to the mean square 0.02; the 5000 squares' sum (4999), the mean, the squares and the
    # ×0.2 (twice, squared) gamma(5003) of it; the sqrt halves the lot
    e_sin = 314 * gamma(3, U64) + 2 * LIBM_ULPS * U64
    assert rms(a) == pytest.approx(0.2 / math.sqrt(2), rel=0.5 * (0.08 * e_sin / 0.02 + gamma(5003, U64)))  # tol: above
    # tol: the peak sin(fl(π/2)) within LIBM_ULPS ulps of 1, times 0.2 one rounding more
    assert max_abs(a) == pytest.approx(0.2, rel=gamma(2 * LIBM_ULPS + 1, U64))
    assert rms([3.0, -4.0]) == pytest.approx(math.sqrt(12.5))


def test_time_above_shares_on_a_hand_built_signal():
    a = np.array([0.0, 0.05, -0.1, 0.12, -0.3, 0.31, 0.2, -0.09, 0.0, 0.5])
    assert share_at_or_above(a, 0.1) == pytest.approx(6 / 10)  # -0.1 counts: >= as the comfort test
    assert share_at_or_above(a, 0.3) == pytest.approx(3 / 10)
    assert share_at_or_above(a, 1.0) == 0.0
    assert math.isnan(share_at_or_above([0.1, np.nan], 0.1))


@pytest.mark.parametrize("f_hz,weight", sorted(WD_TABLE.items()))
def test_wd_weight_of_a_pure_sine_matches_the_standards_table(f_hz, weight):
    # |H(j2πf)| of Annex A's formulas against Table 3, rounded to the table's 3 digits
    # tol: the table prints 3 decimals: half a unit in the last place
    assert abs(wd_weighting(f_hz)) == pytest.approx(weight, abs=0.0005)
    # the weighted RMS of a 600 s sine is weight × amplitude/√2. tol: 0.3 %: the table's
    # rounding (at most 0.2 %, at 8 Hz: 0.0005/0.253) plus the filter's start transient (0.06 % at 0.5 Hz)
    t = np.arange(30000) * DT
    amp_g = 0.1
    a_w = wd_weighted_rms(amp_g * np.sin(2 * np.pi * f_hz * t), DT)
    assert a_w == pytest.approx(weight * amp_g * GRAVITY / math.sqrt(2), rel=0.003)  # tol: above


def test_wd_reference_value_and_band_limits():
    # ISO 8041's reference point of W_d: 100 rad/s (15.915 Hz) -> 0.1261
    # tol: ISO 8041 prints 4 decimals: half a unit in the last place
    assert abs(wd_weighting(100 / (2 * np.pi))) == pytest.approx(0.1261, abs=0.00005)
    assert abs(wd_weighting(0.0)) == 0.0  # the band-limiting high-pass removes a constant
    # the 100 Hz low-pass sits above the 25 Hz Nyquist frequency; in band it costs < 0.2 %
    hl = lambda f: abs(1 / (1 + math.sqrt(2) * 1j * f / 100 - (f / 100) ** 2))  # noqa: E731
    assert hl(25.0) > 0.998


def test_wd_weighting_of_a_step_is_its_high_pass_transient():
    # a step of 1 m/s² at t = 0 held for T: W_d's response decays (the high-pass rejects the constant),
    # so T·a_w² tends to ∫ y² dt = (1/π) ∫_0^∞ |H(jω)|² / ω² dω (Parseval, step spectrum 1/jω)
    T = 200.0
    n = int(T / DT)
    y = wd_weighted(np.ones(n), DT)
    assert abs(y[-1]) < 1e-4  # the constant is gone (left: the sampled filter's 1/k ringing, about 6e-6)
    w = np.geomspace(1e-4, 1e4, 400001)
    energy = np.trapezoid(np.abs(wd_weighting(w / (2 * np.pi))) ** 2 / w**2, w) / np.pi
    # tol: discretisation, not rounding: the 50 Hz record lacks the energy above 25 Hz and its
    # step spectrum is dt/(1 − e^{−jω dt}), not 1/jω, near Nyquist; the quadrature uses 400001
    # log-spaced points. 0.17 % on this machine; 1 % allows for the estimate's crudeness
    assert float(np.sum(y**2) * DT) == pytest.approx(energy, rel=0.01)


def test_jerk_of_a_ramp_is_its_slope():
    slope = 0.25  # g/s
    a = slope * np.arange(200) * DT
    j = lateral_jerk(a, DT)
    assert j.size == 200 - JERK_WINDOW + 1
    # the moving average and the differences of a sampled line are its slope exactly (with the
    # float DT on both sides).
    # tol: float64: each sample slope·k·DT within gamma(2) of <= 1, the 5-point average gamma(9)
    # of its <= 1, a difference of two over (2)DT, one rounding more
    np.testing.assert_allclose(j, slope, rtol=2 * gamma(11, U64) * 1.0 / (DT * slope) + gamma(2, U64), atol=0)


def test_jerk_of_a_step_is_a_triangle_of_height_h_over_window_time():
    h = 0.2
    a = np.where(np.arange(100) >= 50, h, 0.0)
    j = lateral_jerk(a, DT)
    assert float(np.max(j)) == pytest.approx(h / (JERK_WINDOW * DT))  # 2 g/s
    assert float(np.sum(j) * DT) == pytest.approx(h)  # the jerk integrates to the step
    assert lateral_jerk(a[: JERK_WINDOW], DT).size == 0  # too short for one difference


def test_steering_rate_of_a_ramp_and_the_rate_limit():
    # command ramp 0 -> 0.1 over 1 s: the road wheel turns 0.1 × 21° = 2.1° per second
    u = np.linspace(0.0, 0.1, 51)[1:]
    rate = steering_rate_deg_s(u, DT)
    # tol: float64: δ_k = 21·u_k within gamma(4) |δ_k| <= gamma(4)·2.1 (linspace's step and
    # product, ×21, the rate limiter's prev + (want − prev): its two roundings do not accumulate);
    # a rate is a difference of two over DT, one rounding more, relative to 2.1
    np.testing.assert_allclose(rate, 2.1, rtol=2 * gamma(4, U64) / DT + gamma(1, U64), atol=0)
    np.testing.assert_allclose(steering_angle_deg(u, DT)[-1], 2.1, rtol=gamma(4, U64), atol=0)  # tol: as above
    # a full-lock step is rate-limited at 360°/s: 7.2° per step until 21° is reached
    delta = steering_angle_deg(np.ones(5), DT)
    np.testing.assert_allclose(delta, [7.2, 14.4, 21.0, 21.0, 21.0])
    np.testing.assert_allclose(steering_rate_deg_s(np.ones(5), DT), [360.0, 360.0, 330.0, 0.0, 0.0])


@pytest.mark.parametrize("a_w,band", [(0.0, "not uncomfortable"), (0.3149, "not uncomfortable"),
                                      (0.315, "a little uncomfortable"), (0.55, "fairly uncomfortable"),
                                      (0.9, "uncomfortable"), (1.3, "very uncomfortable"),
                                      (2.0, "extremely uncomfortable"), (7.0, "extremely uncomfortable")])
def test_iso2631_band_by_the_greatest_lower_limit(a_w, band):
    assert iso2631_band(a_w) == band


def test_iso2631_band_of_nothing_and_bad_values():
    assert iso2631_band(None) is None and iso2631_band(float("nan")) is None
    assert [b for _, b in ISO2631_BANDS][0] == "not uncomfortable"
    with pytest.raises(ValueError, match=">= 0"):
        iso2631_band(-0.1)


def test_comfort_measures_of_a_hand_built_run():
    # 10 s: 0.15 g held from step 100 on (a step), steering ramp 0 -> 0.05 over the run
    n = 500
    lat = np.where(np.arange(n) >= 100, 0.15, 0.0)
    u = np.linspace(0.0, 0.05, n + 1)[1:]
    m = comfort_measures(_traj(lat, u, proxy=0.5 * lat), threshold_g=0.3)
    assert set(m) == set(MEASURE_KEYS)
    assert m["max_lat_acc_g"] == pytest.approx(0.15)
    assert m["rms_lat_acc_g"] == pytest.approx(0.15 * math.sqrt(400 / 500))
    assert m["max_lat_acc_proxy_g"] == pytest.approx(0.075)
    assert m["rms_lat_acc_proxy_g"] == pytest.approx(0.075 * math.sqrt(400 / 500))
    assert m["time_above_0p1g_frac"] == pytest.approx(0.8)
    assert m["time_above_threshold_frac"] == 0.0
    assert m["max_lat_jerk_g_s"] == pytest.approx(0.15 / (JERK_WINDOW * DT))
    # tol: float32 actions: each u_k <= 0.05 within U32·0.05, so a step's difference (0.05/500)
    # within 2·U32·0.05, 1000 U32 = 6e-5 of itself; the float64 rest (~1e-13) fits in gamma(1000)'s
    # excess over 1000 U32 (3.6e-9)
    assert m["rms_steer_rate_deg_s"] == pytest.approx(0.05 * 21.0 / 10.0, rel=gamma(1000))
    assert m["max_steer_rate_deg_s"] == pytest.approx(0.05 * 21.0 / 10.0, rel=gamma(1000))  # tol: as above
    assert m["iso2631_wd_rms_m_s2"] == pytest.approx(wd_weighted_rms(lat, DT))
    assert m["iso2631_band"] == iso2631_band(m["iso2631_wd_rms_m_s2"])
    import json

    assert json.loads(json.dumps(m)) == m  # JSON-ready


def test_comfort_measures_without_a_control_step_or_a_y():
    lat = np.full(20, 0.2)
    m = comfort_measures(_traj(lat, np.zeros(20), dt=None), threshold_g=0.3)
    assert m["max_lat_acc_g"] == pytest.approx(0.2)
    assert m["iso2631_wd_rms_m_s2"] is None and m["max_lat_jerk_g_s"] is None and m["max_steer_rate_deg_s"] is None
    assert m["iso2631_band"] is None
    m = measures_from_arrays(np.full(20, np.nan), np.full(20, np.nan), np.zeros(20), DT, 0.3)
    assert m["max_lat_acc_g"] is None and m["iso2631_wd_rms_m_s2"] is None
    assert m["max_steer_rate_deg_s"] == 0.0  # the steering is still known
    with pytest.raises(ValueError, match="one value per step"):
        measures_from_arrays(np.zeros(3), np.zeros(2), np.zeros(3), DT, 0.3)
    with pytest.raises(ValueError, match="threshold_g"):
        measures_from_arrays(np.zeros(3), np.zeros(3), np.zeros(3), DT, 0.0)
    with pytest.raises(ValueError, match="control_dt_s"):
        lateral_jerk(np.zeros(10), 0.0)


def test_comfort_test_carries_the_measures():
    lat = np.where(np.arange(300) >= 100, 0.32, 0.0)
    r = comfort_test(_traj(lat, np.zeros(300)), threshold_g=0.3)
    assert not r.passed
    assert r.measures["time_above_threshold_frac"] == pytest.approx(200 / 300)
    assert r.measures["max_lat_acc_g"] == r.max_abs_lat_acc_g
    assert r.to_dict()["measures"] == r.measures


def test_summarize_measures_over_runs():
    from comfort_irl.rollout.measures import summarize_measures

    runs = [{"max_lat_acc_g": v, "rms_lat_acc_g": None if i == 1 else v / 2, "iso2631_wd_rms_m_s2": w,
             "iso2631_band": iso2631_band(w)} for i, (v, w) in enumerate([(0.1, 0.2), (0.3, 0.6), (0.2, 0.4)])]
    s = summarize_measures(runs)
    assert s["max_lat_acc_g"] == {"n": 3, "median": 0.2, "min": 0.1, "max": 0.3, "mean": pytest.approx(0.2)}
    assert "rms_lat_acc_g" not in s  # one run has none
    assert s["iso2631_band_of_median"] == "a little uncomfortable"  # median 0.4 m/s²
    assert s["iso2631_bands"] == {"not uncomfortable": 1, "a little uncomfortable": 1, "fairly uncomfortable": 1}
    assert summarize_measures([]) == {}
    assert summarize_measures(runs, summarize=lambda v: {"median": max(v)})["max_lat_acc_g"] == {"median": 0.3}
