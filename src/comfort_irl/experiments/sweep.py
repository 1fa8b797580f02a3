"""Sweeps: a grid of settings × seeds over one run, into one table and one figure per swept axis.

    comfort-irl sweep --run RUN --grid benchmarks/grids/baseline_noise.toml

A grid file (TOML)::

    name = "baseline_noise"
    seeds = [100, 101, 102, 103, 104]          # shaped.seeds and controls.seeds of every point
    [axes]                                      # the swept settings: every combination is a point
    "generate.baseline_noise" = [0.05, 0.1, 0.2, 0.4]
    "generate.noise_distribution" = ["uniform", "gaussian"]
    [set]                                       # settings of every point (optional)
    "controls.rewards" = ["learned", "permuted"]
    "controls.trainers" = ["plain"]

Each point is a run directory of its own, ``RUN/sweep/points/NN_.../``: it starts from RUN's
configuration with the point's settings on top, and from copies of RUN's completed experts,
datasets and reward model (with their manifest entries), so the manifest re-runs exactly the
stages a point's settings change: a setting downstream of the reward model trains over RUN's
reward model, one upstream of it (the baseline noise) runs generate → irl → … for the point.
All points' shaped and controls cells then run as one batch on the executor (cells keyed as
``run_cells`` keys them: a killed sweep resumes with the cells still missing), and each point's
stages are completed and analysed. Outputs:

    RUN/sweep/results.csv      one row per (point, reward, trainer, seed): the point's settings,
                               the cell's finish / comfort / max |a_y|, and the point's Table III
                               indices (F(s) > 0 on the training data)
    RUN/sweep/summary.json     per point: Table III indices, the shaped policies' comfort (rate,
                               median max |a_y| with 95 % CI), the learned reward's controls margin
    RUN/sweep/fig_AXIS.png     one figure per swept axis

The grid, its points and the figures are recorded in ``summary.json``; RUN's report shows them
the next time its analyse stage runs (the sweep runs it when RUN is complete).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import re
import shutil
import sys
import time
from pathlib import Path
from typing import Any, Callable

from ..config import ConfigError, apply_overrides, load_toml, to_dict
from ..io import atomic_write_text, read_json, write_json
from ..pipeline.config import PipelineConfig, load_run_config, pipeline_config_from_data, save_run_config
from ..jobs.cells import cell_workers
from ..jobs.manifest import MANIFEST_NAME, Manifest, StageNotComplete, run_stages
from ..layout import CONTROLS_DIR, SHAPED_DIR, SWEEP_DIR

__all__ = ["Grid", "load_grid", "grid_points", "point_config", "run_sweep", "SWEEP_DIR", "sweep_digest"]

SUMMARY_FORMAT = "comfort_irl.sweep/1"
COPIED_STAGES = ("train-experts", "generate", "irl")  # a point starts from RUN's, the manifest re-runs what differs


@dataclasses.dataclass(frozen=True)
class Grid:
    """A sweep: ``axes`` (dotted setting → values, in file order), ``seeds``, ``fixed`` settings."""

    name: str
    axes: dict[str, list[Any]]
    seeds: tuple[int, ...]
    fixed: dict[str, Any]
    source: str = "grid"

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "axes": self.axes, "seeds": list(self.seeds), "set": self.fixed, "source": self.source}


def _flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"generate": {"baseline_noise": [...]}} and {"generate.baseline_noise": [...]} alike → dotted keys."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _nested(dotted: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, v in dotted.items():
        node = out
        *head, last = key.split(".")
        for part in head:
            node = node.setdefault(part, {})
        node[last] = v
    return out


def load_grid(path: str | Path) -> Grid:
    """Read and check a grid file; every point's configuration is checked against RUN's in
    ``run_sweep`` (an unknown setting is an error naming it)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"--grid {path}: no such file")
    data = load_toml(path)
    unknown = sorted(set(data) - {"name", "seeds", "axes", "set"})
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {unknown}; expected name, seeds, [axes], [set]")
    axes = _flatten(data.get("axes") or {})
    if not axes:
        raise ConfigError(f"{path}: [axes] is empty; expected at least one SECTION.KEY = [values]")
    for key, values in axes.items():
        if key.count(".") < 1:
            raise ConfigError(f"{path}: axes.{key}: expected SECTION.KEY (e.g. generate.baseline_noise)")
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{path}: axes.{key} = {values!r}: expected a non-empty list of values")
        if any(isinstance(v, (list, dict)) for v in values) or len({repr(v) for v in values}) != len(values):
            raise ConfigError(f"{path}: axes.{key} = {values!r}: expected distinct numbers, strings or booleans")
    seeds = data.get("seeds")
    if (not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)
            or len(set(seeds)) != len(seeds)):
        raise ConfigError(f"{path}: seeds = {seeds!r}: expected a non-empty list of distinct integers >= 0")
    fixed = _flatten(data.get("set") or {})
    both = sorted(set(fixed) & set(axes))
    if both:
        raise ConfigError(f"{path}: {both} both swept in [axes] and set in [set]")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        raise ConfigError(f"{path}: name = {name!r}: expected letters, digits, '_', '-' or '.'")
    return Grid(name, axes, tuple(seeds), fixed, str(path))


