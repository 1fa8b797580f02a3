"""Portable numerics (``comfort_irl.numerics``): per-seed digests of a paper-profile run, their
comparison on another machine, the cost of pinning, and a small probe of every numerical kernel.

    python benchmarks/portable_numerics.py record  --out runs/portable   # run the paper profile, write the digests
    python benchmarks/portable_numerics.py compare --out runs/portable   # rerun it here, compare with the committed ones
    python benchmarks/portable_numerics.py compare --run RUN             # compare a finished run (no rerun)
    python benchmarks/portable_numerics.py cost --rounds 1               # the profile in both modes: wall, CPU, ratio
    python benchmarks/portable_numerics.py cost-fixed --runs N,P         # the same fixed work in both modes
    python benchmarks/portable_numerics.py probe                         # kernel digests for a cross-CPU check

Digests are SHA-256 of each network's tensors (names, dtypes, shapes, bytes, in name order): the
accepted experts, the reward model, every shaped seed's and controls cell's policy; beside them
the comfort numbers each policy was judged by (max |a_y| physical and proxy, finished, comfortable,
the env steps it was selected after). The committed file, ``benchmarks/digests/paper_portable.json``,
names the CPU that made it. ``compare`` prints one JSON object: which digests and numbers match,
and exits 1 when any differs. ``probe`` needs no run (a few seconds natively): the simulator's
rollout, DDPG's compiled update, the IRL networks' training and torch's BLAS, each as a digest;
run it on two CPUs (or under ``qemu-x86_64 -cpu Haswell``, an emulated Intel AVX2 CPU) and
compare the lines. Each command runs the pipeline in subprocesses with ``COMFORT_IRL_NUMERICS``
set, so the mode is applied before any library loads.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DIGESTS = HERE / "digests" / "paper_portable.json"
METRICS = ("max_lat_acc_g", "max_lat_acc_proxy_g", "success", "passed", "selected_env_steps")


def _tensor_digest(stem: Path) -> str:
    from comfort_irl.io import load_model

    arrays, _ = load_model(stem)
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = arrays[name]
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def _numbers(metrics: dict) -> dict:
    return {k: metrics[k] for k in METRICS if k in metrics}


def run_digests(run: Path) -> dict:
    """The digests and comfort numbers of a finished run, by artifact."""
    out: dict = {"experts": {}, "reward_model": None, "shaped": {}, "controls": {}}
    for p in sorted((run / "experts").glob("expert_*.safetensors")):
        out["experts"][p.stem] = _tensor_digest(p.with_suffix(""))
    if (run / "irl" / "reward_model.safetensors").exists():
        out["reward_model"] = _tensor_digest(run / "irl" / "reward_model")
    for folder, key in (("shaped", "shaped"), ("controls", "controls")):
        for rec in sorted((run / folder).glob("*.json")):
            if rec.stem == "summary" or not (run / folder / f"policy_{rec.stem}.safetensors").exists():
                continue
            metrics = json.loads(rec.read_text())["metrics"]
            out[key][rec.stem] = {"policy": _tensor_digest(run / folder / f"policy_{rec.stem}"), **_numbers(metrics)}
    return out


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _reproduce(out: Path, mode: str, profile: str, overrides: list[str]) -> dict:
    """``comfort-irl reproduce`` in a subprocess in ``mode``: wall and CPU seconds."""
    if out.exists():
        shutil.rmtree(out)
    cmd = [sys.executable, "-m", "comfort_irl.cli", "reproduce", "--profile", profile, "--out", str(out),
           "--no-progress", *[a for o in overrides for a in ("--set", o)]]
    env = {**os.environ, "COMFORT_IRL_NUMERICS": mode}
    t0, c0 = time.perf_counter(), _children_cpu()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"portable_numerics: reproduce ({mode}) failed: {proc.stderr.strip().splitlines()[-1:]}")
    return {"wall_s": round(time.perf_counter() - t0, 1), "cpu_s": round(_children_cpu() - c0, 1)}


def _machine(mode: str) -> dict:
    out = subprocess.run([sys.executable, "-c", "import json, comfort_irl.numerics as n; print(json.dumps(n.state()))"],
                         env={**os.environ, "COMFORT_IRL_NUMERICS": mode}, capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def _commit() -> str | None:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def _diff(want: dict, got: dict, path: str = "") -> list[str]:
    """Every leaf where ``got`` differs from ``want`` (missing ones included), as 'path: want != got'."""
    if isinstance(want, dict) and isinstance(got, dict):
        return [d for k in sorted(set(want) | set(got)) for d in _diff(want.get(k), got.get(k), f"{path}/{k}")]
    return [] if want == got else [f"{path}: {want!r} != {got!r}"]


def _run_commit(run: Path) -> str | None:
    """The commit of the code that made ``run`` (its manifest), not the checkout's HEAD now."""
    path = run / "manifest.json"
    stages = json.loads(path.read_text()).get("stages", {}) if path.exists() else {}
    commit = next((e.get("code", {}).get("commit") for e in stages.values() if e.get("code")), None)
    return commit[:7] if commit else None


