"""Stage 2 of the paper: expert and baseline trajectories from the accepted expert models.

Each accepted model (``RUN/experts/expert_XX.safetensors`` + ``.json``) is rolled out M times
with uniform noise on its steering, a' = clip(a + U(−w, w), −1, 1): w = 0.01 gives *expert*
trajectories, w = 0.2 *baseline* ones (paper §IV-B). The paper draws the noise afresh every control
step (white); ``baseline_noise_process`` can give the baseline a noise with a correlation time
instead (held for T, or Ornstein–Uhlenbeck: ``rollout/noise.py``), a wander a driver could
produce; the expert noise stays white. All K·M cars of one class drive in ONE
vector-env call (``comfort_irl.rollout.rollout_course`` with a policy that routes
each car's rows to its model), so generation costs two vector rollouts whatever K and M are.

Outputs (all written atomically; a re-run replaces them):

- ``RUN/datasets/comfort-irl/<track>/{expert,baseline}-v0``: Minari datasets, ids
  ``comfort-irl/<track>/expert-v0`` and ``.../baseline-v0`` (``minari_io`` documents the layout,
  including the ``episodes.json`` sidecar).
- ``RUN/datasets/trajectories.csv``: one row per trajectory (model, class, noise, steps,
  distance, success, max |a_y| both measures, comfort satisfied, then the comfort measures of
  ``rollout/measures.py``).
- ``RUN/datasets/summary.json``: totals (transitions per class, comfort rates per class, per-class
  summaries of the comfort measures under ``"measures"``) and the table.
- ``RUN/figures/fig5_expert_example.png``, ``fig6_baseline_example.png``,
  ``trajectories_overlay.png``: lateral acceleration against distRaced (paper Figs. 5–6; the
  overlay draws the experts in front of the baselines' 5–95 % band).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import re
import time
from pathlib import Path
from typing import Any, Callable, Literal, Mapping, Sequence

import numpy as np

from ..config import field, to_dict
from ..io import atomic_write_text, read_json, write_json
from .minari_io import CLASS_LABELS, dataset_id, datasets_root, write_datasets
from ..rollout.comfort import ComfortConfig, ComfortCopies
from ..rollout.measures import MEASURE_KEYS, summarize_measures
from ..rollout.schema import Trajectory

__all__ = [
    "GenerateConfig",
    "generate_trajectories",
    "find_expert_models",
    "load_expert_policies",
    "TABLE_COLUMNS",
]

CLASSES = ("expert", "baseline")
TABLE_COLUMNS = (
    "dataset", "episode_id", "model", "model_index", "class", "noise_width", "noise_distribution",
    "noise_process", "noise_time_s", "seed", "car", "steps", "distance_m", "success", "terminated", "truncated",
    "max_abs_lat_acc_g", "max_abs_lat_acc_proxy_g", "comfort_measure", "comfort_threshold_g",
    "comfort_satisfied", "comfort_reason",
)
# the comfort measures (rollout/measures.py) as further CSV columns; the two maxima are the columns above
CSV_MEASURE_COLUMNS = tuple(k for k in MEASURE_KEYS if k not in ("max_lat_acc_g", "max_lat_acc_proxy_g"))

# GenerateConfig held [comfort] as comfort_threshold_g and comfort_measure, before figures: the
# stage key, the datasets' sidecars and summary.json's "config" carry them there, as they did
COMFORT_COPIES = ComfortCopies({"comfort_threshold_g": "threshold_g", "comfort_measure": "measure"}, before="figures")


@dataclasses.dataclass(frozen=True)
class GenerateConfig:
    """Configuration of the trajectory-generation stage (defaults: the paper's §IV-B)."""

    episodes_per_model: int = field(1, "M: episodes per accepted model and per class (paper: 1)")
    expert_noise: float = field(0.01, "half-width w of the steering noise for expert trajectories (paper: 0.01)")
    baseline_noise: float = field(0.2, "half-width w of the steering noise for baseline trajectories (paper: 0.2)")
    noise_distribution: Literal["uniform", "gaussian"] = field(
        "uniform", "steering-noise law: uniform U(-w, w) (paper) or gaussian N(0, w^2)")
    baseline_noise_process: Literal["white", "hold", "ou"] = field(
        "white", "baseline steering-noise process: white, a fresh draw every control step (paper); hold, one draw "
                 "held for baseline_noise_time_s; ou, Ornstein-Uhlenbeck of time constant baseline_noise_time_s with "
                 "the law's standard deviation. The expert noise is always white")
    baseline_noise_time_s: float = field(
        0.5, "correlation time T [s] of the hold and ou baseline noise (> 0; white ignores it)")
    seed: int = field(0, "seed of the rollouts: env resets and steering noise (each class derives its own)")
    figures: bool = field(True, "write the Figs. 5-6 examples and the overlay of all trajectories")

    def __post_init__(self) -> None:
        if self.episodes_per_model < 1:
            raise ValueError(f"episodes_per_model: must be >= 1, got {self.episodes_per_model}")
        for name in ("expert_noise", "baseline_noise"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be a finite number >= 0, got {v}")
        if self.noise_distribution not in ("uniform", "gaussian"):
            raise ValueError(f"noise_distribution: {self.noise_distribution!r} is not 'uniform' or 'gaussian'")
        if self.baseline_noise_process not in ("white", "hold", "ou"):
            raise ValueError(f"baseline_noise_process: {self.baseline_noise_process!r} is not 'white', 'hold' or 'ou'")
        t = self.baseline_noise_time_s
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not (math.isfinite(t) and t > 0):
            raise ValueError(f"baseline_noise_time_s: must be a finite number of seconds > 0, got {t!r}")

    def noise_for(self, cls: str) -> float:
        """Noise width of a class."""
        return self.expert_noise if cls == "expert" else self.baseline_noise

    def process_for(self, cls: str) -> tuple[str, float | None]:
        """Noise process and its correlation time T [s] of a class: the expert's is white
        (T None), the baseline's ``baseline_noise_process`` (T None when white)."""
        if cls == "expert" or self.baseline_noise_process == "white":
            return "white", None
        return self.baseline_noise_process, float(self.baseline_noise_time_s)

    def seed_for(self, cls: str) -> int:
        """Rollout seed of a class: distinct per class, fixed by ``seed``."""
        return int(np.random.SeedSequence([self.seed, CLASSES.index(cls)]).generate_state(1)[0] & 0x7FFFFFFF)


_EXPERT_RE = re.compile(r"^expert_\d+$")


def find_expert_models(run_dir: str | Path) -> list[Path]:
    """Stems of the accepted expert models in ``RUN/experts`` (``expert_XX.json`` with its
    ``.safetensors``), sorted by name. A sidecar that says ``"accepted": false`` (or
    ``"passed": false``) is skipped. Raises ``FileNotFoundError`` naming the folder if none."""
    folder = Path(run_dir) / "experts"
    stems = []
    for js in sorted(folder.glob("expert_*.json")):
        stem = js.with_suffix("")
        if not _EXPERT_RE.match(stem.name) or not stem.with_suffix(".safetensors").exists():
            continue
        meta = read_json(js)
        if isinstance(meta, dict) and (meta.get("accepted") is False or meta.get("passed") is False):
            continue
        stems.append(stem)
    if not stems:
        raise FileNotFoundError(
            f"{folder}: no accepted expert models (expected expert_XX.safetensors + expert_XX.json); "
            "run `comfort-irl train-experts` first"
        )
    return stems


def load_expert_policies(stems: Sequence[Path]) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
    """``{model name: policy}`` via ``comfort_irl.agents.policy.Policy.load``."""
    from ..agents.policy import Policy  # data -> agents, one way: the only agents name data uses (agents never imports data)

    return {Path(s).name: Policy.load(s) for s in stems}


class _RoutedPolicy:
    """One policy for K·M cars: rows ``[k·M, (k+1)·M)`` go to model k."""

    def __init__(self, policies: Sequence[Callable[[np.ndarray], np.ndarray]], per_model: int) -> None:
        self.policies = list(policies)
        self.m = per_model

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        out = np.empty((obs.shape[0], 1), dtype=np.float64)
        for k, pol in enumerate(self.policies):
            sl = slice(k * self.m, (k + 1) * self.m)
            a = pol(obs[sl])
            if hasattr(a, "detach"):
                a = a.detach().cpu().numpy()
            out[sl] = np.asarray(a, dtype=np.float64).reshape(self.m, 1)
        return out


def _rollout_class(cls, policies, names, config, env_config):
    from ..rollout import rollout_course

    m = config.episodes_per_model
    trajs = rollout_course(
        _RoutedPolicy(list(policies.values()), m),
        env_config,
        num_cars=len(policies) * m,
        seed=config.seed_for(cls),
        steer_noise=config.noise_for(cls),
        noise_distribution=config.noise_distribution,
        noise_process=config.process_for(cls)[0],
        noise_time_s=config.baseline_noise_time_s,  # white (the expert's) ignores it
    )
    out = []
    for i, t in enumerate(trajs):
        k, ep = divmod(i, m)
        meta = dict(t.meta)
        meta.update(
            id=f"{cls}_{names[k]}_{ep:02d}", model=names[k], model_index=k, episode_of_model=ep,
            **{"class": cls}, label=CLASS_LABELS[cls],
        )
        out.append((dataclasses.replace(t, meta=meta), names[k], k))
    return out


def _table_rows(episodes, config, track, comfort: ComfortConfig) -> list[dict[str, Any]]:
    from ..rollout import comfort_test

    rows = []
    for cls, items in episodes.items():
        for eid, (t, name, k) in enumerate(items):
            res = comfort_test(t, threshold_g=comfort.threshold_g, measure=comfort.measure)
            rows.append({
                "dataset": dataset_id(cls, track), "episode_id": eid, "model": name, "model_index": k, "class": cls,
                "noise_width": config.noise_for(cls), "noise_distribution": config.noise_distribution,
                "noise_process": config.process_for(cls)[0], "noise_time_s": config.process_for(cls)[1],
                "seed": t.meta.get("seed"), "car": t.meta.get("car"), "steps": t.num_steps,
                "distance_m": round(t.distance_m, 4), "success": bool(t.success),
                "terminated": bool(t.terminated[-1]), "truncated": bool(t.truncated[-1]),
                "max_abs_lat_acc_g": res.max_abs_lat_acc_g, "max_abs_lat_acc_proxy_g": res.max_abs_lat_acc_proxy_g,
                "comfort_measure": comfort.measure, "comfort_threshold_g": comfort.threshold_g,
                "comfort_satisfied": bool(res.passed), "comfort_reason": res.reason,
                "measures": res.measures,
            })
    return rows


def _csv_text(rows: Sequence[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(TABLE_COLUMNS + CSV_MEASURE_COLUMNS), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({**{k: r[k] for k in TABLE_COLUMNS}, **{k: r["measures"].get(k) for k in CSV_MEASURE_COLUMNS}})
    return buf.getvalue()


def _totals(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {"transitions": {}, "episodes": {}, "success_rate": {}, "comfort_satisfied_rate": {}}
    for cls in CLASSES:
        rs = [r for r in rows if r["class"] == cls]
        n = len(rs)
        out["transitions"][cls] = int(sum(r["steps"] for r in rs))
        out["episodes"][cls] = n
        out["success_rate"][cls] = sum(r["success"] for r in rs) / n if n else float("nan")
        out["comfort_satisfied_rate"][cls] = sum(r["comfort_satisfied"] for r in rs) / n if n else float("nan")
        out[f"max_abs_lat_acc_g_{cls}"] = {
            "median": float(np.median([r["max_abs_lat_acc_g"] for r in rs])) if n else float("nan"),
            "max": float(np.max([r["max_abs_lat_acc_g"] for r in rs])) if n else float("nan"),
        }
    # per class: median, min, max, mean of each comfort measure over the episodes
    out["measures"] = {cls: summarize_measures([r["measures"] for r in rows if r["class"] == cls]) for cls in CLASSES}
    # The paper's premise: experts satisfy the comfort condition, baselines violate it.
    out["premise"] = {
        "expert_satisfy_rate": out["comfort_satisfied_rate"]["expert"],
        "baseline_violate_rate": 1.0 - out["comfort_satisfied_rate"]["baseline"],
        "holds_for_all": all(r["comfort_satisfied"] == (r["class"] == "expert") for r in rows),
    }
    return out


def _process_label(config: GenerateConfig) -> str:
    process, time_s = config.process_for("baseline")
    return "" if process == "white" else f", {process} T={time_s:g} s"


def _figures(run_dir: Path, episodes, config, comfort: ComfortConfig) -> list[Path]:
    from ..rollout.figures import plot_class_overlay, plot_lateral_acceleration

    fig_dir = run_dir / "figures"
    # Fig. 5 shows an expert episode that finished the course, as the paper's does; if none did, the title says so.
    finished = [e for e in episodes["expert"] if e[0].success]
    ex, ex_name, _ = (finished or episodes["expert"])[0]
    ex_title = ("Expert trajectory (paper Fig. 5)" if finished else
                f"Expert trajectory (paper Fig. 5); no expert episode finished: this one ended at {ex.distance_m:.0f} m")
    ba, ba_name, _ = episodes["baseline"][0]
    thr = comfort.threshold_g
    paths = [
        plot_lateral_acceleration([ex], fig_dir / "fig5_expert_example.png", threshold_g=thr, measure="both",
                                  labels=[f"{ex_name}, w={config.expert_noise:g}"], title=ex_title),
        plot_lateral_acceleration([ba], fig_dir / "fig6_baseline_example.png", threshold_g=thr, measure="both",
                                  labels=[f"{ba_name}, w={config.baseline_noise:g}" + _process_label(config)],
                                  title="Baseline trajectory (paper Fig. 6)"),
    ]
    # the experts as lines in front of the baselines' percentile band: ten ±1 g baseline traces drawn
    # as lines hid the experts behind them (issue 25)
    paths.append(plot_class_overlay([t for t, _, _ in episodes["expert"]], [t for t, _, _ in episodes["baseline"]],
                                    fig_dir / "trajectories_overlay.png", threshold_g=thr, measure="both",
                                    title=f"All trajectories ({len(episodes['expert'])} expert, "
                                          f"{len(episodes['baseline'])} baseline)"))
    return paths


def generate_trajectories(
    run_dir: str | Path,
    config: GenerateConfig,
    env_config: Any,
    *,
    comfort: ComfortConfig,
    progress: bool = True,
    policies: Mapping[str, Callable[[np.ndarray], np.ndarray]] | None = None,
    track: str | None = None,
) -> dict[str, Any]:
    """Roll out every accepted expert model M times per class and write datasets, table, figures.

    run_dir: the run folder (reads ``experts/``, writes ``datasets/`` and ``figures/``).
    env_config: the ``comfort_irl.sim.EnvConfig`` of the course (passed to ``rollout_course``).
    comfort: the comfort criterion of the table's comfort test and the figures' threshold lines
      (the run's [comfort]).
    policies: ``{model name: callable obs (N, 31) → steering (N, 1)}`` to use instead of the
      models in ``RUN/experts`` (tests, or policies already in memory).
    track: the course name in the dataset ids (default ``env_config.track``; required when
      ``env_config`` is a vector env without one).

    Returns the summary (also ``RUN/datasets/summary.json``): ``"totals"`` per class
    (transitions, episodes, success rate, comfort-satisfied rate, the premise rates, ``"measures"``: per class the
    comfort measures' median, min, max, mean; the same keys also at the top level), ``"table"`` (one row per
    trajectory, ``TABLE_COLUMNS`` and its ``"measures"``),
    ``"outputs"`` (written paths relative to ``run_dir``, for the manifest) and ``"timings"``.
    """
    from ..progress import Progress

    run_dir = Path(run_dir)
    track = track if track is not None else getattr(env_config, "track", None)
    if not isinstance(track, (str, Path)):
        raise ValueError(f"generate_trajectories: no track to name the datasets by: pass track= or an env_config "
                         f"with a .track (got a {type(env_config).__name__})")
    dataset_id("expert", track)  # a course name Minari cannot take fails now, not after the rollouts
    if policies is None:
        policies = load_expert_policies(find_expert_models(run_dir))
    if not policies:
        raise ValueError("generate_trajectories: no policies to roll out")
    names = list(policies)
    bar = Progress(len(CLASSES) + 2, "generate", "part", enabled=progress, leave=False)
    timings: dict[str, float] = {}
    episodes: dict[str, list[tuple[Trajectory, str, int]]] = {}
    try:
        for cls in CLASSES:
            bar.set_postfix_str(f"{cls}: {len(names)}x{config.episodes_per_model} cars")
            t0 = time.perf_counter()
            episodes[cls] = _rollout_class(cls, policies, names, config, env_config)
            timings[f"rollout_{cls}_s"] = time.perf_counter() - t0
            bar.update()
        t0 = time.perf_counter()
        rows = _table_rows(episodes, config, track, comfort)
        timings["table_s"] = time.perf_counter() - t0
        bar.set_postfix_str("writing Minari datasets")
        t0 = time.perf_counter()
        root = datasets_root(run_dir)
        env_dict = to_dict(env_config) if dataclasses.is_dataclass(env_config) else repr(env_config)
        recorded = COMFORT_COPIES.insert(to_dict(config), comfort)  # the criterion beside the settings, as before
        dirs = write_datasets(root, episodes, track=track, models=names,
                              extra={"generate_config": recorded, "env_config": env_dict})
        csv_path = atomic_write_text(root / "trajectories.csv", _csv_text(rows))
        timings["write_s"] = time.perf_counter() - t0
        bar.update()
        t0 = time.perf_counter()
        fig_paths = _figures(run_dir, episodes, config, comfort) if config.figures else []
        timings["figures_s"] = time.perf_counter() - t0
        bar.update()
    finally:
        bar.close()
    totals = _totals(rows)
    n_trans = sum(totals["transitions"].values())
    rollout_s = timings["rollout_expert_s"] + timings["rollout_baseline_s"]
    timings["transitions_generated_per_s"] = n_trans / rollout_s if rollout_s > 0 else float("inf")
    timings["transitions_written_per_s"] = n_trans / timings["write_s"] if timings["write_s"] > 0 else float("inf")
    rel = lambda p: str(Path(p).relative_to(run_dir))  # noqa: E731
    summary = {
        "totals": totals,
        **totals,
        "models": names,
        "config": recorded,
        "datasets": {cls: {"id": dataset_id(cls, track), "path": rel(d)} for cls, d in dirs.items()},
        "minari_datasets_path": rel(root),
        "table_csv": rel(csv_path),
        "figures": [rel(p) for p in fig_paths],
        "timings": timings,
        "table": rows,
    }
    summary_path = write_json(root / "summary.json", summary)
    summary["outputs"] = [summary["datasets"][c]["path"] for c in CLASSES] + [rel(csv_path), rel(summary_path)] + summary["figures"]
    return summary
