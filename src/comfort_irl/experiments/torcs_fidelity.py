"""How closely the built-in simulator follows TORCS 1.3.7 under open-loop steering
(``comfort-irl torcs fidelity``).

Each *program* is a steering command as a function of the time since the handover (a step, a
ramp, a sine, a chirp) or the recorded command sequence of one of a run's experts (driven once
in the built-in env with the expert noise, then replayed by time, zero-order hold). It is driven
from the same rolling start (80 km/h at the line, on the axis) in both simulators, with the
env's own speed controller in both; nothing in a program reads the car's state, so the two
trajectories differ only by the simulators. The synthetic programs drive the 600 m straight,
the experts' the run's own course.

Per program and simulator: the steps to the end of the episode, whether it reached the course
end, its duration; per program, over the time both drove (a 0.02 s grid, linear interpolation of
each simulator's states on its own clock): the RMS difference of each of the 31 sensors, of the
lateral position (trackPos × half width, m), the yaw angle (the angle sensor, rad), speedY
(km/h) and the physical lateral acceleration (g; TORCS's estimated from its states as the client
env does, the built-in's exact). Programs are split once into ``fit`` (for identifying the
simulator's parameters) and ``heldout`` (for judging it); the split is fixed here, before any
fit.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..io import ArtifactError, write_json
from ..sim.observation import IDX_ANGLE, IDX_SPEED_Y, IDX_TRACK_POS, SENSOR_NAMES

__all__ = ["Program", "PROGRAMS", "SYNTHETIC_TRACK", "steer_at", "drive_program", "compare_traces", "summarize",
           "expert_programs", "run_fidelity", "plot_traces", "FIDELITY_JSON", "QUANTITIES"]

FIDELITY_JSON = "fidelity.json"
SYNTHETIC_TRACK = "straight"
GRID_S = 0.02
START_S = 0.5  # every synthetic program holds 0 for its first half second
QUANTITIES = ("lateral_m", "yaw_rad", "speed_y_kmh", "lat_acc_g")
REPLY_TIMEOUT_MS = 5000.0  # a client starved by other work must not have the robot reuse its last command


@dataclasses.dataclass(frozen=True)
class Program:
    """A steering program: ``kind`` step | ramp | sine | chirp | record, its ``params`` and its split."""

    name: str
    kind: str
    params: tuple[tuple[str, float], ...]
    split: str  # "fit" or "heldout"
    track: str = SYNTHETIC_TRACK
    record: tuple[tuple[float, float], ...] = ()  # (time s, steer) for kind "record"

    def param(self, key: str) -> float:
        return dict(self.params)[key]


def _p(**kw: float) -> tuple[tuple[str, float], ...]:
    return tuple(kw.items())


# The sines and the chirp stay on the 12 m straight for the 600 m (25-27 s; a sine's lateral
# swing grows as amplitude / f^2); a held step turns the car off the road in 2-10 s, time enough
# for its transient and its steady a_y (0.01-0.35 g). Split fixed before any fit: every other size
# or frequency is held out.
PROGRAMS: tuple[Program, ...] = (
    Program("step_0.002", "step", _p(size=0.002), "fit"),
    Program("step_0.005", "step", _p(size=0.005), "heldout"),
    Program("step_-0.01", "step", _p(size=-0.01), "fit"),
    Program("step_0.02", "step", _p(size=0.02), "heldout"),
    Program("step_-0.05", "step", _p(size=-0.05), "fit"),
    Program("ramp_0.01_20s", "ramp", _p(size=0.01, over_s=20.0), "heldout"),
    Program("sine_0.1Hz", "sine", _p(f_hz=0.1, amp=0.0015), "fit"),
    Program("sine_0.25Hz", "sine", _p(f_hz=0.25, amp=0.004), "heldout"),
    Program("sine_0.5Hz", "sine", _p(f_hz=0.5, amp=0.01), "fit"),
    Program("sine_1Hz", "sine", _p(f_hz=1.0, amp=0.02), "heldout"),
    Program("sine_2Hz", "sine", _p(f_hz=2.0, amp=0.04), "fit"),
    Program("chirp_0.1-2Hz_20s", "chirp", _p(f0_hz=0.1, f1_hz=2.0, over_s=20.0, amp=0.004), "heldout"),
)


def steer_at(program: Program, t: float) -> float:
    """The program's steering command at ``t`` seconds after the handover, clipped to [-1, 1]."""
    if program.kind == "record":
        times = [r[0] for r in program.record]
        i = max(0, int(np.searchsorted(times, t + 1e-9, side="right")) - 1)
        return float(np.clip(program.record[i][1], -1.0, 1.0))
    if t < START_S:
        return 0.0
    u = t - START_S
    if program.kind == "step":
        v = program.param("size")
    elif program.kind == "ramp":
        v = program.param("size") * min(1.0, u / program.param("over_s"))
    elif program.kind == "sine":
        v = program.param("amp") * math.sin(2.0 * math.pi * program.param("f_hz") * u)
    elif program.kind == "chirp":  # linear chirp f0 -> f1 over over_s, then f1
        f0, f1, T = program.param("f0_hz"), program.param("f1_hz"), program.param("over_s")
        phase = 2.0 * math.pi * (f0 * u + 0.5 * (f1 - f0) / T * u * u) if u <= T else \
            2.0 * math.pi * (f0 * T + 0.5 * (f1 - f0) * T + f1 * (u - T))
        v = program.param("amp") * math.sin(phase)
    else:
        raise ValueError(f"program {program.name!r}: kind {program.kind!r}, expected step | ramp | sine | chirp | record")
    return float(np.clip(v, -1.0, 1.0))


