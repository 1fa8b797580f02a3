"""Choose the history profile's state and baseline noise on tuning seeds only (issue 22).

Each candidate is the history profile with a few settings changed (``--set`` overrides): its own
run (experts, datasets, LogReg-IRL), then the learned reward under the plain trainer with the
oracle-free first-finish stop on the tuning seeds (default 900-909, which no reported table uses),
and the reward check (Spearman ρ of the learned cost with |a_y|, no RL). Prints JSON: per
candidate the comfort count, medians, the held-out ρ and the wall time. What was chosen and why:
docs/decisions.md, "Choosing the history profile on tuning seeds (900–909)".

    python benchmarks/history_tuning.py --out runs/tune [--only NAME,NAME] [--seeds 900,...]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

CANDIDATES: dict[str, list[str]] = {
    # the paper's state and white ±0.2 baselines, on the plain trainer: the reference point
    "k1_white": ["env.frames=1", "generate.baseline_noise=0.2", "generate.baseline_noise_process=white"],
    "k1_hold": ["env.frames=1"],
    "k2_delta_hold": ["env.frames=2", "env.frame_encoding=delta"],
    "k2_stack_hold": ["env.frames=2", "env.frame_encoding=stack"],
    "k3_delta_hold": ["env.frames=3", "env.frame_encoding=delta"],
    "k2_delta_ou": ["env.frames=2", "env.frame_encoding=delta", "generate.baseline_noise_process=ou"],
}


def run_candidate(name: str, sets: list[str], out: Path, seeds: list[int]) -> dict:
    run = out / name
    seed_list = "[" + ",".join(str(s) for s in seeds) + "]"
    args = [sys.executable, "-m", "comfort_irl.cli", "reproduce", "--profile", "history", "--out", str(run),
            "--no-progress", "--set", f"shaped.seeds={seed_list}", "--set", f"controls.seeds={seed_list}",
            "--set", "controls.rewards=[\"learned\"]", "--set", "controls.trainers=[\"plain\"]"]
    for s in sets:
        args += ["--set", s]
    t0 = time.perf_counter()
    proc = subprocess.run(args, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return {"name": name, "sets": sets, "error": proc.stderr.strip().splitlines()[-1:], "wall_s": round(wall, 1)}
    shaped = json.loads((run / "shaped" / "summary.json").read_text())
    res = json.loads((run / "results.json").read_text())
    cells = shaped["seeds"]
    sm = shaped["summary"]
    row = {"name": name, "sets": sets, "wall_s": round(wall, 1),
           "comfortable": sum(c["comfortable"] for c in cells), "finished": sum(c["success"] for c in cells), "n": len(cells),
           "median_max_lat_acc_g": sm["max_lat_acc_g"]["median"], "median_max_lat_acc_proxy_g": sm["max_lat_acc_proxy_g"]["median"],
           "median_selected_env_steps": sm["selected_env_steps"]["median"],
           "heldout_accuracy": res.get("classifier", {}).get("heldout", {}).get("accuracy")}
    check = res.get("reward_check")
    if check:
        row["reward_check"] = check.get("headline", check.get("summary"))
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/tune"))
    ap.add_argument("--only", default=None, help="comma-separated candidate names (default: all)")
    ap.add_argument("--seeds", default="900,901,902,903,904,905,906,907,908,909")
    a = ap.parse_args(argv)
    seeds = [int(s) for s in a.seeds.split(",")]
    if any(100 <= s <= 109 for s in seeds):
        ap.error("--seeds: 100-109 are the reported seeds; tune on others")
    names = a.only.split(",") if a.only else list(CANDIDATES)
    rows = []
    for name in names:
        rows.append(run_candidate(name, CANDIDATES[name], a.out, seeds))
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    print(json.dumps({"seeds": seeds, "candidates": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