def _slug(v: Any) -> str:
    return re.sub(r"[^A-Za-z0-9.+-]+", "-", str(v).lower()).strip("-") or "x"


def grid_points(grid: Grid) -> list[dict[str, Any]]:
    """Every combination of the axes' values, the last axis fastest: ``{"id", "values"}``."""
    keys = list(grid.axes)
    out = []
    for i, combo in enumerate(itertools.product(*(grid.axes[k] for k in keys))):
        values = dict(zip(keys, combo))
        pid = f"{i:02d}_" + "_".join(f"{k.split('.')[-1]}-{_slug(v)}" for k, v in values.items())
        out.append({"id": pid, "values": values})
    return out


def point_config(base: PipelineConfig, grid: Grid, values: dict[str, Any]) -> PipelineConfig:
    """RUN's configuration with the grid's fixed settings, the point's values and the grid's seeds."""
    data = to_dict(base)
    data["experts"].pop("env", None)  # derived from [env] (as the CLI's overrides treat it)
    settings = {"shaped.seeds": list(grid.seeds), "controls.seeds": list(grid.seeds), **grid.fixed, **values}
    return pipeline_config_from_data(apply_overrides(data, _nested(settings)), source=f"{grid.source} + {values}")


def _seed_point(run: Path, point: Path) -> list[str]:
    """Copy RUN's completed experts, datasets and reward model (files and manifest entries) into a
    new point directory; returns the stages copied. A point that has a manifest is left as it is."""
    if (point / MANIFEST_NAME).exists():
        return []
    parent = Manifest.open(run)
    stages: dict[str, Any] = {}
    for name in COPIED_STAGES:
        e = parent.entry(name)
        if not e or e.get("status") != "complete" or e.get("files") is None or parent.output_change(name):
            break
        for rel in e["files"]:
            src = run / rel
            # with its sidecars (a model's NAME.json beside NAME.safetensors: older manifests list only the weights)
            for f in [src, *(q for q in src.parent.glob(src.stem + ".*") if q != src and q.is_file())]:
                dst = point / f.relative_to(run)
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(f, dst)  # the same bytes and mtime: the point's manifest check needn't hash
        stages[name] = e
    write_json(point / MANIFEST_NAME, {"version": 1, "stages": stages})
    return list(stages)


def sweep_digest(run: str | Path) -> str | None:
    """A digest of ``RUN/sweep/summary.json`` (None without one): the report's sweep section
    depends on it, so the analyse stage runs again after a sweep."""
    import hashlib

    p = Path(run) / SWEEP_DIR / "summary.json"
    return hashlib.sha256(p.read_bytes()).hexdigest()[:16] if p.exists() else None


