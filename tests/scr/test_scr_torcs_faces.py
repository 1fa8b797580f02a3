"""SCRClientEnv against a server whose car reports as TORCS 1.3.7 with our robot does
(tests/scr/torcslike.py): the start behind the line, distFromStart of a loop, the 0.020/0.022 s
control period, no shutdown at the course end, race restarts, -1 range finders off the road,
and the physical a_y estimated from the configured (= exported) track's geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from torcslike import TorcsLikeCar

from comfort_irl.scr.client_env import SCRClientEnv
from comfort_irl.scr.server import SCRServer, ServerConfig
from comfort_irl.sim import EnvConfig, lane_keeping_steer
from comfort_irl.sim.track import load_track
from comfort_irl.sim.vehicle import GRAVITY


def torcs_like_server(track: str, loop_m: float, cars: list):
    def factory(angles):
        car = TorcsLikeCar(angles, track, loop_m=loop_m)
        cars.append(car)
        return car

    return SCRServer(ServerConfig(port=0, num_cars=1, reply_timeout_s=5.0, client_timeout_s=60.0), sim_factory=factory).start()


def drive(env, steer=None, limit=4000):
    obs, info = env.reset()
    infos, observations = [info], [obs]
    for _ in range(limit):
        a = lane_keeping_steer(obs) if steer is None else steer
        obs, r, te, tr, info = env.step(np.array([a], np.float32).reshape(1))
        infos.append(info), observations.append(obs)
        if te or tr:
            return infos, observations, r, te, tr
    raise AssertionError("episode did not end")


def test_course_end_from_distRaced_with_the_start_behind_the_line():
    cars: list = []
    srv = torcs_like_server("zcourse", 3304.97, cars)
    env = SCRClientEnv("127.0.0.1", srv.ports[0], EnvConfig(track="zcourse"))
    try:
        infos, _, r, te, tr = drive(env)
        d = np.array([i["distRaced"] for i in infos])
        assert d[0] == -1.0  # the reset's state: on the grid, s = −grid_m = −1 m, printed "-1"
        # distFromStart was ~3304 m there: the old rule (distFromStart >= 600) ended at step 1
        assert te and not tr and infos[-1]["success"] and r > 0
        assert d[-1] >= 600.0 > d[-2]
        # 601 m at 80 km/h in steps of 0.021 s on average: 1298 steps
        assert abs(len(d) - 1 - 601.0 / (80 / 3.6) / 0.021) < 15
    finally:
        env.close()
        srv.close()


def test_control_period_jitter_and_physical_ay_on_the_arc():
    """On the arc (R = 200 m) at 80 km/h: the env's a_y estimate, taken over the server's own
    clock (0.020 / 0.022 s), matches the car's physical a_y; over a nominal 0.02 s it would be
    5 % high in the arc (0.013 g)."""
    cars: list = []
    track = load_track("arc")
    srv = torcs_like_server("arc", 1956.64, cars)
    env = SCRClientEnv("127.0.0.1", srv.ports[0], EnvConfig(track="arc"))
    try:
        infos, obs, _, te, _ = drive(env)
        assert te and infos[-1]["success"]
        t = np.array([i["time"] for i in infos])
        steps = np.round(np.diff(t), 4)
        assert set(steps.tolist()) == {0.02, 0.022}
        assert np.all(steps[1:] != steps[:-1])  # in turn
        est = np.array([i["lat_acc_g"] for i in infos[1:]])
        d = np.array([i["distRaced"] for i in infos[1:]])
        truth = np.array([a for _, a in cars[-1].history])
        assert len(truth) == len(est)
        mid = (d > 100.0) & (d < track.length_m - 150.0)  # well inside the arc
        assert mid.sum() > 500
        assert np.median(np.abs(est[mid] - truth[mid])) < 0.003
        v = np.array([o[3] for o in obs[1:]]) / 3.6
        # tol: physics: the path radius is R − d for the lane keeper's offset d, and the estimate
        # differences the track heading over the server's clock; medians within 2 %
        assert np.median(est[mid]) == pytest.approx(np.median(v[mid] ** 2 / 200.0 / GRAVITY), rel=0.02)
    finally:
        env.close()
        srv.close()


def test_off_track_sensors_and_race_restart():
    """No steering on the Z course runs off the left edge: failure, range finders -1; the next
    reset restarts the race on the grid behind the line."""
    cars: list = []
    srv = torcs_like_server("zcourse", 3304.97, cars)
    env = SCRClientEnv("127.0.0.1", srv.ports[0], EnvConfig(track="zcourse"))
    try:
        infos, obs, r, te, tr = drive(env, steer=0.0)
        assert te and not tr and not infos[-1]["success"] and r == -10.0
        assert obs[-1][25] > 1.0 and np.all(obs[-1][6:25] == -1.0)
        assert math.isfinite(infos[-1]["lat_acc_g"])
        obs2, info2 = env.reset()
        assert info2["distRaced"] == -1.0 and abs(obs2[25]) < 1e-3  # back on the grid: "-1" exactly
    finally:
        env.close()
        srv.close()


def test_ddpg_evaluations_use_the_car_after_the_training_cars():
    """A client on a training car's port would take that car over: on scr:// the trainer's
    evaluations drive the car on PORT + num_envs (serve num_envs + 1 cars)."""
    from comfort_irl.agents.ddpg import evaluation_env_config

    cfg = EnvConfig(simulator="scr://127.0.0.1:3001")
    assert evaluation_env_config(cfg, 4).simulator == "scr://127.0.0.1:3005"
    assert evaluation_env_config(EnvConfig(), 4) == EnvConfig()