def drive_program(env, program: Program, *, seed: int = 0, max_steps: int = 5000) -> dict[str, Any]:
    """One episode of ``program`` in ``env`` (a single Gymnasium env of either simulator): the
    states' times (s since the first state), the 31 sensors, the physical a_y, distRaced, the
    commands, and how it ended."""
    obs, info = env.reset(seed=seed)
    t0 = float(info.get("time", 0.0))
    times, sensors, ay, dist, steer = [0.0], [np.asarray(obs, float)], [0.0], [float(info.get("distRaced", 0.0))], []
    success, terminated, truncated = False, False, False
    for _ in range(max_steps):
        a = steer_at(program, times[-1])
        obs, _, terminated, truncated, info = env.step(np.array([a], dtype=np.float32))
        steer.append(a)
        times.append(float(info["time"]) - t0)
        sensors.append(np.asarray(obs, float))
        ay.append(float(info.get("lat_acc_g", float("nan"))))
        dist.append(float(info.get("distRaced", float("nan"))))
        success = bool(info.get("success", False))
        if terminated or truncated:
            break
    return {"time_s": np.array(times), "sensors": np.array(sensors), "lat_acc_g": np.array(ay),
            "dist_raced_m": np.array(dist), "steer": np.array(steer), "steps": len(steer),
            "finished": success, "ended": bool(terminated or truncated)}


def _on_grid(trace: Mapping[str, Any], grid: np.ndarray, half_width: float) -> dict[str, np.ndarray]:
    t = trace["time_s"]
    s = trace["sensors"]
    out = {name: np.interp(grid, t, s[:, j]) for j, name in enumerate(SENSOR_NAMES)}
    out["lateral_m"] = np.interp(grid, t, s[:, IDX_TRACK_POS] * half_width)
    out["yaw_rad"] = np.interp(grid, t, s[:, IDX_ANGLE])
    out["speed_y_kmh"] = np.interp(grid, t, s[:, IDX_SPEED_Y])
    ay = trace["lat_acc_g"]
    ok = np.isfinite(ay)
    out["lat_acc_g"] = np.interp(grid, t[ok], ay[ok]) if ok.sum() >= 2 else np.full(grid.shape, np.nan)
    return out


