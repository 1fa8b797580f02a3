"""How fast each part of comfort-irl runs, in one run on one machine; prints one JSON object.

    python benchmarks/performance.py [--quick] [--stage-runs RUN,RUN] [--write]   # the performance page's summary
    python benchmarks/performance.py guard [--tolerance 0.2]                      # CI: ratios against the committed summary

The measurement (``make performance``, on a quiet machine) runs every part in subprocesses, each
in the numerics mode it names, and records the CPU, the commit and the library versions:

* ``kernels``, once per mode and round, the modes alternated so both see the same machine: the
  simulator's car-steps/s (the single Gymnasium env; the vector env at N = 1, 64, 1024, 4096); a
  fixed reference kernel compiled with the simulator's flags (Horner steps over a block of
  float64, like the simulator's loops over cars); one core's float32 matmul peak (NumPy's BLAS,
  one thread); DDPG's update at each profile's shaped-stage sizes (updates/s, FLOPs per update
  counted from the networks, the share of the matmul peak);
* ``ddpg_vs_sb3``: ``ddpg_experts.py``: our DDPG's env-steps/s and updates/s against
  Stable-Baselines3's DDPG and TD3 on the same env and networks, and (without
  ``--no-first-expert``) the time to a first comfortable expert against SB3 DDPG and TD3;
* ``torcs``: ``torcs.py``: one car in TORCS 1.3.7 (our robot) against the built-in env;
* ``stages``: each pipeline stage's wall time, read from finished runs (``--stage-runs``; their
  own commit and CPU are recorded beside them), or timed by ``comfort-irl reproduce`` here
  (``--profiles``);
* every subprocess's peak resident memory.

``--write`` stores the result as ``docs/results/performance.json``, from which ``comfort-irl docs``
writes the tables of ``docs/performance.md``. ``guard`` reruns a short ``kernels`` in both modes and
exits 1 when a ratio measured in that run (portable/native simulator, simulator/reference kernel,
DDPG update/matmul peak) falls more than ``--tolerance`` below the committed summary's: ratios,
because CI machines differ in speed, not in how the parts compare.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SUMMARY = ROOT / "docs" / "results" / "performance.json"
SCHEMA = "comfort-irl/performance/1"
MODES = ("native", "portable")
SIZES = (1, 64, 1024, 4096)
# the guard's ratios, computed by ratios() from one kernels record
GUARD_RATIOS = ("sim_portable_over_native_64", "sim_portable_over_native_4096", "sim_over_reference_4096",
                "ddpg_update_share_of_matmul_peak")  # measured by guard_measure, in GUARD_PAIRS


# ---------------------------------------------------------------------------------------------
# the child: one mode's kernels, in a process of its own


def _reference_kernel():
    """A fixed kernel compiled as the simulator is (``sim.jit``'s flags and target): a degree-16
    polynomial by Horner's rule on every element of a block of 1024 float64, written out so that the
    loop over elements is the vectorised one (as the physics' loops over cars) and its work stays in
    registers: what it measures is the core's vector arithmetic, not the cache."""
    from comfort_irl.sim.jit import jit

    @jit
    def horner(x, y, c):
        for i in range(x.shape[0]):
            v = x[i]
            h = c[0] * v + c[1]
            h = h * v + c[2]
            h = h * v + c[3]
            h = h * v + c[4]
            h = h * v + c[5]
            h = h * v + c[6]
            h = h * v + c[7]
            h = h * v + c[8]
            h = h * v + c[9]
            h = h * v + c[10]
            h = h * v + c[11]
            h = h * v + c[12]
            h = h * v + c[13]
            h = h * v + c[14]
            h = h * v + c[15]
            y[i] = h * v + c[16]
        return y

    return horner


def _mixed_kernel():
    """The guard's reference: the same Horner chain, then two divisions and a square root per
    element, about the simulator's share of them (its physics substep: 14 divisions and 9 square
    roots in 342 operations, ``sim_work``). A CPU whose dividers are slower or faster than this
    one's then moves the simulator and its reference alike, so the ratio measures the code, not
    the microarchitecture."""
    import math

    from comfort_irl.sim.jit import jit

    horner = _reference_kernel()

    @jit
    def mixed(x, y, c):
        horner(x, y, c)
        for i in range(x.shape[0]):
            v = x[i]
            h = y[i]
            y[i] = (h / (1.0 + v * v) + math.sqrt(1.0 + h * h)) / (2.0 + v)
        return y

    return mixed


def _aligned(n: int):
    """n float64 zeros starting on a 64-byte boundary (a full AVX-512 vector), so the kernel's loads
    never split a cache line whatever NumPy's allocation gave."""
    import numpy as np

    buf = np.zeros(n + 8)
    off = (-buf.ctypes.data % 64) // 8
    return buf[off:off + n]


def bench_reference(repeats: int, calls: int) -> dict:
    """Element-steps/s of the reference kernel (16 Horner steps per element; 2 FLOPs each)."""
    import numpy as np

    horner = _reference_kernel()
    x, y = _aligned(1024), _aligned(1024)
    x[:] = np.linspace(-0.9, 0.9, 1024)
    coef = np.linspace(0.1, 0.5, 17)
    horner(x, y, coef)
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            horner(x, y, coef)
        rates.append(calls * 1024 * 16 / (time.perf_counter() - t0))
    med = statistics.median(rates)
    return {"element_steps_per_s": med, "gflops": 2 * med / 1e9}


def bench_matmul(repeats: int) -> dict:
    """One core's float32 matmul rate: NumPy's BLAS on square products (the peak is the best
    size) and on the DDPG layer's shape (batch 256 x 64 by 64 x 64)."""
    import numpy as np

    rng = np.random.default_rng(0)
    out = {}
    for n in (256, 512, 1024):
        a, b = rng.standard_normal((n, n), dtype=np.float32), rng.standard_normal((n, n), dtype=np.float32)
        a @ b
        reps = max(3, int(2e9 / (2 * n ** 3)))
        rates = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(reps):
                a @ b
            rates.append(2 * n ** 3 * reps / (time.perf_counter() - t0) / 1e9)
        out[str(n)] = statistics.median(rates)
    a, b = rng.standard_normal((256, 64), dtype=np.float32), rng.standard_normal((64, 64), dtype=np.float32)
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(2000):
            a @ b
        rates.append(2 * 256 * 64 * 64 * 2000 / (time.perf_counter() - t0) / 1e9)
    layer = statistics.median(rates)
    return {"gflops_by_size": out, "ddpg_layer_gflops": layer, "peak_gflops": max(*out.values(), layer)}


def mlp_flops(sizes: list[int]) -> int:
    """Multiply-add FLOPs of one sample's forward pass through an MLP of these widths."""
    return sum(2 * a * b for a, b in zip(sizes[:-1], sizes[1:]))


def ddpg_update_flops(cfg, obs_dim: int, act_dim: int = 1) -> int:
    """FLOPs of one DDPG update, products only (the activations, Adam and the soft target update
    are O(parameters), not O(batch x parameters)), counted from the networks: the critic's step
    runs the target actor and target critic on s' and the critic forward and backward (2x: the
    input and the weight gradients); the actor's step runs the actor, the critic, the critic's
    input gradient and the actor's backward. A mirror actor runs every actor pass on [s; M s];
    CAPS adds an actor pass with its backward on s' (temporal) and on s + noise (spatial)."""
    h = list(cfg.hidden_sizes)
    fa, fc = mlp_flops([obs_dim, *h, act_dim]), mlp_flops([obs_dim + act_dim, *h, 1])
    m = 2 if getattr(cfg, "mirror_actor", False) else 1
    actor_passes = 1 + 3  # target actor on s'; actor forward + backward (2x)
    if cfg.smooth_temporal > 0:
        actor_passes += 3
    if cfg.smooth_spatial > 0:
        actor_passes += 3
    per_sample = m * actor_passes * fa + (1 + 3 + 1 + 1) * fc  # target critic, critic fwd+bwd, critic fwd, its input grad
    return per_sample * cfg.batch_size


def _ddpg_learner(profile: str):
    """A profile's shaped-stage learner over a filled replay buffer of random transitions:
    (pipeline config, trainer config, state size, learner, buffer, torch generator)."""
    import numpy as np
    import torch

    from comfort_irl.agents.learner import Learner
    from comfort_irl.agents.replay import ReplayBuffer
    from comfort_irl.pipeline.config import load_pipeline_config
    from comfort_irl.pipeline.shaped import trainer_config

    pc = load_pipeline_config(profile)
    cfg = trainer_config(pc.shaped.trainer, pc.shaped.ddpg, pc.shaped.plain_action_scale)
    D, n = 31 * pc.env.frames, 20_000
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(n, D, 1)
    buf.add(rng.standard_normal((n, D)), rng.uniform(-1, 1, (n, 1)), rng.standard_normal(n),
            rng.standard_normal((n, D)), (rng.random(n) < 0.01).astype(np.float32))
    torch.manual_seed(0)
    return pc, cfg, D, Learner(cfg, D, 1), buf, torch.Generator().manual_seed(1)


def bench_ddpg_update(repeats: int, updates: int) -> dict:
    """Updates/s of ``Learner.update_sampled`` at each profile's shaped-stage sizes (one torch
    thread, a filled replay buffer), FLOPs per update and the achieved GFLOP/s."""
    import torch

    torch.set_num_threads(1)
    out = {}
    for profile in ("paper", "history"):
        pc, cfg, D, lrn, buf, gen = _ddpg_learner(profile)
        for _ in range(30):
            lrn.update_sampled(buf, gen, cfg.batch_size)
        rates = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(updates):
                lrn.update_sampled(buf, gen, cfg.batch_size)
            rates.append(updates / (time.perf_counter() - t0))
        ups = statistics.median(rates)
        flops = ddpg_update_flops(cfg, D)
        out[profile] = {"trainer": pc.shaped.trainer, "obs_dim": D, "hidden": list(cfg.hidden_sizes),
                        "batch": cfg.batch_size, "updates_per_s": ups, "flops_per_update": flops,
                        "gflops": ups * flops / 1e9, "path": "compiled" if getattr(lrn, "compiled", False) else "autograd"}
    return out


def _plant_slow_simulator() -> None:
    """For the guard's own test: every kernel step of the vector env runs twice."""
    from comfort_irl.sim.env import ZCourseVectorEnv

    step = ZCourseVectorEnv.step

    def twice(self, actions):
        step(self, actions)
        return step(self, actions)

    ZCourseVectorEnv.step = twice


def child_kernels(quick: bool, plant: bool) -> dict:
    sys.path.insert(0, str(HERE))
    import comfort_irl  # noqa: F401  (applies the numerics mode before NumPy loads)
    import sim_throughput as st
    from comfort_irl import numerics
    from comfort_irl.sim import kernel

    if plant:
        _plant_slow_simulator()
    s = 0.25 if quick else 1.0
    reps = 3 if quick else 5
    out = {"mode": numerics.applied_mode(), "numba_cpu": os.environ.get("NUMBA_CPU_NAME") or "host",
           "numba_threads": kernel.num_threads(), "planted_slowdown": plant}
    out["single_env"] = st.bench_single(reps, int(4000 * s))["wall"]
    out["vector_env"] = {}
    for n, steps in zip(SIZES, (2000, 600, 150, 100)):
        out["vector_env"][str(n)] = st.bench_vector(n, reps, max(5, int(steps * s)))["wall"]
    import numba

    numba.set_num_threads(1)  # the guard's simulator ratios: one thread, as the reference kernel and the BLAS run
    # full-length blocks even with --quick: these are the guard's figures, and short blocks are noisy
    out["vector_env_one_thread"] = {str(n): st.bench_vector(n, 5, steps)["wall"] for n, steps in ((64, 600), (4096, 100))}
    numba.set_num_threads(out["numba_threads"])
    out["reference"] = bench_reference(reps, int(400 * s) or 1)
    out["matmul"] = bench_matmul(reps)
    out["ddpg_update"] = bench_ddpg_update(reps, int(300 * s))
    return out


def sim_work() -> dict:
    """The simulator's work per car-step against its speed: the FP operations of the physics
    substep, counted in the LLVM IR of the compiled step (its vectorised loop body: one operation
    per car per lane; the scalar remainder loop, which takes branches, beside it), times the
    substeps per step; the physics' own rate at N = 4096 on one thread (``bench_kernel_parts``);
    hence its GFLOP/s beside the reference kernel's in the same process. Run with an empty Numba
    cache (code loaded from the cache cannot be inspected)."""
    import collections
    import re

    sys.path.insert(0, str(HERE))
    import comfort_irl  # noqa: F401
    import numba
    import sim_throughput as st
    from comfort_irl.sim import kernel

    sim = kernel.Simulator("zcourse", num_cars=64)
    sim.reset(speed_kmh=80.0)
    sim.step(0.0, 0.1, 0.0, sim.gear.copy())
    ir = next(iter(kernel._step_serial.inspect_llvm().values()))
    blocks = []
    for b in re.split(r"\n(?=[\w.\"-]+:)", ir):
        ops = re.findall(r"= (fadd|fsub|fmul|fdiv|fneg)\b[^\n]*?(<\d+ x double>|\bdouble\b)", b)
        ops += re.findall(r"call [^\n]*@llvm\.(sqrt|fma|fabs|floor|minnum|maxnum)\.(v\d+f64|f64)", b)
        if ops:
            lanes = {int(m) for m in re.findall(r"<(\d+) x double>", b)}
            blocks.append({"ops": len(ops), "lanes": max(lanes) if lanes else 1,
                           "by_op": dict(collections.Counter(o[0] for o in ops))})
    vec = max((b for b in blocks if b["lanes"] > 1), key=lambda b: b["ops"])
    scalar = max((b for b in blocks if b["lanes"] == 1), key=lambda b: b["ops"])
    numba.set_num_threads(1)
    parts = st.bench_kernel_parts(4096, 5, 30)
    ref = bench_reference(5, 400)
    phys_rate = parts["physics"]["wall"]  # car-steps/s of the physics alone (10 substeps each)
    flops = vec["ops"] * sim.n_sub
    return {"n_sub": sim.n_sub, "physics_substep_ops_vector_body": vec["ops"], "vector_lanes": vec["lanes"],
            "physics_substep_ops_scalar_path": scalar["ops"], "ops_by_kind_vector_body": vec["by_op"],
            "physics_flop_per_car_step": flops, "physics_car_steps_per_s_4096": phys_rate,
            "sensors_car_steps_per_s_4096": parts["sensors"]["wall"],
            "physics_gflops": flops * phys_rate / 1e9, "reference_gflops": ref["gflops"]}


class GuardBlocks:
    """The guard's figures as short timed blocks (each about 0.05-0.1 s), one figure per call, on
    objects built once: a parent alternates the blocks of two such processes (the two numerics
    modes) and of the figures within one, so the two sides of every ratio are measured seconds
    apart. On a shared machine the speed moves in phases that last minutes (the same N = 64 block
    ran at 0.87 and at 1.45 M car-steps/s in successive minutes): only figures taken side by side
    cancel them."""

    FIGURES = ("sim_64", "sim_4096", "reference", "matmul", "ddpg")

    def __init__(self, plant: bool) -> None:
        import gymnasium as gym
        import numba
        import numpy as np
        import torch

        from comfort_irl.sim.controller import lane_keeping_steer

        if plant:
            _plant_slow_simulator()
        numba.set_num_threads(1)  # one core on every side: the reference kernel and the BLAS run on one
        torch.set_num_threads(1)
        self.np, self.steer = np, lane_keeping_steer
        self.venvs = {}
        for n in (64, 4096):
            venv = gym.make_vec("comfort_irl/ZCourse-v0", num_envs=n)
            obs, _ = venv.reset(seed=0)
            self.venvs[n] = [venv, obs, np.random.default_rng(0)]
        self.horner = _mixed_kernel()
        self.x, self.y = _aligned(1024), _aligned(1024)
        self.x[:] = np.linspace(-0.9, 0.9, 1024)
        self.coef = np.linspace(0.1, 0.5, 17)
        rng = np.random.default_rng(0)
        self.ma, self.mb = (rng.standard_normal((512, 512), dtype=np.float32) for _ in range(2))
        _, cfg, D, self.lrn, self.buf, self.gen = _ddpg_learner("paper")
        self.batch, self.update_flops = cfg.batch_size, ddpg_update_flops(cfg, D)
        for f in self.FIGURES:  # compile and warm every figure before the first timed block
            self.block(f)

    def _sim(self, n: int, steps: int) -> float:
        """Car-steps per wall second of the vector env's step (the controller's action outside)."""
        venv, obs, rng = self.venvs[n]
        wall = 0.0
        for _ in range(steps):
            a = (self.steer(obs) + rng.uniform(-0.01, 0.01, n)).astype(self.np.float32)[:, None]
            t0 = time.perf_counter()
            obs, *_ = venv.step(a)
            wall += time.perf_counter() - t0
        self.venvs[n][1] = obs
        return steps * n / wall

    def _timed(self, call, reps: int, work: float) -> float:
        t0 = time.perf_counter()
        for _ in range(reps):
            call()
        return reps * work / (time.perf_counter() - t0)

    def block(self, figure: str) -> float:
        if figure == "sim_64":
            return self._sim(64, 1000)  # car-steps/s
        if figure == "sim_4096":
            return self._sim(4096, 20)
        if figure == "reference":  # element-steps/s of the mixed kernel (one element-step: one element's chain)
            return self._timed(lambda: self.horner(self.x, self.y, self.coef), 3000, 1024)
        if figure == "matmul":  # GFLOP/s
            return self._timed(lambda: self.ma @ self.mb, 100, 2 * 512 ** 3 / 1e9)
        if figure == "ddpg":  # GFLOP/s
            return self._timed(lambda: self.lrn.update_sampled(self.buf, self.gen, self.batch), 40, self.update_flops / 1e9)
        raise SystemExit(f"performance: no guard figure {figure!r} (have {', '.join(self.FIGURES)})")


def serve_blocks(plant: bool) -> None:
    """The guard's child: after one "ready" line, read a figure's name per line and answer one JSON
    line with its rate, until stdin closes."""
    import comfort_irl  # noqa: F401  (applies the numerics mode before NumPy loads)
    from comfort_irl import numerics

    blocks = GuardBlocks(plant)
    print(json.dumps({"ready": True, "mode": numerics.applied_mode(), "numba_cpu": os.environ.get("NUMBA_CPU_NAME") or "host",
                      "planted_slowdown": plant}), flush=True)
    for line in sys.stdin:
        print(json.dumps({"rate": blocks.block(line.strip())}), flush=True)


# ---------------------------------------------------------------------------------------------
# the parent


def _run_child(args: list[str], env: dict, timeout: float) -> tuple[dict, float, float]:
    """A subprocess printing JSON on its last line: (that JSON, its own peak RSS in MiB, wall s)."""
    import tempfile
    import threading

    t0 = time.perf_counter()
    with tempfile.TemporaryFile(mode="w+") as err:
        proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=err, text=True, cwd=ROOT)
        timer = threading.Timer(timeout, proc.kill)
        timer.start()
        out = proc.stdout.read()
        _, status, usage = os.wait4(proc.pid, 0)  # this child's own rusage (its peak memory)
        timer.cancel()
        proc.returncode = os.waitstatus_to_exitcode(status)
        err.seek(0)
        tail = err.read()[-400:]
    what = " ".join(Path(a).name for a in args[1:3])
    if proc.returncode != 0:
        raise RuntimeError(f"performance: {what} failed ({proc.returncode}"
                           f"{', killed after %.0f s' % timeout if time.perf_counter() - t0 >= timeout else ''}): {tail.strip()}")
    try:
        data = json.loads(out[out.index("{"):])  # the scripts print one JSON object, indented or not
    except ValueError as exc:
        raise RuntimeError(f"performance: {what} printed no JSON: {out[-300:]!r}") from exc
    return data, usage.ru_maxrss / 1024.0, time.perf_counter() - t0


def _env(mode: str, target: str | None = None) -> dict:
    """A child's environment: the numerics mode, one BLAS thread in both modes (the matmul figure
    is one core's; portable pins it anyway), and, with ``target``, Numba's code path forced to that
    level in both modes (x86-64-v3 on an AVX-512 host: the figures an AVX2 machine's guard needs)."""
    from comfort_irl import numerics

    clean = {k: v for k, v in os.environ.items() if k not in numerics.PINS and k != numerics.ENV_VAR}
    env = {**clean, numerics.ENV_VAR: mode, "OPENBLAS_NUM_THREADS": "1"}
    if target is not None:
        if target != "x86-64-v3":
            raise SystemExit(f"performance: --target {target!r}: only x86-64-v3 can be forced (a lower level than the host's)")
        env.update(NUMBA_CPU_NAME=target, NUMBA_CPU_FEATURES=numerics.PINS["NUMBA_CPU_FEATURES"][0])
    return env


def host_target() -> str:
    """The Numba code path portable mode takes here (``numerics.numba_target``)."""
    from comfort_irl import numerics

    return numerics.numba_target()[0]


def kernels(quick: bool, rounds: int, plant: bool = False) -> dict:
    """``rounds`` alternations of the two modes' kernels; per mode the median of each figure."""
    recs: dict[str, list[dict]] = {m: [] for m in MODES}
    rss: dict[str, float] = {}
    for _ in range(rounds):
        for mode in MODES:
            args = [sys.executable, str(Path(__file__)), "child", *(["--quick"] if quick else []),
                    *(["--plant-slow-sim"] if plant else [])]
            rec, peak, _ = _run_child(args, _env(mode), 1200)
            recs[mode].append(rec)
            rss[mode] = max(rss.get(mode, 0.0), peak)
    return {"rounds": rounds, "by_mode": {m: _median_record(v) for m, v in recs.items()}, "peak_rss_mib": rss}


# pairs of (numerator, denominator) for each guard ratio: (mode, figure) sides, measured side by side
GUARD_PAIRS = {
    "sim_portable_over_native_64": (("portable", "sim_64"), ("native", "sim_64")),
    "sim_portable_over_native_4096": (("portable", "sim_4096"), ("native", "sim_4096")),
    "sim_over_reference_4096": (("portable", "sim_4096"), ("portable", "reference")),  # the mixed kernel
    "ddpg_update_share_of_matmul_peak": (("portable", "ddpg"), ("portable", "matmul")),
}


def guard_measure(rounds: int, plant: bool = False, target: str | None = None) -> dict:
    """``rounds`` rounds of paired blocks from two long-lived children, one per mode: per round,
    for each ratio, its numerator's block and its denominator's back to back (which goes first
    alternates between rounds). Each ratio is the median of its per-round quotients."""
    import tempfile

    children, errs = {}, {}

    def died(mode):
        errs[mode].seek(0)
        return RuntimeError(f"performance guard: the {mode} child exited: {errs[mode].read()[-600:].strip()}")

    try:
        for mode in MODES:
            args = [sys.executable, str(Path(__file__)), "child", "--serve", *(["--plant-slow-sim"] if plant else [])]
            errs[mode] = tempfile.TemporaryFile(mode="w+")  # a file, not a pipe: a chatty child never blocks on it
            children[mode] = subprocess.Popen(args, env=_env(mode, target), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                              stderr=errs[mode], text=True, cwd=ROOT)
        info = {}
        for mode, proc in children.items():
            line = proc.stdout.readline()
            if not line:
                raise died(mode)
            info[mode] = json.loads(line)

        def rate(side):
            mode, figure = side
            proc = children[mode]
            proc.stdin.write(figure + "\n")
            proc.stdin.flush()
            line = proc.stdout.readline()
            if not line:
                raise died(mode)
            return json.loads(line)["rate"]

        quotients = {name: [] for name in GUARD_PAIRS}
        for r in range(rounds):
            for name, (num, den) in GUARD_PAIRS.items():
                if r % 2:
                    d = rate(den)
                    n = rate(num)
                else:
                    n = rate(num)
                    d = rate(den)
                quotients[name].append(n / d)
    finally:
        for proc in children.values():
            if proc.stdin:
                proc.stdin.close()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for f in errs.values():
            f.close()
    return {"target": target or host_target(), "rounds": rounds, "children": info,
            "ratios": {k: statistics.median(v) for k, v in quotients.items()},
            "spread": {k: [min(v), max(v)] for k, v in quotients.items()}}


def _median_record(recs: list[dict]):
    """The element-wise median of records of the same shape (non-numbers from the first)."""
    first = recs[0]
    if isinstance(first, dict):
        return {k: _median_record([r[k] for r in recs]) for k in first}
    if isinstance(first, int) and not isinstance(first, bool):
        return statistics.median_low(recs)  # counts and sizes stay integers
    if isinstance(first, float):
        return statistics.median(recs)
    return first


def _stages_from_runs(runs: list[str]) -> dict:
    """Each run's stage wall times (timings.json) with the commit and CPU that made them."""
    out = {}
    for r in runs:
        run = Path(r)
        timings = json.loads((run / "timings.json").read_text())
        manifest = json.loads((run / "manifest.json").read_text()) if (run / "manifest.json").exists() else {}
        stages = manifest.get("stages", {})
        first = next(iter(stages.values()), {})
        machine = first.get("machine", {})
        prof = json.loads((run / "config.json").read_text()).get("profile")
        stage_s = {k: round(v, 1) for k, v in timings["stages"].items() if k not in timings.get("skipped", [])}
        apart = "grid" in stage_s and stage_s["grid"] < 1.0  # run with grid.bounds = [] (its grid run apart)
        if apart:
            del stage_s["grid"]
            grid = run / "robustness" / "summary.json"  # comfort-irl robustness records its own wall time
            if grid.exists() and "wall_s" in json.loads(grid.read_text()):
                stage_s["grid (comfort-irl robustness)"] = round(json.loads(grid.read_text())["wall_s"], 1)
        out[prof] = {"run": str(run), "source": "finished run", "commit": (first.get("code") or {}).get("commit", "")[:7],
                     "cpu": machine.get("cpu_model"), "mode": machine.get("mode"), "stages_s": stage_s, "grid_in_run": not apart,
                     "total_s": round(sum(stage_s.values()), 1)}
    return out


def _stages_rerun(profiles: list[str]) -> dict:
    import tempfile

    out = {}
    for prof in profiles:
        with tempfile.TemporaryDirectory(prefix="perf-") as tmp:
            cmd = [sys.executable, "-m", "comfort_irl.cli", "reproduce", "--profile", prof, "--out", f"{tmp}/run",
                   "--no-progress"]
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
            if proc.returncode != 0:
                raise RuntimeError(f"performance: reproduce --profile {prof} failed: {proc.stderr.strip()[-300:]}")
            out[prof] = {**_stages_from_runs([f"{tmp}/run"])[prof], "source": "timed here", "wall_s": time.perf_counter() - t0,
                         "peak_rss_mib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0}
    return out


def _script(name: str, args: list[str], mode: str = "portable", timeout: float = 1800) -> dict:
    try:
        data, peak, wall = _run_child([sys.executable, str(HERE / name), *args], _env(mode), timeout)
    except RuntimeError as exc:
        return {"not_measured": str(exc)}
    return {**data, "peak_rss_mib": peak, "wall_s_measured": wall}


def measure(args) -> dict:
    from comfort_irl import numerics
    from comfort_irl.provenance import version_at

    t0 = time.perf_counter()
    code = version_at(ROOT, "")  # the checkout's commit, and whether any tracked file differs from it
    out = {"schema": SCHEMA, "commit": (code["commit"] or "")[:7] or None, "dirty": code["dirty"], "date": time.strftime("%Y-%m-%d"), "cpu": numerics.cpu_model(),
           "cpu_count": os.cpu_count(), "versions": numerics.versions(), "quick": args.quick,
           "load_average_1min_start": os.getloadavg()[0]}
    out["kernels"] = kernels(args.quick, args.rounds)
    # the guard's references, per Numba code path: this host's, and x86-64-v3's forced here on an
    # AVX-512 host, so a CI machine with AVX2 only is compared with figures of its own path
    host = guard_measure(GUARD_ROUNDS)
    out["guard"] = {host["target"]: host}
    if host["target"] != "x86-64-v3":
        out["guard"]["x86-64-v3"] = guard_measure(GUARD_ROUNDS, target="x86-64-v3")
    out["ratios"] = host["ratios"]
    out["sim_work"] = measure_sim_work()
    out["ddpg_vs_sb3"] = _script("ddpg_experts.py", ["--throughput-only", "--rounds", "3"] if args.no_first_expert
                                 else ["--quick", "--rounds", "3"])
    torcs_dir = args.torcs_dir or str(Path.home() / ".cache" / "comfort-irl" / "torcs-ci" / "local")
    out["torcs"] = (_script("torcs.py", ["--dir", torcs_dir, "--steps", "2000", "--repeats", "2"], timeout=900)
                    if Path(torcs_dir).exists() else {"not_measured": f"no TORCS install at {torcs_dir} (make test-torcs builds one)"})
    out["stages"] = _stages_from_runs(args.stage_runs.split(",")) if args.stage_runs else _stages_rerun(args.profiles.split(","))
    out["load_average_1min_end"] = os.getloadavg()[0]
    out["wall_s"] = time.perf_counter() - t0
    return out


def measure_sim_work() -> dict:
    """``sim_work`` in a portable-mode child with an empty Numba cache, stamped with its commit and CPU."""
    import tempfile

    from comfort_irl import numerics
    from comfort_irl.provenance import version_at

    with tempfile.TemporaryDirectory(prefix="perf-ir-") as cache:
        data, _, wall = _run_child([sys.executable, str(Path(__file__)), "child", "--sim-work"],
                                   {**_env("portable"), "NUMBA_CACHE_DIR": cache}, 900)
    code = version_at(ROOT, "")
    return {**data, "commit": (code["commit"] or "")[:7] or None, "dirty": code["dirty"], "cpu": numerics.cpu_model(),
            "wall_s": wall}


def compare_ratios(want: dict, got: dict, tolerance: float) -> dict:
    """Per guard ratio: the committed value, the measured one, the floor (1 - tolerance) x
    committed, and whether the measured one is at or above it (a ratio may rise freely)."""
    missing = [n for n in GUARD_RATIOS if n not in want]
    if missing:
        raise SystemExit(f"performance guard: the committed summary has no ratio {', '.join(missing)}")
    return {n: {"committed": want[n], "measured": got[n], "floor": (1 - tolerance) * want[n],
                "ok": got[n] >= (1 - tolerance) * want[n]} for n in GUARD_RATIOS}


GUARD_ROUNDS = 15


def guard(args) -> int:
    """Measure the guard's ratios and compare them with the committed ones of this host's code
    path; where one is under its floor, measure every ratio once more (as many rounds again, the
    quotients of both kept) before failing: a phase of load that outlasts a measurement does not
    fail CI, a slowdown, which is in every block, still does."""
    ref = json.loads(Path(args.summary).read_text())
    if ref.get("schema") != SCHEMA:
        raise SystemExit(f"performance guard: {args.summary}: schema {ref.get('schema')!r}, expected {SCHEMA!r}")
    target = args.target or host_target()
    if target not in ref.get("guard", {}):
        raise SystemExit(f"performance guard: {args.summary}: field 'guard' has no reference for the code path {target!r} "
                         f"(has {sorted(ref.get('guard', {}))}); rerun make performance on such a machine")
    want = ref["guard"][target]["ratios"]
    g = guard_measure(args.rounds, plant=args.plant_slow_sim, target=args.target)
    rows = compare_ratios(want, g["ratios"], args.tolerance)
    tries = [g]
    if any(not r["ok"] for r in rows.values()):
        tries.append(guard_measure(args.rounds, plant=args.plant_slow_sim, target=args.target))
        got = {k: max(t["ratios"][k] for t in tries) for k in GUARD_PAIRS}  # the better of the two measurements
        rows = compare_ratios(want, got, args.tolerance)
    bad = [n for n, r in rows.items() if not r["ok"]]
    from comfort_irl.numerics import cpu_model

    print(json.dumps({"guard": "performance ratios", "reference_commit": ref.get("commit"), "reference_cpu": ref.get("cpu"),
                      "this_cpu": cpu_model(), "target": target, "measurements": len(tries),
                      "tolerance": args.tolerance, "ratios": rows, "failed": bad, "tries": tries}, indent=1))
    for n in bad:
        print(f"performance guard: {n} = {rows[n]['measured']:.4g}, more than {args.tolerance:.0%} below the committed "
              f"{want[n]:.4g} ({args.summary}, code path {target})", file=sys.stderr)
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd")
    c = sub.add_parser("child", help=argparse.SUPPRESS)
    c.add_argument("--quick", action="store_true")
    c.add_argument("--plant-slow-sim", action="store_true")
    c.add_argument("--serve", action="store_true")
    c.add_argument("--sim-work", action="store_true")
    sub.add_parser("guard-references", help="remeasure only the guard's references (both code paths) into the summary")
    w = sub.add_parser("sim-work", help="the simulator's FP work per car-step against its speed; --write stores it in the summary")
    w.add_argument("--write", action="store_true")
    g = sub.add_parser("guard", help="rerun a short measurement; fail where a ratio fell below the committed one")
    g.add_argument("--summary", default=str(SUMMARY))
    g.add_argument("--tolerance", type=float, default=0.2, help="allowed fall of a ratio (default 0.2: 20 %%)")
    g.add_argument("--rounds", type=int, default=GUARD_ROUNDS, help="rounds of paired blocks (default %(default)s)")
    g.add_argument("--target", choices=["x86-64-v3"], default=None,
                   help="force Numba's code path (default: this host's, as portable mode picks it)")
    g.add_argument("--plant-slow-sim", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true", help="shorter timed blocks of the kernels")
    ap.add_argument("--no-first-expert", action="store_true",
                    help="DDPG against SB3: throughput only, not the time to a first comfortable expert")
    ap.add_argument("--rounds", type=int, default=2, help="alternations of the two modes (default 2)")
    ap.add_argument("--stage-runs", default=None, help="RUN,RUN: read stage times from finished runs")
    ap.add_argument("--profiles", default="quick", help="profiles to time with reproduce when no --stage-runs")
    ap.add_argument("--torcs-dir", default=None, help="a TORCS install with our robot (default: make test-torcs's)")
    ap.add_argument("--write", action="store_true", help=f"store the result as {SUMMARY.relative_to(ROOT)}")
    args = ap.parse_args(argv)
    if args.cmd == "child":
        if args.sim_work:
            print(json.dumps(sim_work()))
        elif args.serve:
            serve_blocks(args.plant_slow_sim)
        else:
            print(json.dumps(child_kernels(args.quick, args.plant_slow_sim)))
        return 0
    if args.cmd == "guard":
        return guard(args)
    if args.cmd == "guard-references":
        s = json.loads(SUMMARY.read_text())
        host = guard_measure(GUARD_ROUNDS)
        s["guard"] = {host["target"]: host}
        if host["target"] != "x86-64-v3":
            s["guard"]["x86-64-v3"] = guard_measure(GUARD_ROUNDS, target="x86-64-v3")
        s["ratios"] = host["ratios"]
        from comfort_irl.io import atomic_write_text
        from comfort_irl.provenance import version_at

        code = version_at(ROOT, "")
        s["guard_measured_at"] = {"commit": (code["commit"] or "")[:7] or None, "dirty": code["dirty"],
                                  "load_average_1min": os.getloadavg()[0]}
        atomic_write_text(SUMMARY, json.dumps(s, indent=1) + "\n")
        print(json.dumps({k: s["guard"][k]["ratios"] for k in s["guard"]}, indent=1))
        return 0
    if args.cmd == "sim-work":
        work = measure_sim_work()
        if args.write:
            from comfort_irl.io import atomic_write_text

            s = json.loads(SUMMARY.read_text())
            s["sim_work"] = work
            atomic_write_text(SUMMARY, json.dumps(s, indent=1) + "\n")
        print(json.dumps(work, indent=1))
        return 0
    out = measure(args)
    text = json.dumps(out, indent=1) + "\n"
    if args.write:
        from comfort_irl.io import atomic_write_text

        atomic_write_text(SUMMARY, text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
