"""The robot in a real TORCS 1.3.7 on the project's exported courses (marker ``torcs``).

The round trip: a lap with the lane keeper through TORCS; at every 5th state the car's pose
on the TOML track is rebuilt from what TORCS sent (course coordinate s, trackPos, angle) and
the built-in simulator's range finders are cast from it. TORCS's 19 range finders (computed
by the robot from TORCS's own track data) must agree: that checks the exported centre line,
width and curvature against the TOML, and that the closing loop stays out of sight.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from comfort_irl.scr.client_env import SCRClientEnv
from comfort_irl.sim import EnvConfig, lane_keeping_steer
from comfort_irl.sim.kernel import Simulator
from comfort_irl.sim.track import load_track
from comfort_irl.sim.vehicle import VehicleParams
from comfort_irl.torcs.race import TorcsServer
from comfort_irl.torcs.trackxml import export_track

pytestmark = pytest.mark.torcs


def lap(env, limit=5000):
    obs, info = env.reset()
    out = [(obs, info)]
    for _ in range(limit):
        obs, r, te, tr, info = env.step(np.array([lane_keeping_steer(obs)], np.float32))
        out.append((obs, info))
        if te or tr:
            return out, te, tr
    raise AssertionError("no episode end")


@pytest.mark.parametrize("name", ["zcourse", "arc", "straight"])
def test_lap_round_trip(torcs_install, tmp_path, name):
    track = load_track(name)
    export_track(name, torcs_install.data)
    cfg = EnvConfig(track=name)
    port = 3400 + ["zcourse", "arc", "straight"].index(name) * 3
    srv = TorcsServer(torcs_install, tmp_path / "run", name, port=port, reply_timeout_ms=2000.0, connect_timeout_s=60.0)
    with srv:
        env = SCRClientEnv("127.0.0.1", port, cfg, connect_timeout_s=30.0)
        try:
            steps, te, tr = lap(env)
            again, te2, _ = lap(env)  # a second episode: the race restarted on (meta 1)
        finally:
            env.close()
    pid = srv.exit_codes  # the supervisor saw the first race end with status 0
    assert pid and pid[0] == 0 and srv.races >= 2
    assert te and not tr and steps[-1][1]["success"] and te2 and again[-1][1]["success"]
    d = np.array([i["distRaced"] for _, i in steps])
    assert 0.0 <= d[0] < 1.0 and d[-1] >= track.length_m > d[-2]  # rolling start at the line, end by distRaced
    speed0 = steps[0][0][3]
    assert abs(speed0 - 80.0) < 2.0
    # tol: timing, not rounding: TORCS's control period alternates 0.020/0.022 s from where the
    # race's clock starts, so two laps of one course may differ by a few steps
    assert len(again) == pytest.approx(len(steps), abs=3)
    t = np.array([i["time"] for _, i in steps])
    assert set(np.round(np.diff(t), 3).tolist()) <= {0.02, 0.022}

    obs = np.array([o for o, _ in steps], np.float64)
    sim = Simulator(track, VehicleParams(), 1, 0.02, 0.002, cfg.track_angles_deg)
    diffs = []
    for o, i in steps[::5]:
        s = float(i["distRaced"])
        sim.reset(None, s_m=s, offset_m=o[25] * track.half_width_m, yaw_rad=-o[0], speed_kmh=80.0)
        diffs.append(sim.observe()[0][6:25] - o[6:25])
    diffs = np.abs(np.array(diffs))
    assert np.median(diffs) < 0.02, np.median(diffs, axis=0)
    assert np.percentile(diffs, 99) < 0.5, np.percentile(diffs, 99, axis=0)
    # the width: the two side rays (-90 and +90 deg) span the road across the car's heading
    side = (obs[:, 6] + obs[:, 24]) * np.cos(obs[:, 0])
    assert np.median(np.abs(side - track.width_m)) < 0.02
    # the physical a_y estimate on the exported geometry: the course's floor v^2/R where it bends
    lat = np.array([i["lat_acc_g"] for _, i in steps[1:]])
    assert np.all(np.isfinite(lat))
    if name != "straight":
        rmin = min(sg.radius_m for sg in track.segments if sg.kind == "arc")
        # tol: physics: the peak |a_y| is the floor v²/R_min plus the lane keeper's overshoot at
        # the bends' entries (a curvature step) and the speed's wander; within 15 %
        assert np.max(np.abs(lat)) == pytest.approx((80 / 3.6) ** 2 / rmin / 9.80665, rel=0.15)


def test_off_track_and_no_process_left(torcs_install, tmp_path):
    """No steering on the Z course: off the left edge, range finders -1, a failed episode; after
    the server stops, its TORCS process is gone."""
    export_track("zcourse", torcs_install.data)
    srv = TorcsServer(torcs_install, tmp_path / "run", "zcourse", port=3420, reply_timeout_ms=2000.0, connect_timeout_s=60.0)
    with srv:
        env = SCRClientEnv("127.0.0.1", 3420, EnvConfig(track="zcourse"), connect_timeout_s=30.0)
        try:
            obs, _ = env.reset()
            for _ in range(3000):
                obs, r, te, tr, info = env.step(np.zeros(1, np.float32))
                if te or tr:
                    break
        finally:
            env.close()
        pid = srv._proc.pid
    assert te and not info["success"] and r == -10.0 and obs[25] > 1.0 and np.all(obs[6:25] == -1.0)
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    log = (tmp_path / "run" / "torcs.log").read_text()
    assert "comfort_scr 0: identified" in log
