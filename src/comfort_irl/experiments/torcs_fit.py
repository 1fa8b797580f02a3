"""Identify the built-in simulator against TORCS 1.3.7 (``comfort-irl torcs fit``) and write the
values to ``sim/torcs_fit.toml``, which ``EnvConfig.dynamics = "torcs"`` runs.

The ``fit`` programs of ``experiments.torcs_fidelity`` (never the held-out ones) are driven once
in TORCS; then, in order:

1. the handover: the first state's speedX is the reset speed; the z sensor's offset is TORCS's
   first z less the built-in's at that speed;
2. the clock: the robot call at which the car is handed over, the one offset at which TORCS's
   rule (``sim.kernel.torcs_control_periods``) gives the recorded control periods of the longest
   program, every one of them;
3. the vehicle: the front and rear grip factors and the rolling resistance, by coordinate search
   on a grid (two rounds), minimising over the fit programs the sum of (lateral RMS / 0.25 m)^2,
   (a_y RMS / 0.02 g)^2 and (speedX RMS / 0.5 km/h)^2, the built-in driven with the clock and
   handover above.

Nothing here reads a held-out program; ``comfort-irl torcs fidelity --dynamics torcs`` judges
the result on them.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..io import atomic_write_text
from ..sim.observation import IDX_SPEED_X, IDX_Z
from . import torcs_fidelity as tf

__all__ = ["GRID", "objective", "find_handover_calls", "run_fit", "fit_toml"]

# the searched values: each factor around 1 (the car file), the rolling resistance around 0.02
GRID = {"front_grip_factor": np.round(np.arange(0.80, 1.101, 0.01), 3).tolist(),
        "rear_grip_factor": np.round(np.arange(0.80, 1.101, 0.01), 3).tolist(),
        "rolling_resistance": np.round(np.arange(0.010, 0.0801, 0.0025), 4).tolist()}
SCALES = {"lateral_m": 0.25, "lat_acc_g": 0.02}
SPEED_SCALE_KMH = 0.5


def find_handover_calls(times_s: np.ndarray, search: int = 5000) -> int:
    """The robot call of the race whose following control periods are the recorded ones."""
    from ..sim.kernel import torcs_control_periods

    periods = np.round(np.diff(np.asarray(times_s)) / 0.002).astype(int).tolist()
    if not periods:
        raise ValueError("find_handover_calls: a trace of at least two states is needed")
    rule = torcs_control_periods(0, search + len(periods))
    hits = [k for k in range(search) if rule[k:k + len(periods)] == periods]
    if len(hits) != 1:
        raise ValueError(f"find_handover_calls: TORCS's rule gives the {len(periods)} recorded periods at "
                         f"{len(hits)} offsets below {search} ({hits[:5]}), expected exactly one")
    return hits[0]


def objective(rows: Sequence[Mapping[str, Any]]) -> float:
    total = 0.0
    for r in rows:
        for k, s in SCALES.items():
            v = r["rms"].get(k)
            total += (v / s) ** 2 if v is not None else 1e6
        v = r["sensors_rms"].get("speedX")
        total += (v / SPEED_SCALE_KMH) ** 2 if v is not None else 1e6
    return total


def _builtin_rows(programs, torcs_traces, fit, base_cfg) -> list[dict[str, Any]]:
    """The fit programs in the built-in simulator's TORCS set-up with the candidate ``fit`` (a
    ``sim.torcs_fit.TorcsFit``), compared with TORCS's traces."""
    from ..sim.env import ZCourseEnv
    from ..sim.track import load_track

    rows = []
    for p in programs:
        cfg = dataclasses.replace(base_cfg, track=p.track, dynamics="torcs", start_speed_kmh=fit.handover_speed_kmh)
        tb = tf.drive_program(ZCourseEnv(cfg, torcs_fit=fit), p)
        rows.append({"program": p.name, **tf.compare_traces(tb, torcs_traces[p.name], load_track(p.track).half_width_m,
                                                            skip_s=tf.GRID_S)})
    return rows