def compare_traces(builtin: Mapping[str, Any], torcs: Mapping[str, Any], half_width: float,
                   skip_s: float = 0.0) -> dict[str, Any]:
    """RMS differences over the time both drove (after ``skip_s``; the first state's a_y is none)."""
    end = min(builtin["time_s"][-1], torcs["time_s"][-1])
    grid = np.arange(max(skip_s, GRID_S), end, GRID_S)
    if grid.size < 2:
        return {"common_s": 0.0, "rms": {}, "sensors_rms": {}}
    a, b = _on_grid(builtin, grid, half_width), _on_grid(torcs, grid, half_width)

    def rms(k: str) -> float | None:
        d = a[k] - b[k]
        d = d[np.isfinite(d)]
        return None if d.size == 0 else round(float(np.sqrt(np.mean(d * d))), 5)

    return {"common_s": round(float(grid[-1] - grid[0]), 3), "rms": {k: rms(k) for k in QUANTITIES},
            "sensors_rms": {k: rms(k) for k in SENSOR_NAMES}}


def _ends(trace: Mapping[str, Any]) -> dict[str, Any]:
    return {"steps": int(trace["steps"]), "finished": bool(trace["finished"]), "duration_s": round(float(trace["time_s"][-1]), 3),
            "distance_m": round(float(trace["dist_raced_m"][-1]), 2),
            "mean_control_period_s": round(float(np.mean(np.diff(trace["time_s"]))), 5)}


def expert_programs(run: Path, env_config, count: int, *, noise: float = 0.01, seed: int = 0) -> list[Program]:
    """The recorded commands of the first ``count`` experts of ``run``, each driven once in the
    built-in env with ``noise`` (rollout seed ``seed + k``); the first half are ``fit``."""
    from ..agents.policy import Policy
    from ..rollout import rollout_course

    stems = sorted(p.with_suffix("") for p in (Path(run) / "experts").glob("expert_*.safetensors"))[:count]
    if not stems:
        raise ArtifactError(f"{Path(run) / 'experts'}: no expert_*.safetensors to record programs from")
    cfg = dataclasses.replace(env_config, simulator="builtin")
    out = []
    for k, stem in enumerate(stems):
        traj = rollout_course(Policy.load(stem), cfg, seed=seed + k, steer_noise=noise)[0]
        dt = float(traj.meta.get("control_dt_s", 0.02))
        acts = np.asarray(traj.actions, float).reshape(len(traj.actions), -1)[:, 0]
        record = tuple((round(i * dt, 6), float(a)) for i, a in enumerate(acts))
        out.append(Program(f"{stem.name}_noise{noise}", "record", (), "fit" if k < (len(stems) + 1) // 2 else "heldout",
                           track=str(env_config.track), record=record))
    return out


