"""The built-in simulator's TORCS set-up (EnvConfig.dynamics = "torcs"): the clock rule in the
kernel against the same rule in Python, a car that sits out a substep unchanged by it (a batch
of cars at other clock phases equals each car alone), the fitted file loaded and used, and the
nominal set-up untouched by all of it."""

from __future__ import annotations

import numpy as np
import pytest

from comfort_irl.config import ConfigError, to_dict
from comfort_irl.sim import EnvConfig
from comfort_irl.sim.env import build_simulator, make_env
from comfort_irl.sim.observation import IDX_Z
from comfort_irl.sim.kernel import Simulator, torcs_clock_at_call, torcs_control_periods
from comfort_irl.sim.torcs_fit import FIT_FILE, load_torcs_fit
from comfort_irl.sim.vehicle import VehicleParams


def test_the_clock_rule_by_hand():
    # 0.002 added ten times in doubles is 0.020000000000000004 >= 0.02: the first period is 10 steps
    t = 0.0
    for _ in range(10):
        t += 0.002
    assert t - 0.0 >= 0.02 and torcs_control_periods(0, 1) == [10]
    assert torcs_clock_at_call(1) == t
    periods = torcs_control_periods(414, 1300)
    assert set(periods) == {10, 11} and 0.0210 < np.mean(periods) * 0.002 < 0.0212  # TORCS's 0.020/0.022 s


def test_the_kernel_steps_by_the_same_clock():
    sim = Simulator("straight", num_cars=1, clock="torcs", clock_start_calls=414)
    sim.reset(speed_kmh=80.0)
    times = [float(sim.time_s[0])]
    for _ in range(400):
        sim.step(0.0, 0.3, 0.0, sim.gear.copy())
        times.append(float(sim.time_s[0]))
    got = np.round(np.diff(times) / 0.002).astype(int).tolist()
    assert got == torcs_control_periods(414, 400) and 11 in got


def test_a_batch_reset_together_steps_as_each_car_alone():
    """One clock for the batch: cars reset together step exactly as each car alone would; a car
    reset alone goes on with the batch's clock (its periods are the rule's, from another call)."""
    n, steps = 5, 300
    steer = np.linspace(-0.3, 0.3, n)
    batch = Simulator("zcourse", num_cars=n, clock="torcs", clock_start_calls=414)
    batch.reset(speed_kmh=80.0)
    alone = [Simulator("zcourse", num_cars=1, clock="torcs", clock_start_calls=414) for _ in range(n)]
    for s in alone:
        s.reset(speed_kmh=80.0)
    for _ in range(steps):
        batch.step(steer, 0.3, 0.0, batch.gear.copy())
        for i, s in enumerate(alone):
            s.step(steer[i], 0.3, 0.0, s.gear.copy())
    for i, s in enumerate(alone):
        assert np.array_equal(batch.state[:, i], s.state[:, 0]), i
    batch.reset([0], speed_kmh=80.0)
    t0 = [float(batch.time_s[0])]
    for _ in range(50):
        batch.step(0.0, 0.3, 0.0, batch.gear.copy())
        t0.append(float(batch.time_s[0]))
    assert np.round(np.diff(t0) / 0.002).astype(int).tolist() == torcs_control_periods(414 + steps, 50)


def test_the_fitted_file_loads_and_is_what_the_torcs_set_up_uses():
    fit = load_torcs_fit()
    assert fit.handover_calls > 0 and 70.0 < fit.handover_speed_kmh < 90.0
    sim = build_simulator(EnvConfig(dynamics="torcs"))
    assert sim.clock == "torcs" and sim.params == fit.vehicle()
    assert sim.params.z_sensor_offset_m == dict(fit.vehicle_values)["z_sensor_offset_m"] != 0.0
    assert EnvConfig(dynamics="torcs").start_speed == fit.handover_speed_kmh
    env = make_env(EnvConfig(dynamics="torcs"))
    obs, _ = env.reset(seed=0)
    nominal, _ = make_env(EnvConfig()).reset(seed=0)
    # the z sensor carries the offset (less the heave state's change with the handover speed)
    assert obs[IDX_Z] == pytest.approx(nominal[IDX_Z] + sim.params.z_sensor_offset_m, abs=2e-4)  # tol: the heave at 79.7 vs 80 km/h


def test_the_nominal_set_up_is_untouched():
    sim = build_simulator(EnvConfig())
    assert sim.clock == "fixed" and sim.params == VehicleParams()
    # a field added after runs were made stays out of the configuration (and its hash) at its default
    assert "dynamics" not in to_dict(EnvConfig()) and to_dict(EnvConfig(dynamics="torcs"))["dynamics"] == "torcs"


def test_a_malformed_fit_file_names_its_key(tmp_path):
    p = tmp_path / "fit.toml"
    p.write_text(FIT_FILE.read_text().replace("handover_calls = ", "handover_calls = -"))
    with pytest.raises(ConfigError, match=r"fit.toml: \[clock\] handover_calls = -\d+, expected >= 0"):
        load_torcs_fit(p)
    p.write_text(FIT_FILE.read_text() + "\nwings = 2.0\n")
    with pytest.raises(ConfigError, match=r"\[vehicle\] wings: not a VehicleParams field"):
        load_torcs_fit(p)
