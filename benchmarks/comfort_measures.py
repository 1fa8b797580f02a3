"""The comfort measures (rollout/measures.py) of a run's judged policies, from the trajectories
its controls and shaped cells store; trains nothing and writes nothing.

Prints JSON: per (trainer, reward) condition the number of cells, how many finished and were
comfortable, and the median of every measure with the ISO 2631-1 band of the median W_d RMS.
Works on runs written before the measures existed (their cells keep the trajectory).

    python benchmarks/comfort_measures.py --run RUN
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True)
    args = ap.parse_args()

    from comfort_irl.io import read_json
    from comfort_irl.pipeline.config import load_run_config
    from comfort_irl.rollout.measures import NUMERIC_MEASURE_KEYS, iso2631_band, measures_from_arrays

    run = Path(args.run)
    cfg = load_run_config(run)
    dt, threshold = float(cfg.env.control_dt), float(cfg.comfort.threshold_g)
    cells: dict[tuple[str, str], list[dict]] = {}
    for folder in ("controls", "shaped"):
        for path in sorted((run / folder).glob("*.json")):
            if path.name.startswith("checkpoint_") or path.name.startswith("policy_") or path.name == "summary.json":
                continue
            rec = read_json(path)
            if "trajectory" not in rec or "metrics" not in rec:
                continue
            m, tr = rec["metrics"], rec["trajectory"]
            key = (m.get("trainer", "constrained"), m.get("reward", "learned"))
            if folder == "shaped" and key in cells:
                continue  # the controls hold the same cell (copied from the shaped stage)
            meas = measures_from_arrays(tr["lat_acc_g"], tr["lat_acc_proxy_g"], tr["steer"], dt, threshold)
            cells.setdefault(key, []).append({"seed": m.get("seed"), "success": bool(m.get("success")),
                                             "comfortable": bool(m.get("comfortable")), **meas})
    rows = []
    for (trainer, reward), cs in sorted(cells.items()):
        med = {k: float(np.median([c[k] for c in cs])) for k in NUMERIC_MEASURE_KEYS if all(c[k] is not None for c in cs)}
        rows.append({"trainer": trainer, "reward": reward, "n": len(cs), "finished": sum(c["success"] for c in cs),
                     "comfortable": sum(c["comfortable"] for c in cs), "median": med,
                     "iso2631_band_of_median": iso2631_band(med.get("iso2631_wd_rms_m_s2")),
                     "seeds": cs})
    print(json.dumps({"run": str(run), "control_dt_s": dt, "threshold_g": threshold, "conditions": rows}, indent=1))


if __name__ == "__main__":
    main()