def summarize(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per split: the median and worst RMS of each quantity, and the programs that ended apart."""
    out: dict[str, Any] = {}
    for split in ("fit", "heldout"):
        sel = [r for r in rows if r["split"] == split]
        if not sel:
            continue
        q = {}
        for k in QUANTITIES:
            v = [r["rms"][k] for r in sel if r["rms"].get(k) is not None]
            q[k] = {"median": round(float(np.median(v)), 5) if v else None, "max": round(float(np.max(v)), 5) if v else None}
        out[split] = {"programs": len(sel), "rms": q,
                      "steps_builtin_minus_torcs": [r["builtin"]["steps"] - r["torcs"]["steps"] for r in sel],
                      "finished": {s: sum(r[s]["finished"] for r in sel) for s in ("builtin", "torcs")}}
    return out


def plot_traces(pairs: Mapping[str, tuple[Mapping[str, Any], Mapping[str, Any]]], names: Sequence[str], half_width: float,
                path: Path) -> Path:
    """Lateral position, yaw angle and physical a_y against time, both simulators, for ``names``."""
    from ..rollout.figures import pyplot, save_figure

    plt = pyplot()
    fig, axes = plt.subplots(len(names), 3, figsize=(12, 2.3 * len(names)), squeeze=False)
    for row, name in zip(axes, names):
        for trace, label, style in ((pairs[name][0], "built-in", "-"), (pairs[name][1], "TORCS 1.3.7", "--")):
            t, s = trace["time_s"], trace["sensors"]
            row[0].plot(t, s[:, IDX_TRACK_POS] * half_width, style, label=label)
            row[1].plot(t, s[:, IDX_ANGLE], style, label=label)
            row[2].plot(t[1:], trace["lat_acc_g"][1:], style, label=label)
        row[0].set_ylabel(f"{name}\nlateral [m]", fontsize=8)
        row[1].set_ylabel("angle [rad]", fontsize=8)
        row[2].set_ylabel("a_y physical [g]", fontsize=8)
    axes[0][2].legend(loc="upper right", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time since the handover [s]")
    fig.suptitle("Open-loop steering programs: built-in simulator against TORCS 1.3.7", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def run_fidelity(out_dir: str | Path, *, env_config=None, run: str | Path | None = None, experts: int = 10,
                 programs: Sequence[str] | None = None, local_dir: str | Path | None = None, port: int = 3651,
                 seed: int = 0, dynamics: str | None = None,
                 log: Callable[[str], None] = lambda line: None) -> dict[str, Any]:
    """Drive every program in both simulators; write OUT/fidelity.json (atomic) and
    OUT/fidelity.png. ``run``: a run whose experts' recorded commands are programs too (on its
    course, with its env settings); ``programs``: a subset of the program names; ``dynamics``:
    the built-in simulator's set-up (EnvConfig.dynamics; default the run's, else nominal). The
    experts' commands are recorded in the run's own set-up."""
    from ..rollout.envs import make_env
    from ..sim import EnvConfig
    from ..sim.track import load_track
    from ..torcs.install import TorcsError, build_robot, load_install
    from ..torcs.race import course_server
    from ..pipeline.config import load_run_config

    out = Path(out_dir)
    t_start = time.perf_counter()
    base = load_run_config(Path(run)).env if run is not None else (env_config or EnvConfig())
    progs = [dataclasses.replace(p) for p in PROGRAMS]
    if run is not None and experts > 0:
        progs += expert_programs(Path(run), base, experts, seed=seed)
    if programs is not None:
        known = {p.name for p in progs}
        bad = [n for n in programs if n not in known]
        if bad:
            raise ValueError(f"--programs: no program {', '.join(map(repr, bad))} (have {', '.join(sorted(known))})")
        progs = [p for p in progs if p.name in set(programs)]
    try:
        inst = load_install(local_dir)
    except (TorcsError, FileNotFoundError):
        inst = build_robot(local_dir)
    dyn = dynamics or base.dynamics
    rows, pairs = [], {}
    for track_name in dict.fromkeys(p.track for p in progs):
        cfg = dataclasses.replace(base, track=track_name, simulator="builtin", dynamics=dyn)
        track = load_track(cfg.track)
        scr_cfg = dataclasses.replace(cfg, simulator=f"scr://127.0.0.1:{port}", dynamics="nominal")
        with course_server(inst, cfg.track, out / "race" / track.name, port=port, reply_timeout_ms=REPLY_TIMEOUT_MS):
            b_env, t_env = make_env(cfg), make_env(scr_cfg)
            try:
                for p in (p for p in progs if p.track == track_name):
                    tb = drive_program(b_env, p, seed=seed)
                    tt = drive_program(t_env, p, seed=seed)
                    pairs[p.name] = (tb, tt)
                    cmp = compare_traces(tb, tt, track.half_width_m, skip_s=GRID_S)
                    rows.append({"program": p.name, "kind": p.kind, "params": dict(p.params), "split": p.split,
                                 "track": track.name, "builtin": _ends(tb), "torcs": _ends(tt), **cmp})
                    log(f"{p.name} ({p.split}): lateral RMS {cmp['rms'].get('lateral_m')} m, a_y RMS "
                        f"{cmp['rms'].get('lat_acc_g')} g over {cmp['common_s']} s; steps {tb['steps']} / {tt['steps']}")
            finally:
                b_env.close()
                t_env.close()
    shown = [n for n in ("step_0.005", "sine_1Hz", "chirp_0.1-2Hz_20s") if n in pairs]
    shown += [p.name for p in progs if p.kind == "record"][:1]
    fig = plot_traces(pairs, shown or list(pairs)[:3], load_track(base.track).half_width_m, out / "fidelity.png") if pairs else None
    result = {"schema": "comfort-irl torcs fidelity 1", "run": None if run is None else str(run), "seed": seed,
              "dynamics": dyn,
              "programs": rows, "summary": summarize(rows), "figure": None if fig is None else "fidelity.png",
              "wall_s": round(time.perf_counter() - t_start, 1)}
    write_json(out / FIDELITY_JSON, result)
    return result
