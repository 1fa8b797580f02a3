"""Simulator throughput: car-steps per second (one 20 ms control step of one car) and peak memory.

    .venv/bin/python benchmarks/sim_throughput.py [--repeats 5] [--quick] [--dynamics nominal|torcs]
    .venv/bin/python benchmarks/sim_throughput.py --pair-dynamics [--rounds 15]

Prints one JSON object: the single Gymnasium env's ``step`` (``gymnasium.make``, wrappers
included), the vector env (``gymnasium.make_vec``, one kernel call per step) at N = 1, 64, 1024,
4096, the kernel alone at N = 4096 split into physics and sensors, and the process's peak
resident memory. Every figure is the median of ``--repeats`` timed blocks after a warm-up
(Numba compiles, or loads its cache, in the warm-up). Only the env or kernel calls are timed;
the actions come from the lane keeper plus a little noise (computed outside the timed part), so
cars drive the course and autoreset at its end as in training.

Each entry gives ``wall`` (car-steps per second of elapsed time: the target's measure) and
``cpu`` (car-steps per CPU-second of this process, all its threads): when other jobs share the
machine the wall figure drops with their load, the CPU figure much less. The load average at
start and end is recorded for that reason. ``--dynamics`` picks the simulator's set-up
(``EnvConfig.dynamics``; the profiles run ``torcs``, whose control clock is kept in Python).

``--pair-dynamics`` prints what the torcs set-up costs against nominal: for the vector env at
N = 1, 64, 1024, 4096, one env of each in the same process, their timed blocks taken back to back
(order alternating) ``--rounds`` times; per N the median of the per-round ratios torcs/nominal.
Pairs of adjacent blocks see the same machine, so the ratio holds on a shared, noisy machine
where two separate runs' medians do not.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import sys
import time

import numpy as np


def _medians(run, steps: int, cars: int, repeats: int) -> dict[str, float]:
    """``run(k)`` performs k steps and returns the (wall, cpu) seconds of its timed calls."""
    wall, cpu = [], []
    for _ in range(repeats):
        w, c = run(steps)
        wall.append(steps * cars / w)
        cpu.append(steps * cars / max(c, 1e-9))
    return {"wall": statistics.median(wall), "cpu": statistics.median(cpu)}


def _timed(call):
    w0, c0 = time.perf_counter(), time.process_time()
    out = call()
    return out, time.perf_counter() - w0, time.process_time() - c0


def bench_single(repeats: int, steps: int, dynamics: str = "nominal") -> dict[str, float]:
    import gymnasium as gym

    from comfort_irl.sim.controller import lane_keeping_steer

    env = gym.make("comfort_irl/ZCourse-v0", dynamics=dynamics)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    state = {"obs": obs}

    def run(k):
        obs, wall, cpu = state["obs"], 0.0, 0.0
        for _ in range(k):
            a = (lane_keeping_steer(obs) + rng.uniform(-0.01, 0.01)).astype(np.float32).reshape(1)
            (obs, _, term, trunc, _), w, c = _timed(lambda: env.step(a))
            if term or trunc:
                (obs, _), w2, c2 = _timed(env.reset)
                w, c = w + w2, c + c2
            wall, cpu = wall + w, cpu + c
        state["obs"] = obs
        return wall, cpu

    run(200)
    return _medians(run, steps, 1, repeats)


def _vector_runner(n: int, dynamics: str = "nominal"):
    """(venv, run): ``run(k)`` steps the vector env k times and returns the (wall, cpu) seconds of
    its step calls alone."""
    import gymnasium as gym

    from comfort_irl.sim.controller import lane_keeping_steer

    venv = gym.make_vec("comfort_irl/ZCourse-v0", num_envs=n, dynamics=dynamics)
    obs, _ = venv.reset(seed=0)
    rng = np.random.default_rng(0)
    state = {"obs": obs}

    def run(k):
        obs, wall, cpu = state["obs"], 0.0, 0.0
        for _ in range(k):
            a = (lane_keeping_steer(obs) + rng.uniform(-0.01, 0.01, n)).astype(np.float32)[:, None]
            (obs, *_), w, c = _timed(lambda: venv.step(a))
            wall, cpu = wall + w, cpu + c
        state["obs"] = obs
        return wall, cpu

    return venv, run


def bench_vector(n: int, repeats: int, steps: int, dynamics: str = "nominal") -> dict[str, float]:
    _, run = _vector_runner(n, dynamics)
    run(10)
    return _medians(run, steps, n, repeats)


def pair_dynamics(rounds: int, scale: float = 1.0) -> dict:
    """Per N: car-steps/s of each set-up (medians of their blocks) and the median ratio torcs/nominal
    of adjacent blocks."""
    out = {}
    for n, steps in ((1, 1000), (64, 300), (1024, 60), (4096, 30)):
        k = max(5, int(steps * scale))
        envs, runs = {}, {}
        for d in ("nominal", "torcs"):
            envs[d], runs[d] = _vector_runner(n, d)
            runs[d](k)  # warm-up: compile or load the cache, fill the caches
        rates = {"nominal": [], "torcs": []}
        ratios = []
        for r in range(rounds):
            order = ("nominal", "torcs") if r % 2 == 0 else ("torcs", "nominal")
            got = {d: k * n / runs[d](k)[0] for d in order}
            for d in got:
                rates[d].append(got[d])
            ratios.append(got["torcs"] / got["nominal"])
        for e in envs.values():
            e.close()
        out[str(n)] = {"nominal_wall": statistics.median(rates["nominal"]), "torcs_wall": statistics.median(rates["torcs"]),
                       "ratio_torcs_over_nominal": statistics.median(ratios),
                       "ratio_range": [min(ratios), max(ratios)]}
    return out


def bench_kernel_parts(n: int, repeats: int, steps: int, dynamics: str = "nominal") -> dict[str, dict[str, float]]:
    from comfort_irl.sim.env import EnvConfig, build_simulator

    sim = build_simulator(EnvConfig(dynamics=dynamics), num_cars=n)
    offsets = np.linspace(-3.0, 3.0, n)
    sim.reset(speed_kmh=80.0, offset_m=offsets)
    gear = sim.gear.copy()

    def physics(k):
        _, w, c = _timed(lambda: [sim.step(0.0, 0.1, 0.0, gear) for _ in range(k)])
        if sim.dist_raced[0] > 400.0:
            sim.reset(speed_kmh=80.0, offset_m=offsets)
        return w, c

    def sensors(k):
        def go():
            for _ in range(k):
                sim._obs_fresh = False
                sim.observe()
        _, w, c = _timed(go)
        return w, c

    physics(5)
    sensors(5)
    return {"physics": _medians(physics, steps, n, repeats), "sensors": _medians(sensors, steps, n, repeats)}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="a quarter of the steps per timed block")
    ap.add_argument("--dynamics", choices=["nominal", "torcs"], default="nominal",
                    help="the simulator's set-up (EnvConfig.dynamics): nominal, or torcs (the profiles')")
    ap.add_argument("--pair-dynamics", action="store_true", help="only the torcs/nominal ratio, in adjacent blocks")
    ap.add_argument("--rounds", type=int, default=15, help="--pair-dynamics: pairs of blocks per N (default 15)")
    args = ap.parse_args(argv)
    t_import = time.perf_counter()
    import comfort_irl  # noqa: F401  (registers the env)
    from comfort_irl.sim import kernel

    out: dict = {
        "benchmark": "sim_throughput",
        "unit": "car-steps/s (one control step of one car), median of repeats",
        "control_dt_s": kernel.DEFAULT_CONTROL_DT,
        "physics_dt_s": kernel.DEFAULT_PHYSICS_DT,
        "repeats": args.repeats,
        "dynamics": args.dynamics,
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
        "load_average_1min_start": os.getloadavg()[0],
    }
    scale = 0.25 if args.quick else 1.0
    t0 = time.perf_counter()
    if args.pair_dynamics:
        out.pop("dynamics")
        out["unit"] = "car-steps/s of the vector env; ratios of adjacent blocks, median over rounds"
        out["rounds"] = args.rounds
        out["vector_env"] = pair_dynamics(args.rounds, scale)
        out["load_average_1min_end"] = os.getloadavg()[0]
        out["wall_s"] = time.perf_counter() - t0
        print(json.dumps(out, indent=2))
        return out
    out["single_env"] = bench_single(args.repeats, int(4000 * scale), args.dynamics)
    out["first_call_s"] = time.perf_counter() - t_import
    out["vector_env"] = {}
    for n, steps in ((1, 2000), (64, 600), (1024, 150), (4096, 100)):
        out["vector_env"][str(n)] = bench_vector(n, args.repeats, max(5, int(steps * scale)), args.dynamics)
    out["kernel_4096"] = bench_kernel_parts(4096, args.repeats, max(5, int(100 * scale)), args.dynamics)
    out["numba_threads"] = kernel.num_threads()
    out["numba_threading_layer"] = kernel.threading_layer()
    out["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    out["load_average_1min_end"] = os.getloadavg()[0]
    out["targets"] = {"vector_env_4096_wall": 1_000_000, "single_env_wall": 10_000}
    out["meets_targets"] = bool(out["vector_env"]["4096"]["wall"] >= 1_000_000 and out["single_env"]["wall"] >= 10_000)
    out["wall_s"] = time.perf_counter() - t0
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