def _log(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def run_sweep(run_dir: str | Path, grid: Grid, *, progress: bool = True, executor: Any = None,
              log: Callable[[str], None] = _log, only: list[int] | None = None) -> dict[str, Any]:
    """Run every point of ``grid`` over ``run_dir`` (see the module docstring), or the points
    numbered ``only`` (a part of a grid; the rest can follow later, nothing is run twice);
    returns the summary plus the paths written. Cells equal to RUN's own (same key: e.g. a point
    at RUN's settings) are copied from RUN, not trained."""
    from ..pipeline.controls import controls_jobs
    from ..pipeline.shaped import run_cells, shaped_jobs
    from ..pipeline.stages import STAGE_NAMES, pipeline_stages

    run = Path(run_dir)
    base = load_run_config(run)
    out = run / SWEEP_DIR
    t0 = time.perf_counter()
    points = grid_points(grid)
    if only is not None:
        bad = sorted(set(only) - set(range(len(points))))
        if bad or not only:
            raise ConfigError(f"--points {only}: expected numbers of points 0..{len(points) - 1} of {grid.source}")
        points = [points[i] for i in sorted(set(only))]
    cfgs = {p["id"]: point_config(base, grid, p["values"]) for p in points}  # every point checked before anything runs
    for p in points:  # the stages up to the reward model, point by point (only what the point's settings change)
        pdir = out / "points" / p["id"]
        copied = _seed_point(run, pdir)
        save_run_config(pdir, cfgs[p["id"]])
        log(f"[sweep] {p['id']}: " + (f"starts from RUN's {', '.join(copied)}" if copied else "resumed"))
        run_stages(pdir, pipeline_stages(cfgs[p["id"]], progress=progress, only=STAGE_NAMES[:3], executor=executor),
                   log=lambda line, pid=p["id"]: log(f"[sweep {pid}] {line}"))
    jobs, keys = [], set()
    for p in points:  # every point's cells in one batch, so a cluster runs them side by side
        pdir, cfg = out / "points" / p["id"], cfgs[p["id"]]
        shaped = shaped_jobs(pdir, cfg.shaped, cfg.env, progress=False, comfort=cfg.comfort)
        keys.update((str(pdir), j.key) for j in shaped)
        ctrl, _ = controls_jobs(pdir, cfg.controls, cfg.shaped, cfg.env, cfg.irl, comfort=cfg.comfort, progress=False)
        jobs += shaped + [j for j in ctrl if (str(pdir), j.key) not in keys]  # a cell equal to a shaped one is copied later
    jobs = [dataclasses.replace(j, stage=f"sweep {Path(j.run).name}") for j in jobs]

    first = cfgs[points[0]["id"]]
    builtin = all(c.env.simulator == "builtin" for c in cfgs.values())  # scr://: one cell at a time, here
    run_cells(jobs, cell_workers(first.shaped.workers, first.env), log=log, executor=executor if builtin else None, progress=progress,
              reuse=[run / SHAPED_DIR, run / CONTROLS_DIR])
    for p in points:  # the stages after the cells: summaries, controls' reuse, the point's own report
        pdir = out / "points" / p["id"]
        run_stages(pdir, pipeline_stages(cfgs[p["id"]], progress=progress, executor=executor),
                   log=lambda line, pid=p["id"]: log(f"[sweep {pid}] {line}"))
    summary = _collect(run, grid, points, cfgs, time.perf_counter() - t0)
    csv_path = atomic_write_text(out / "results.csv", _csv_text(summary))
    from ..analysis.sweep import plot_sweep_axes

    figures = plot_sweep_axes(summary, out)
    summary["figures"] = {axis: str(Path(f).relative_to(run)) for axis, f in figures.items()}
    json_path = write_json(out / "summary.json", summary)
    _refresh_report(run, base, progress, log)
    return {**summary, "results_csv": str(csv_path), "summary_json": str(json_path),
            "points": [p["id"] for p in points]}


def _refresh_report(run: Path, cfg: PipelineConfig, progress: bool, log: Callable[[str], None]) -> None:
    """RUN's analyse stage again (its key covers the sweep summary), when RUN is complete."""
    from ..pipeline.stages import pipeline_stages

    try:
        run_stages(run, pipeline_stages(cfg, progress=progress, run_dir=run), targets=["analyse"],
                   log=lambda line: log(f"[sweep: RUN] {line}"))
    except StageNotComplete as exc:
        log(f"[sweep] RUN's report not refreshed ({exc}); the sweep's table and figures are in {run / SWEEP_DIR}")


# ---------------------------------------------------------------------------- the table


INDEX_KEYS = ("accuracy", "recall", "precision", "f_score")


def _collect(run: Path, grid: Grid, points: list[dict[str, Any]], cfgs: dict[str, PipelineConfig], wall: float) -> dict[str, Any]:
    rows, cells = [], []
    for p in points:
        pdir = run / SWEEP_DIR / "points" / p["id"]
        results = read_json(pdir / "results.json")
        clf = results["classifier"]
        indices = {split: {k: clf[split]["indices_paper_convention"].get(k) for k in INDEX_KEYS}
                   for split in ("train", "heldout") if split in clf}
        shaped = read_json(pdir / "shaped" / "summary.json")
        sm = shaped["summary"]
        controls = results.get("controls") or {}
        margins = []
        for row in controls.get("conditions", []):
            if row["reward"] == "learned":
                continue
            learned = next(r for r in controls["conditions"] if r["trainer"] == row["trainer"] and r["reward"] == "learned")
            margins.append({"reward": row["reward"], "trainer": row["trainer"], "n": row["n"],
                            "comfortable_learned": round(learned["summary"]["comfort_rate"] * learned["n"]),
                            "comfortable_control": round(row["summary"]["comfort_rate"] * row["n"]),
                            "p_learned_more_comfortable": row.get("comfort_p_learned_better"),
                            "max_lat_acc_g_control_minus_learned": (row.get("vs_learned") or {}).get("max_lat_acc_g")})
        rows.append({"id": p["id"], "dir": str(pdir.relative_to(run)), "values": p["values"],
                     "table_iii": indices,
                     "shaped": {"n": len(shaped["seeds"]), "comfort_rate": sm["comfort_rate"], "success_rate": sm["success_rate"],
                                "max_lat_acc_g": sm["max_lat_acc_g"], "max_lat_acc_proxy_g": sm["max_lat_acc_proxy_g"]},
                     "controls_margin": margins})
        seeds = [("learned", "constrained", m) for m in shaped["seeds"]]
        for row in controls.get("conditions", []):
            if row["trainer"] == "constrained" and row["reward"] == "learned":
                continue  # the shaped cells themselves
            seeds += [(row["reward"], row["trainer"], m) for m in row["seeds"]]
        for reward, trainer, m in seeds:
            cells.append({"point": p["id"], **p["values"], "reward": reward, "trainer": trainer, "seed": m["seed"],
                          "finished": m["success"], "comfortable": m["comfortable"], "max_lat_acc_g": m["max_lat_acc_g"],
                          "max_lat_acc_proxy_g": m["max_lat_acc_proxy_g"], "selected_env_steps": m.get("selected_env_steps"),
                          "train_wall_s": m.get("train_wall_s"),
                          **{f"table_iii_{k}": indices.get("train", {}).get(k) for k in INDEX_KEYS}})
    return {"format": SUMMARY_FORMAT, "grid": grid.to_dict(), "points": rows, "cells": cells,
            "points_run": f"{len(points)} of {len(grid_points(grid))}",
            "comfort_threshold_g": cfgs[points[0]["id"]].comfort.threshold_g, "wall_s": round(wall, 1),
            "note": ("Table III indices: F(s) > 0 on each point's training data (paper convention; accuracy, recall, "
                     "precision and F are the same in both conventions). Shaped: the learned reward under the shaped "
                     "stage's trainer, the grid's seeds. Controls margin: per control, comfortable policies of the learned "
                     "reward and of the control (one-sided Fisher exact p that the learned reward's rate is higher) and "
                     "the control's median max |a_y| minus the learned reward's (95 % bootstrap interval).")}


def _csv_text(summary: dict[str, Any]) -> str:
    cells = summary["cells"]
    buf = io.StringIO()
    cols = list(dict.fromkeys(k for c in cells for k in c)) if cells else ["point"]
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for c in cells:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in c.items()})
    return buf.getvalue()