def fit_toml(values: Mapping[str, Any], residual: Mapping[str, Any]) -> str:
    """The text of sim/torcs_fit.toml for ``values`` (with the fit's residuals as comments)."""
    veh = values["vehicle"]
    lines = [
        "# The built-in simulator identified against TORCS 1.3.7 with this project's robot (issue 32):",
        "# what EnvConfig.dynamics = \"torcs\" runs. Written by `comfort-irl torcs fit`; the fit's programs,",
        "# residuals and held-out check: docs/decisions.md, \"TORCS fidelity (issue 32)\".",
        f"# Fit programs: {', '.join(residual['programs'])}; objective {residual['objective_before']:.1f} with the",
        f"# car file's values, {residual['objective']:.1f} fitted.",
        "",
        "[clock]",
        "# TORCS's race engine calls the robots when its clock (+0.002 s a step, a double) has moved 0.02 s;",
        "# the rolling start hands the car to the client at this robot call of the race.",
        f"handover_calls = {int(values['handover_calls'])}",
        "",
        "[start]",
        "# speedX of the first state TORCS sends (the robot's rolling start), km/h",
        f"handover_speed_kmh = {values['handover_speed_kmh']:.2f}",
        "",
        "[vehicle]",
        "# VehicleParams values that differ from car1-trb1's files",
        "# z: TORCS reports the CG above the road, the car standing on its ride height",
        f"z_sensor_offset_m = {veh['z_sensor_offset_m']:.4f}",
        "# fitted (grid search on the fit programs): effective axle grip and rolling resistance",
    ]
    lines += [f"{k} = {veh[k]}" for k in GRID]
    return "\n".join(lines) + "\n"


def run_fit(out_dir: str | Path, *, write: bool = True, local_dir: str | Path | None = None, port: int = 3671,
            log: Callable[[str], None] = lambda line: None) -> dict[str, Any]:
    from ..rollout.envs import make_env
    from ..sim import EnvConfig
    from ..sim.env import ZCourseEnv
    from ..sim.torcs_fit import FIT_FILE, TorcsFit
    from ..sim.vehicle import VehicleParams
    from ..torcs.install import TorcsError, build_robot, load_install
    from ..torcs.race import course_server

    t0 = time.perf_counter()
    out = Path(out_dir)
    programs = [p for p in tf.PROGRAMS if p.split == "fit"]
    base = EnvConfig()
    try:
        inst = load_install(local_dir)
    except (TorcsError, FileNotFoundError):
        inst = build_robot(local_dir)
    traces: dict[str, Any] = {}
    cfg = dataclasses.replace(base, track=tf.SYNTHETIC_TRACK)
    with course_server(inst, tf.SYNTHETIC_TRACK, out / "race", port=port, reply_timeout_ms=tf.REPLY_TIMEOUT_MS):
        env = make_env(dataclasses.replace(cfg, simulator=f"scr://127.0.0.1:{port}"))
        try:
            for p in programs:
                traces[p.name] = tf.drive_program(env, p)
                log(f"TORCS: {p.name}, {traces[p.name]['steps']} steps")
        finally:
            env.close()
    first = next(iter(traces.values()))
    speed = round(float(first["sensors"][0, IDX_SPEED_X]), 2)
    ref = ZCourseEnv(dataclasses.replace(cfg, start_speed_kmh=speed))
    z_builtin, _ = ref.reset(seed=0)
    z_off = round(float(np.median([t["sensors"][0, IDX_Z] for t in traces.values()]) - z_builtin[IDX_Z]), 4)
    longest = max(traces.values(), key=lambda t: len(t["time_s"]))
    calls = find_handover_calls(longest["time_s"])
    log(f"handover: {speed} km/h, z offset {z_off} m, robot call {calls}")

    values = {"front_grip_factor": 1.0, "rear_grip_factor": 1.0, "rolling_resistance": VehicleParams().rolling_resistance}

    def score(v: Mapping[str, float]) -> tuple[float, list]:
        fit = TorcsFit(calls, speed, (("z_sensor_offset_m", z_off), *v.items()))
        rows = _builtin_rows(programs, traces, fit, base)
        return objective(rows), rows

    before, rows_before = score(values)
    best = before
    for _round in range(2):
        for key, grid in GRID.items():
            scores = {x: score({**values, key: x})[0] for x in grid}
            x_best = min(scores, key=scores.get)
            values[key] = x_best
            best = scores[x_best]
            log(f"round {_round + 1}: {key} = {x_best} (objective {best:.2f})")
    _, rows = score(values)
    vehicle = {"z_sensor_offset_m": z_off, **values}
    result = {"schema": "comfort-irl torcs fit 1", "programs": [p.name for p in programs],
              "handover_calls": calls, "handover_speed_kmh": speed, "vehicle": vehicle,
              "objective_before": round(before, 3), "objective": round(best, 3),
              "rows_before": rows_before, "rows": rows, "grid": GRID, "wall_s": round(time.perf_counter() - t0, 1)}
    text = fit_toml({"handover_calls": calls, "handover_speed_kmh": speed, "vehicle": vehicle},
                    {"programs": result["programs"], "objective_before": before, "objective": best})
    if write:
        atomic_write_text(FIT_FILE, text)
    from ..io import write_json

    write_json(out / "fit.json", result)
    return result