def cmd_record(args) -> int:
    timing = None if args.run else _reproduce(Path(args.out), "portable", args.profile, args.set)
    run = Path(args.run or args.out)
    rec = {"profile": args.profile, "overrides": args.set, "commit": _run_commit(run), "numerics": _machine("portable"),
           "reproduce": timing, "digests": run_digests(run)}
    DIGESTS.parent.mkdir(parents=True, exist_ok=True)
    DIGESTS.write_text(json.dumps(rec, indent=1) + "\n")
    print(json.dumps({"written": str(DIGESTS), "cpu_model": rec["numerics"]["cpu_model"], "reproduce": timing}))
    return 0


def cmd_compare(args) -> int:
    ref = json.loads(DIGESTS.read_text())
    if args.run:
        run, timing = Path(args.run), None
    else:
        run = Path(args.out)
        timing = _reproduce(run, "portable", ref["profile"], ref["overrides"])
    got = run_digests(run)
    diffs = _diff(ref["digests"], got)
    counts = {k: len(v) for k, v in got.items() if isinstance(v, dict)}
    print(json.dumps({"reference_cpu": ref["numerics"]["cpu_model"], "reference_commit": ref["commit"],
                      "this_cpu": _machine("portable")["cpu_model"], "this_commit": _commit(), "reproduce": timing,
                      "artifacts": counts, "differences": len(diffs), "first_differences": diffs[:20],
                      "same": not diffs}, indent=1))
    return 0 if not diffs else 1


def cmd_cost(args) -> int:
    rounds: dict[str, list] = {"native": [], "portable": []}
    for i in range(args.rounds):
        for mode in ("native", "portable"):  # alternate, so both see the same machine state
            rounds[mode].append(_reproduce(Path(args.out) / f"{mode}{i}", mode, args.profile, args.set))
    med = lambda xs: sorted(xs)[len(xs) // 2]  # noqa: E731
    res = {"profile": args.profile, "cpu": _machine("native"), "rounds": rounds}
    for k in ("wall_s", "cpu_s"):
        res[f"median_{k}"] = {m: med([r[k] for r in v]) for m, v in rounds.items()}
        res[f"ratio_{k}_portable_over_native"] = round(res[f"median_{k}"]["portable"] / res[f"median_{k}"]["native"], 3)
    res["same_bits_both_modes"] = run_digests(Path(args.out) / "native0") == run_digests(Path(args.out) / "portable0")
    print(json.dumps(res, indent=1))
    return 0


def probe() -> dict:
    """Digests of each numerical kernel on a few seconds of work (this process's mode)."""
    import dataclasses

    from comfort_irl import numerics  # first: its pins must be in place before NumPy loads

    import numpy as np
    import torch
    from comfort_irl.agents.ddpg import train_ddpg
    from comfort_irl.irl import IRLConfig, train_logreg_irl
    from comfort_irl.pipeline.experts import ExpertSearchConfig
    from comfort_irl.rollout import rollout_course
    from comfort_irl.sim.env import ZCourseVectorEnv

    h = lambda *arrs: hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in arrs)).hexdigest()[:16]  # noqa: E731
    out = {"numerics": numerics.state()}
    venv = ZCourseVectorEnv(num_envs=4)
    obs, _ = venv.reset(seed=0)
    rng, frames = np.random.default_rng(0), [obs]
    for _ in range(200):
        obs, *_ = venv.step(rng.uniform(-0.05, 0.05, (4, 1)).astype(np.float32))
        frames.append(obs)
    venv.close()
    out["sim_vector_env"] = h(*frames)
    g = torch.Generator().manual_seed(0)
    a, b = torch.randn(256, 64, generator=g), torch.randn(64, 64, generator=g)
    torch.set_num_threads(1)
    out["torch_mm_tanh"] = h((a @ b).numpy(), torch.tanh(a @ b).numpy())
    out["numpy_matmul_exp"] = h(a.numpy() @ b.numpy(), np.exp(a.numpy() / 8), np.tanh(a.numpy()))
    e = ExpertSearchConfig()
    policy, _ = train_ddpg(e.env, dataclasses.replace(e.ddpg, total_env_steps=3000, eval_interval=0), seed=0,
                           progress=False)
    out["ddpg_weights"] = h(*[p.detach().numpy() for p in policy.actor.parameters()])
    traj = rollout_course(policy, e.env, num_cars=1, seed=0)[0]
    out["ddpg_course_run"] = h(traj.lat_acc_g, traj.actions)
    x = np.random.default_rng(1).normal(size=(4, 2000, 31)).astype(np.float32)
    model, _ = train_logreg_irl(x[0], x[1], x[2] * 1.5, x[3], IRLConfig(max_epochs=2, batch_size=1024), progress=False)
    out["irl_reward"] = h(model.shaped_reward(x[0][:200], x[1][:200]))
    return out


