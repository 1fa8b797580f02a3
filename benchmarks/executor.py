"""The executors' overhead: the paper profile's shaped stage plus controls, local pool against Ray
on the same cores, and an estimate of the wall time on N nodes from the measured per-job times.

For each executor the run's shaped and controls cells are trained again from nothing, in a copy
of the run (experts, datasets and reward model kept), with ``comfort-irl train-shaped`` and
``comfort-irl controls``'s stage functions; the cells' metrics must be equal across executors
(and to the run's own cells when the code that trained them is unchanged). Prints one JSON object.

    python benchmarks/executor.py --run /tmp/paper-copy [--executors local,ray] [--nodes 1,2,4,8,16]

Without ``--ray-address`` (or RAY_ADDRESS) Ray starts an instance on this machine with its cores,
stopped at the end. The estimate for N nodes of C cores: each stage's jobs (its measured
training wall times plus the warm per-job dispatch time of trivial jobs, longest first) onto N·C
slots, the stages one after the other (controls reuse the shaped cells). On a shared machine the
two executors' stage wall times differ mostly by the other load on it: the dispatch times are the
overhead measurement.
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
import shutil
import sys
import time
from pathlib import Path

VOLATILE = ("train_wall_s", "selected_wall_s")  # wall times differ run to run; everything else must be equal


def _fresh_copy(run: Path, dst: Path) -> Path:
    """``run`` without its shaped, controls and analyse outputs (the manifest forgets those stages)."""
    from comfort_irl.io import read_json, write_json

    if dst.exists():
        shutil.rmtree(dst)
    skip = {"shaped", "controls", "bench_cells", "experiments", "sweep", "attempts"}
    dst.mkdir(parents=True)
    for p in run.iterdir():
        if p.name in skip:
            continue
        (shutil.copytree if p.is_dir() else shutil.copy2)(p, dst / p.name)
    man = read_json(dst / "manifest.json")
    for name in ("train-shaped", "controls", "analyse"):
        man["stages"].pop(name, None)
    write_json(dst / "manifest.json", man)
    return dst


def _cells(folder: Path) -> dict[str, dict]:
    from comfort_irl.io import read_json

    out = {}
    for p in sorted(folder.glob("*.json")):
        if p.name == "summary.json" or p.name.startswith(("checkpoint_", "policy_")) or p.name.endswith(".selected.json"):
            continue
        rec = read_json(p)
        if "cell_key" in rec:
            out[p.stem] = {k: v for k, v in rec["metrics"].items() if k not in VOLATILE}
    return out


def _cell_times(folder: Path) -> dict[str, dict]:
    from comfort_irl.io import read_json

    out = {}
    for p in sorted(folder.glob("*seed*.json")):
        if p.name.startswith(("checkpoint_", "policy_")) or ".selected" in p.name:
            continue
        rec = read_json(p)
        if "cell_key" in rec:
            out[p.stem] = rec["metrics"]
    return out


def _makespan(durations: list[float], slots: int) -> float:
    """Longest-processing-time-first list schedule of ``durations`` on ``slots`` workers."""
    load = [0.0] * max(1, slots)
    heapq.heapify(load)
    for d in sorted(durations, reverse=True):
        heapq.heappush(load, heapq.heappop(load) + d)
    return max(load)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, help="a complete paper-profile run (read only; copies go to --work)")
    ap.add_argument("--work", default=None, help="folder for the copies (default: RUN.bench-executor beside it)")
    ap.add_argument("--executors", default="local,ray")
    ap.add_argument("--ray-address", default=None)
    ap.add_argument("--nodes", default="1,2,4,8,16")
    ap.add_argument("--cores-per-node", type=int, default=0, help="default: this machine's")
    ap.add_argument("--dispatch-jobs", type=int, default=40, help="trivial jobs timed per executor (dispatch overhead)")
    ap.add_argument("--skip-stages", action="store_true", help="only the dispatch overhead, no training")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="a smaller measurement, e.g. --set 'controls.rewards=[\"learned\",\"permuted\"]'")
    args = ap.parse_args()

    from comfort_irl.pipeline.config import load_run_config
    from comfort_irl.jobs.executor import cpu_count, make_executor
    from comfort_irl.jobs.manifest import run_stages
    from comfort_irl.pipeline.stages import pipeline_stages

    run = Path(args.run).resolve()
    work = Path(args.work) if args.work else run.with_name(run.name + ".bench-executor")
    cfg = load_run_config(run)
    if args.overrides:
        from comfort_irl.config import apply_overrides, parse_overrides, to_dict
        from comfort_irl.pipeline.config import pipeline_config_from_data

        data = to_dict(cfg)
        data["experts"].pop("env", None)
        cfg = pipeline_config_from_data(apply_overrides(data, parse_overrides(args.overrides)), source="--set")
    reference = {**{f"shaped/{k}": v for k, v in _cells(run / "shaped").items()},
                 **{f"controls/{k}": v for k, v in _cells(run / "controls").items()}}
    out: dict = {"run": str(run), "profile": cfg.profile, "overrides": args.overrides, "cores": cpu_count(), "executors": {}}
    cells: dict[str, dict] = {}
    dispatch = {}
    for name in args.executors.split(","):
        ex = make_executor(name, address=args.ray_address if name == "ray" else None)
        try:
            slots = ex.slots()
            times = []
            for _ in range(2):  # cold (workers start, import), then warm
                t0 = time.perf_counter()
                assert ex.map(math.factorial, [12] * args.dispatch_jobs) == [479001600] * args.dispatch_jobs
                times.append(time.perf_counter() - t0)
            dispatch[name] = {"jobs": args.dispatch_jobs, "slots": slots, "cold_s": round(times[0], 3),
                              "warm_s": round(times[1], 3), "warm_per_job_s": round(times[1] / args.dispatch_jobs, 4)}
            if args.skip_stages:
                continue
            dst = _fresh_copy(run, work / name)
            t0 = time.perf_counter()
            stages = [s for s in pipeline_stages(cfg, progress=False, executor=ex)
                      if s.name in ("train-experts", "generate", "irl", "train-shaped", "controls")]
            rep = run_stages(dst, stages, targets=["train-shaped", "controls"],
                             log=lambda line: print(f"[{name}] {line}", file=sys.stderr, flush=True))
            total = time.perf_counter() - t0
        finally:
            ex.close()
        from comfort_irl.io import read_json

        job_s = {"train-shaped": [], "controls": []}
        for p in sorted((dst / "shaped").glob("seed*.json")):
            job_s["train-shaped"].append(read_json(p)["metrics"]["train_wall_s"])
        shaped_tags = {p.stem for p in (dst / "shaped").glob("seed*.json")}
        for p in sorted((dst / "controls").glob("*_seed*.json")):
            if p.name.startswith(("checkpoint_", "policy_")):
                continue
            rec = read_json(p)
            if "cell_key" not in rec:
                continue
            reused = p.stem.startswith("learned_constrained_") and p.stem.split("_")[-1] in shaped_tags
            if not reused:
                job_s["controls"].append(rec["metrics"]["train_wall_s"])
        cells[name] = {**{f"shaped/{k}": v for k, v in _cells(dst / "shaped").items()},
                       **{f"controls/{k}": v for k, v in _cells(dst / "controls").items()}}
        out["executors"][name] = {"slots": slots, "wall_s": round(total, 1),
                                  "stages_wall_s": {k: round(v["wall_s"] or 0.0, 1) for k, v in rep.items()
                                                    if k in ("train-shaped", "controls")},
                                  "jobs": {k: len(v) for k, v in job_s.items()},
                                  "job_train_wall_s": {k: [round(x, 1) for x in v] for k, v in job_s.items()}}
    out["dispatch"] = dispatch
    if args.skip_stages:
        print(json.dumps(out, indent=2))
        return
    names = list(cells)
    out["equal_metrics"] = {f"{a}=={b}": cells[a] == cells[b] for a, b in zip(names, names[1:])}
    common = {k: v for k, v in cells[names[0]].items() if k in reference}
    out["equal_to_run"] = {"compared": len(common), "equal": all(reference[k] == v for k, v in common.items()),
                           "differ": sorted(k for k, v in common.items() if reference[k] != v)}
    if "local" in out["executors"] and "ray" in out["executors"]:
        lo, ra = out["executors"]["local"]["wall_s"], out["executors"]["ray"]["wall_s"]
        out["ray_over_local"] = round(ra / lo, 3)
    base = out["executors"].get("local") or next(iter(out["executors"].values()))
    cores = args.cores_per_node or cpu_count()
    per_job = dispatch.get("ray", dispatch.get("local", {})).get("warm_per_job_s", 0.0)

    def estimate(jobs: dict[str, list[float]], n: int) -> float:
        return sum(_makespan([t + per_job for t in jobs[st]], n * cores) for st in jobs)

    est = {}
    for n in (int(x) for x in args.nodes.split(",")):
        est[str(n)] = round(estimate({st: base["job_train_wall_s"][st] for st in ("train-shaped", "controls")}, n), 1)
    longest = sum(max(base["job_train_wall_s"][st] or [0.0]) for st in ("train-shaped", "controls"))
    recorded = {"train-shaped": [v["train_wall_s"] for v in _cell_times(run / "shaped").values()],
                "controls": [v["train_wall_s"] for k, v in _cell_times(run / "controls").items()
                             if not (k.startswith("learned_constrained_") and k.split("_")[-1] in _cell_times(run / "shaped"))]}
    est_run = {str(n): round(estimate(recorded, n), 1) for n in (int(x) for x in args.nodes.split(","))}
    out["estimate_nodes_wall_s_full_run"] = {
        "jobs": {k: len(v) for k, v in recorded.items()}, "job_train_wall_s_sum": round(sum(map(sum, recorded.values())), 1),
        "by_nodes": est_run, "floor_longest_jobs_s": round(sum(max(v or [0.0]) for v in recorded.values()), 1),
        "source": "the per-job training wall times recorded in RUN's own shaped and controls cells"}
    out["estimate_nodes_wall_s"] = {"cores_per_node": cores, "by_nodes": est, "floor_longest_jobs_s": round(longest, 1),
                                    "method": "LPT schedule of the measured per-job training wall times plus the warm "
                                              "per-job dispatch time on nodes x cores slots, shaped stage then controls"}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
