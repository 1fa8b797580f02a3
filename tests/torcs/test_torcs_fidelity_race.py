"""The built-in simulator's TORCS set-up against a real TORCS 1.3.7 race (marker ``torcs``, the CI
TORCS step): the z sensor and the control clock as TORCS reports them, and one held-out program
of the fidelity benchmark within the targets (lateral position 0.25 m RMS, physical a_y 0.02 g
RMS), so that a change to the simulator that loses TORCS's line fails CI."""

from __future__ import annotations

import dataclasses
import json
import subprocess

import numpy as np
import pytest

from comfort_irl.cli import main
from comfort_irl.experiments import torcs_fidelity as tf
from comfort_irl.rollout.envs import make_env
from comfort_irl.sim import EnvConfig
from comfort_irl.sim.observation import IDX_Z
from comfort_irl.torcs.race import TorcsServer
from comfort_irl.torcs.trackxml import export_track

pytestmark = pytest.mark.torcs

PORT = 3640
HELD_OUT = "sine_1Hz"


def test_z_and_the_clock_are_torcs_s(torcs_install, tmp_path):
    prog = next(p for p in tf.PROGRAMS if p.name == HELD_OUT)
    assert prog.split == "heldout"
    cfg = EnvConfig(track=tf.SYNTHETIC_TRACK, dynamics="torcs")
    export_track(cfg.track, torcs_install.data)
    with TorcsServer(torcs_install, tmp_path / "race", cfg.track, port=PORT, reply_timeout_ms=5000.0, connect_timeout_s=60.0):
        tt = tf.drive_program(make_env(dataclasses.replace(cfg, simulator=f"scr://127.0.0.1:{PORT}", dynamics="nominal")), prog)
    tb = tf.drive_program(make_env(cfg), prog)
    # z at the handover: TORCS's 0.342 m, which the nominal set-up reports 0.092 m low
    assert tb["sensors"][0, IDX_Z] == pytest.approx(tt["sensors"][0, IDX_Z], abs=1e-3)  # tol: SCR sends 4 decimals
    # every control period of the episode, 0.020 or 0.022 s, as TORCS's race engine ran them
    n = min(len(tb["time_s"]), len(tt["time_s"])) - 1
    pb = np.round(np.diff(tb["time_s"][:n + 1]) / 0.002).astype(int)
    pt = np.round(np.diff(tt["time_s"][:n + 1]) / 0.002).astype(int)
    assert n > 1200 and np.array_equal(pb, pt) and set(pt) == {10, 11}


def test_a_held_out_program_is_within_the_targets(torcs_install, tmp_path, capsys):
    out = tmp_path / "fid"
    assert main(["torcs", "fidelity", "--out", str(out), "--dir", str(torcs_install.root), "--programs", HELD_OUT,
                 "--dynamics", "torcs", "--port", str(PORT + 1)]) == 0
    res = json.loads((out / "fidelity.json").read_text())
    (row,) = res["programs"]
    assert row["program"] == HELD_OUT and row["split"] == "heldout" and res["dynamics"] == "torcs"
    assert row["common_s"] > 25.0  # the whole 600 m
    assert row["rms"]["lateral_m"] <= 0.25 and row["rms"]["lat_acc_g"] <= 0.02, row["rms"]  # issue 32's targets
    assert abs(row["builtin"]["steps"] - row["torcs"]["steps"]) <= 2
    assert (out / "fidelity.png").stat().st_size > 0
    left = subprocess.run(["pgrep", "-f", str(out)], capture_output=True, text=True).stdout
    assert left == ""
