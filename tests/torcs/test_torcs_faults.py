"""A torcs-bin race killed (SIGKILL) mid-stage under ``--simulator torcs`` (marker ``torcs``).

The quick profile's one expert attempt (as test_torcs_pipeline.py) twice: uninterrupted, and
with FAULTS training races killed while their client drives in them. Each killed race is
relaunched by its supervisor and its client identifies again (the interrupted episode ends
truncated, or, killed before the race's first state, the handshake is redone); the stage
completes, its attempt passes the same evaluation, and no process is left. The figures (faults,
reconnections, both runs' metrics and whether the trained weights are the same) are printed."""

from __future__ import annotations

import hashlib
import json
import logging
import os
import signal
import subprocess
import threading
import time

import pytest

from comfort_irl.cli import main

pytestmark = pytest.mark.torcs
FAULTS = 2
KILL_CARS = (1, 2)  # training cars (car 4 is the evaluations')


def _argv(run, port, install):
    return ["train-experts", "--profile", "quick", "--simulator", f"torcs:{port}", "--torcs-dir", str(install.root),
            "--set", "experts.k=1", "--set", "experts.max_attempts=1", "--set", "experts.first_seed=1",
            "--set", "experts.noisy_runs=0",  # the plumbing, not the acceptance: 4 training cars and one evaluation car
            "--no-progress", "--out", str(run)]


def _pids(pattern: str) -> list[int]:
    out = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


class RaceKiller(threading.Thread):
    """For each car of KILL_CARS in turn: once its client is identified in the running race (the
    race's part of torcs.log says so and it has not ended), 1 s later SIGKILL that race's torcs-bin."""

    def __init__(self, run) -> None:
        super().__init__(daemon=True)
        self.run_dir, self.kills, self.error = run, [], None
        self.stop = threading.Event()

    def _current_race(self, car: int) -> str:
        log = self.run_dir / "torcs" / f"car{car}" / "torcs.log"
        text = log.read_text() if log.exists() else ""
        return text.rsplit("=== race ", 1)[-1] if "=== race " in text else ""

    def run(self) -> None:
        try:
            for car in KILL_CARS:
                while not self.stop.is_set():
                    race = self._current_race(car)
                    if "identified" in race and " ended:" not in race:
                        time.sleep(1.0)  # past the rolling start: the client drives
                        pids = _pids(f"torcs-bin .*{self.run_dir}/torcs/car{car}/local")
                        if self._current_race(car) == race and len(pids) == 1:
                            os.kill(pids[0], signal.SIGKILL)
                            self.kills.append({"car": car, "pid": pids[0], "race": int(race.split(":", 1)[0])})
                            break
                    self.stop.wait(0.05)
        except Exception as exc:  # noqa: BLE001 - reported by the test
            self.error = repr(exc)


def _result(run) -> dict:
    att = json.loads((run / "experts" / "attempts.json").read_text())["attempts"]
    weights = (run / "experts" / "expert_00.safetensors").read_bytes()
    m = att[0]["metrics"]
    return {"status": [a["status"] for a in att], "first_pass_env_steps": att[0]["first_pass_env_steps"],
            "episodes": att[0]["training"]["episodes"], "weights_sha256": hashlib.sha256(weights).hexdigest()[:16],
            "metrics": {k: m[k] for k in ("num_steps", "distance_m", "max_abs_lat_acc_g")}}


def test_races_killed_mid_stage_are_restarted_and_the_stage_completes(torcs_install, tmp_path, caplog, capsys):
    caplog.set_level(logging.WARNING)
    plain, faulty = tmp_path / "plain", tmp_path / "faulty"
    t0 = time.monotonic()
    assert main(_argv(plain, 3480, torcs_install)) == 0
    plain_s = time.monotonic() - t0
    caplog.clear()
    killer = RaceKiller(faulty)
    killer.start()
    t0 = time.monotonic()
    try:
        rc = main(_argv(faulty, 3490, torcs_install))
    finally:
        killer.stop.set()
        killer.join(10.0)
    faulty_s = time.monotonic() - t0
    assert rc == 0 and killer.error is None
    assert not _pids(f"torcs-bin .*{tmp_path}")  # stopped with the commands
    assert len(killer.kills) == FAULTS, killer.kills
    # each kill seen by the race's supervisor (and relaunched: a later race in the same log)
    for k in killer.kills:
        log = (faulty / "torcs" / f"car{k['car']}" / "torcs.log").read_text()
        assert f"=== race {k['race']} ended: exit status -9" in log and f"=== race {k['race'] + 1}:" in log
    messages = [r.getMessage() for r in caplog.records]
    mid_episode = sum("identified again, the episode ends truncated" in m for m in messages)
    in_handshake = sum("died between ***identified*** and the first state" in m for m in messages)
    assert mid_episode >= 1 and mid_episode + in_handshake == FAULTS, messages
    a, b = _result(plain), _result(faulty)
    figures = {"faults": FAULTS, "kills": killer.kills, "reconnected_mid_episode": mid_episode,
               "handshake_redone": in_handshake, "plain": a, "faulty": b,
               "same_weights": a["weights_sha256"] == b["weights_sha256"],
               "wall_s": {"plain": round(plain_s, 1), "faulty": round(faulty_s, 1)}}
    with capsys.disabled():  # into the step's output under pytest -q, not only on a failure
        print("\ntorcs faults:", json.dumps(figures, sort_keys=True))
    # both attempts pass, and the faulty one's evaluation is a whole course as the uninterrupted one's
    # (test_torcs_pipeline.py's bounds)
    assert a["status"] == b["status"] == ["passed"]
    for m in (a["metrics"], b["metrics"]):
        assert 1280 <= m["num_steps"] <= 1300 and m["distance_m"] >= 600.0 and m["max_abs_lat_acc_g"] < 0.3
