"""Wall time of a profile's first four paper stages (train-experts, generate, irl, train-shaped),
each source tree in a fresh run directory; prints one JSON object.

Issue 13's target is the paper profile's five paper stages <= 90 s on the 2-core machine (the
controls timed separately); the fifth, analyse (~3 s), needs the controls stage, so it is timed
by ``benchmarks/reproduce.py`` and not here. With ``--baseline-src`` the two trees take turns,
round by round (baseline, current, baseline, ...), so both see the same machine state. The
digests of the expert and shaped policies' weights show whether two trees trained the same
networks (bit for bit).

  git archive <commit> src | tar -x -C /tmp/base
  python benchmarks/paper_stages.py --baseline-src /tmp/base/src --rounds 2

Each run is a subprocess with that tree's ``src`` first on PYTHONPATH; its Numba cache is
whatever that tree has (run once before timing: CI and a fresh clone start cold, see
docs/decisions.md).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STAGES = ("train-experts", "generate", "irl", "train-shaped")


def _child(run: str, profile: str) -> None:
    from comfort_irl.pipeline.config import load_pipeline_config, save_run_config
    from comfort_irl.jobs.manifest import run_stages
    from comfort_irl.pipeline.stages import pipeline_stages

    cfg = load_pipeline_config(profile)
    Path(run).mkdir(parents=True)
    save_run_config(Path(run), cfg)
    report = run_stages(Path(run), pipeline_stages(cfg, progress=False, only=STAGES), log=lambda s: None)
    print(json.dumps({k: v["wall_s"] for k, v in report.items()}))


def _warm() -> None:
    """Compile (or load from Numba's cache) what the stages compile: both learners, the env, a
    short training run and a course rollout."""
    import dataclasses

    from comfort_irl.agents.ddpg import train_ddpg
    from comfort_irl.agents.learner import Learner
    from comfort_irl.pipeline.experts import ExpertSearchConfig
    from comfort_irl.pipeline.shaped import ShapedConfig
    from comfort_irl.rollout import rollout_course

    Learner(ShapedConfig().ddpg, 31, 1)
    e = ExpertSearchConfig()
    policy, _ = train_ddpg(e.env, dataclasses.replace(e.ddpg, total_env_steps=1200, eval_interval=0), seed=0, progress=False)
    rollout_course(policy, e.env, num_cars=1, seed=0)


def _digest(run: Path, pattern: str) -> str:
    h = hashlib.sha256()
    for p in sorted(run.glob(pattern)):
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _children_cpu() -> float:
    """User + system CPU seconds of this process's finished children and theirs (the stages'
    worker processes are joined, so they count): less sensitive to other load than wall time."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _once(src: str, profile: str, keep: Path | None) -> dict:
    run = Path(tempfile.mkdtemp(prefix="paper-stages-")) / "run"
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    t0, cpu0 = time.perf_counter(), _children_cpu()
    out = subprocess.run([sys.executable, __file__, "--child", str(run), "--profile", profile], env=env,
                         capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    if out.returncode != 0:
        raise RuntimeError(f"stages failed for {src}:\n{out.stderr[-3000:]}")
    stages = json.loads(out.stdout.strip().splitlines()[-1])
    rec = {"stage_wall_s": {k: round(v, 1) for k, v in stages.items()}, "four_stages_s": round(sum(stages.values()), 1),
           "process_wall_s": round(wall, 1), "process_cpu_s": round(cpu, 1),
           "experts_digest": _digest(run, "experts/expert_*.safetensors"),
           "shaped_digest": _digest(run, "shaped/policy_*.safetensors"),
           "shaped_train_wall_s": {p.stem: json.loads(p.read_text())["metrics"]["train_wall_s"]
                                   for p in sorted((run / "shaped").glob("seed*.json"))},
           "load_after": os.getloadavg()[0]}
    if keep is not None:
        dst = keep / f"{Path(src).parent.name}-{time.strftime('%H%M%S')}"
        shutil.copytree(run, dst)
        rec["kept"] = str(dst)
    shutil.rmtree(run.parent)
    return rec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--baseline-src", help="the src directory of another checkout to compare with")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--keep", default=None, help="copy every run directory under this folder")
    ap.add_argument("--warm", action="store_true", help="first fill each tree's Numba cache (untimed)")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child == "warm":
        _warm()
        return
    if args.child:
        _child(args.child, args.profile)
        return
    load_before = os.getloadavg()[0]
    here = str(Path(__file__).resolve().parents[1] / "src")
    sides = {"baseline": args.baseline_src} if args.baseline_src else {}
    sides["current"] = here
    keep = Path(args.keep) if args.keep else None
    if args.warm:
        for src in sides.values():
            env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
            subprocess.run([sys.executable, __file__, "--child", "warm"], env=env, check=True, capture_output=True)
    runs: dict[str, list[dict]] = {k: [] for k in sides}
    for _ in range(args.rounds):
        for k, src in sides.items():
            runs[k].append(_once(src, args.profile, keep))
    result = {"profile": args.profile, "stages": list(STAGES), "srcs": sides, "load_before": load_before,
              "load_after": os.getloadavg()[0], "runs": runs,
              "median_four_stages_s": {k: statistics.median(r["four_stages_s"] for r in v) for k, v in runs.items()}}
    result["median_process_cpu_s"] = {k: statistics.median(r["process_cpu_s"] for r in v) for k, v in runs.items()}
    if "baseline" in runs:
        result["median_ratio_current_over_baseline"] = statistics.median(
            c["four_stages_s"] / b["four_stages_s"] for c, b in zip(runs["current"], runs["baseline"]))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