def cmd_cost_fixed(args) -> int:
    """The same work in both modes: controls cells (learned and ``kai`` rewards, both trainers)
    trained for a fixed budget with no stop (``controls_grid.py --patience -1``), one worker,
    modes alternated for ``--rounds``. The whole profile's wall time also counts how long each
    mode's policies trained before the first-finish stop, which differs between them; this
    counts only what a step costs. ``--runs NATIVE_RUN,PORTABLE_RUN``: finished paper runs of
    each mode (their reward models)."""
    runs = dict(zip(("native", "portable"), args.runs.split(",")))
    rounds: dict[str, list] = {"native": [], "portable": []}
    for i in range(args.rounds):
        for mode in ("native", "portable"):
            out = Path(runs[mode]) / "bench_cells" / f"cost_fixed_{i}"
            if out.exists():
                shutil.rmtree(out)
            cmd = [sys.executable, str(HERE / "controls_grid.py"), "--run", runs[mode], "--rewards", "learned,kai",
                   "--trainers", "constrained,plain", "--seeds", "900", "--patience", "-1", "--workers", "1",
                   "--set", f"total_env_steps={args.steps}", "--out", str(out)]
            t0, c0 = time.perf_counter(), _children_cpu()
            proc = subprocess.run(cmd, env={**os.environ, "COMFORT_IRL_NUMERICS": mode}, capture_output=True, text=True)
            if proc.returncode != 0:
                raise SystemExit(f"portable_numerics: controls_grid ({mode}) failed: {proc.stderr.strip().splitlines()[-1:]}")
            res = json.loads(proc.stdout)
            cells = {f"{c['reward']}_{c['trainer']}": sum(x["train_wall_s"] for x in c["cells"]) for c in res["conditions"]}
            steps = sum(x["env_steps"] for c in res["conditions"] for x in c["cells"])
            rounds[mode].append({"wall_s": round(time.perf_counter() - t0, 1), "cpu_s": round(_children_cpu() - c0, 1),
                                 "env_steps": steps, "train_wall_s": {k: round(v, 2) for k, v in cells.items()}})
    med = lambda xs: sorted(xs)[len(xs) // 2]  # noqa: E731
    out = {"steps_per_cell": args.steps, "cpu": _machine("native")["cpu_model"], "rounds": rounds}
    cells = sorted(rounds["native"][0]["train_wall_s"])
    out["ratio_train_wall_portable_over_native"] = {
        c: round(med([r["train_wall_s"][c] for r in rounds["portable"]]) / med([r["train_wall_s"][c] for r in rounds["native"]]), 3)
        for c in cells}
    for k in ("wall_s", "cpu_s"):
        out[f"ratio_{k}_portable_over_native"] = round(med([r[k] for r in rounds["portable"]]) / med([r[k] for r in rounds["native"]]), 3)
    print(json.dumps(out, indent=1))
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("record", "compare", "cost"):
        p = sub.add_parser(name)
        p.add_argument("--out", default=f"runs/portable-{name}", help="run directory (or folder of them, cost)")
        p.add_argument("--profile", default="paper")
        p.add_argument("--set", action="append", default=[], help="an override, as comfort-irl's --set")
        if name in ("record", "compare"):
            p.add_argument("--run", default=None, help="a finished portable run to digest instead of running one")
        if name == "cost":
            p.add_argument("--rounds", type=int, default=1)
    p = sub.add_parser("cost-fixed")
    p.add_argument("--runs", required=True, help="NATIVE_RUN,PORTABLE_RUN: finished paper runs of each mode")
    p.add_argument("--steps", type=int, default=20000, help="env steps per cell")
    p.add_argument("--rounds", type=int, default=2)
    sub.add_parser("probe")
    args = ap.parse_args()
    if args.cmd == "probe":
        print(json.dumps(probe()))
        return 0
    return {"record": cmd_record, "compare": cmd_compare, "cost": cmd_cost, "cost-fixed": cmd_cost_fixed}[args.cmd](args)


if __name__ == "__main__":
    raise SystemExit(main())
