"""Benchmark of the DDPG update in the shaped-reward stage's configuration; prints one JSON object.

The configuration is ``pipeline.shaped``'s DDPGConfig: 64x64 ReLU networks, batch 256, CAPS
λ_T = 300, λ_S = 1000 with σ = 1.0 on the range finders, the mirror actor, 31 sensors, one action.

  * updates/s: ``Learner.update_sampled`` on a filled replay buffer, one update per call (as in
    training), one torch thread;
  * with ``--env-steps N``: env steps/s of ``train_ddpg`` on ``EnvConfig()`` with the env's own
    reward for N env steps (no evaluations, no checkpoints; warm-up included).

Each source tree runs in its own worker process (started once, so imports and compilation are
not timed); with ``--baseline-src`` the two workers take turns, round by round (baseline,
current, baseline, ...), so both see the same machine state, and the ratio reported is the
median of the per-round ratios. To compare with an older commit:

  git archive <commit> src | tar -x -C /tmp/base
  python benchmarks/shaped_update.py --baseline-src /tmp/base/src --env-steps 20000

Run it with this checkout's ``src`` importable (the editable install or PYTHONPATH=src).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path


def _shaped_config():
    from comfort_irl.pipeline.shaped import ShapedConfig

    return ShapedConfig().ddpg


def _path_name(learner) -> str:
    """Which update implementation ``learner`` runs (this tree's names, or an older tree's)."""
    if hasattr(learner, "compiled"):
        return "compiled" if learner.compiled else "autograd"
    if getattr(learner, "fast", False):
        return "compiled" if getattr(learner, "use_numba", False) else "fused torch"
    return "manual" if getattr(learner, "manual", False) else "autograd"


class _Worker:
    """The update benchmark's state inside a worker process (one source tree)."""

    def __init__(self):
        import numpy as np
        import torch

        from comfort_irl.agents.learner import Learner
        from comfort_irl.agents.replay import ReplayBuffer

        torch.set_num_threads(1)
        self.cfg = _shaped_config()
        rng = np.random.default_rng(0)
        n, D = 50_000, 31
        self.buf = ReplayBuffer(n, D, 1)
        self.buf.add(rng.standard_normal((n, D)), rng.uniform(-1, 1, (n, 1)), rng.standard_normal(n),
                     rng.standard_normal((n, D)), (rng.random(n) < 0.01).astype(np.float32))
        torch.manual_seed(0)
        self.learner = Learner(self.cfg, D, 1)
        self.gen = torch.Generator().manual_seed(1)
        self.updates(50)

    def updates(self, n: int) -> float:
        lrn, buf, gen, B = self.learner, self.buf, self.gen, self.cfg.batch_size
        t0 = time.perf_counter()
        for _ in range(n):
            lrn.update_sampled(buf, gen, B)
        return n / (time.perf_counter() - t0)

    def train(self, env_steps: int) -> dict:
        from comfort_irl.agents.ddpg import train_ddpg
        from comfort_irl.sim.env import EnvConfig

        cfg = dataclasses.replace(self.cfg, total_env_steps=env_steps, eval_interval=0, checkpoint_interval=10**9,
                                  time_budget_s=0.0)
        t0 = time.perf_counter()
        _, hist = train_ddpg(EnvConfig(), cfg, seed=0, progress=False)
        wall = time.perf_counter() - t0
        s = hist.summary
        return {"env_steps": s["env_steps"], "updates": s["updates"], "wall_s": wall, "env_steps_per_s": s["env_steps"] / wall}


def _worker_main() -> None:
    w = _Worker()
    print(json.dumps({"ready": True, "path": _path_name(w.learner), "src": str(Path(sys.modules["comfort_irl"].__file__).parent)}),
          flush=True)
    for line in sys.stdin:
        cmd, arg = line.split()
        out = {"updates_per_s": w.updates(int(arg))} if cmd == "updates" else w.train(int(arg))
        print(json.dumps(out), flush=True)


class _Client:
    def __init__(self, src: str):
        env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
        self.proc = subprocess.Popen([sys.executable, __file__, "--worker"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     text=True, env=env)
        self.info = self._read()

    def _read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("benchmark worker exited")
        return json.loads(line)

    def ask(self, cmd: str, n: int) -> dict:
        self.proc.stdin.write(f"{cmd} {n}\n")
        self.proc.stdin.flush()
        return self._read()

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()


def _summary(rounds: dict[str, list[float]]) -> dict:
    out = {k: {"median": statistics.median(v), "rounds": [round(x, 1) for x in v]} for k, v in rounds.items()}
    if "baseline" in rounds:
        ratios = [c / b for c, b in zip(rounds["current"], rounds["baseline"])]
        out["ratio_current_over_baseline"] = {"median": statistics.median(ratios), "rounds": [round(r, 3) for r in ratios]}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline-src", help="the src directory of another checkout to compare with")
    ap.add_argument("--rounds", type=int, default=7, help="interleaved rounds of the update benchmark")
    ap.add_argument("--updates", type=int, default=400, help="updates per round")
    ap.add_argument("--env-steps", type=int, default=0, help="env steps per train_ddpg run (0: skip)")
    ap.add_argument("--train-rounds", type=int, default=3, help="interleaved train_ddpg rounds")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        _worker_main()
        return
    here = str(Path(__file__).resolve().parents[1] / "src")
    sides = {"baseline": args.baseline_src} if args.baseline_src else {}
    sides["current"] = here
    clients = {k: _Client(v) for k, v in sides.items()}
    try:
        ups: dict[str, list[float]] = {k: [] for k in clients}
        for _ in range(args.rounds):
            for k, c in clients.items():
                ups[k].append(c.ask("updates", args.updates)["updates_per_s"])
        result = {
            "config": "pipeline.shaped ShapedConfig().ddpg: 64x64 relu, batch 256, CAPS 300/1000, sigma_range 1.0, mirror actor; "
                      "31 obs, 1 action; 1 torch thread",
            "paths": {k: c.info["path"] for k, c in clients.items()},
            "srcs": {k: c.info["src"] for k, c in clients.items()},
            "updates_per_round": args.updates,
            "updates_per_s": _summary(ups),
        }
        if args.env_steps > 0:
            eps: dict[str, list[float]] = {k: [] for k in clients}
            runs: dict[str, list[dict]] = {k: [] for k in clients}
            for _ in range(args.train_rounds):
                for k, c in clients.items():
                    r = c.ask("train", args.env_steps)
                    eps[k].append(r["env_steps_per_s"])
                    runs[k].append(r)
            result["train_ddpg"] = {"env": "EnvConfig(), env reward, no evaluations", "env_steps": args.env_steps,
                                    "env_steps_per_s": _summary(eps),
                                    "updates": {k: v[0]["updates"] for k, v in runs.items()}}
    finally:
        for c in clients.values():
            c.close()
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
