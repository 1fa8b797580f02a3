"""Is the verdict robust, or tuned? The learned reward and its controls under the shaped stage's
trainer (plain or discriminating; the paper's plain when it is the constrained one) on a 2 x 2 grid: the actor bound (``shaped.plain_action_scale`` and a wider one) times the stop rule
(the oracle-free first-finish stop and the whole step budget, where the reported policy is the best
finished evaluation by the training reward's return).

Every cell is ``shaped.train_and_select`` + ``judge`` with the run's seeds (``controls.seeds``),
exactly as the controls train theirs. Each (bound, reward, seed) trains once, for the whole
budget, and also judges its first finished evaluation (``shaped.first_finish_metrics``): training
up to it is the same as a first-finish run's, so both stops come from one training at half the
cost. ``RUN/robustness/summary.json`` holds per (bound, stop, reward) the comfortable and finished
counts, median max |a_y| with its interval and the one-sided Fisher p that the learned reward is
comfortable more often than the control; the controls are any of the run's conditions (by
default kai, tutorial, survival, permuted and the oracle: the lower bounds and the upper one).

    comfort-irl robustness --run RUN [--bounds 0.1,0.25] [--controls kai,survival,oracle]

``reproduce`` runs it as its grid stage (``GridConfig``, ``[grid]``), between the controls (which
train the permutation control's model it reads) and the analyses.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from ..io import write_json
from ..rollout.comfort import ComfortConfig
from ..sim.env import EnvConfig
from ..jobs.cells import TrainJob, cell_workers
from ..layout import ROBUSTNESS_DIR
from ..config import field
from .controls import ControlsConfig, payable
from .rewards import REWARDS, scales_for_run
from .shaped import ShapedConfig, cell_job, run_cells, stop_metrics, summarize_cells

__all__ = ["ROBUSTNESS_DIR", "STOPS", "DEFAULT_CONTROLS", "BOUND_TRAINERS", "GridConfig", "robustness_jobs", "run_robustness",
           "run_grid"]

STOPS = {"first finish": "first", "whole budget": "whole"}  # name -> shaped.stop_metrics's stop
DEFAULT_CONTROLS = ("kai", "tutorial", "survival", "permuted", "oracle")
BOUND_TRAINERS = ("plain", "discriminating")  # the trainers bounded at shaped.plain_action_scale


@dataclasses.dataclass(frozen=True)
class GridConfig:
    """The grid stage of ``reproduce``: the 2 x 2 grid (actor bound x stop) on the run's seeds."""

    bounds: tuple[float, ...] = field((0.1, 0.25), "actor bounds [fraction of the steering lock]; each is trained for the "
                                                   "whole budget and judged at both stops; empty: no grid (the stage "
                                                   "writes nothing)")
    controls: tuple[str, ...] = field(DEFAULT_CONTROLS, "the conditions beside the learned reward, any of "
                                                        f"{list(DEFAULT_CONTROLS)}")
    trainer: str = field("", "the trainer, one of plain, discriminating (empty: the shaped stage's when it is one of "
                             "them, else plain)")

    def __post_init__(self) -> None:
        if any(not 0 < b <= 1 for b in self.bounds) or len(set(self.bounds)) != len(self.bounds):
            raise ValueError(f"grid.bounds: expected distinct fractions of the steering lock in (0, 1], got {list(self.bounds)}")
        bad = [c for c in self.controls if c not in REWARDS or c == "learned"]
        if bad or len(set(self.controls)) != len(self.controls):
            raise ValueError(f"grid.controls: expected distinct conditions among {list(DEFAULT_CONTROLS)}, got "
                             f"{list(self.controls)}")
        if self.trainer not in ("", *BOUND_TRAINERS):
            raise ValueError(f"grid.trainer: expected one of {list(BOUND_TRAINERS)} or empty, got {self.trainer!r}")


def robustness_jobs(run: Path, shaped: ShapedConfig, controls: ControlsConfig, env_config: EnvConfig,
                    bounds: Sequence[float], control: str | Sequence[str], progress: bool, *,
                    comfort: ComfortConfig, trainer: str = "plain") -> tuple[list[TrainJob], dict[str, Any]]:
    """The grid's cells, one whole-budget training per (bound, reward, seed) that gives both stops
    (tags name bound, reward and seed; label bound), judged by ``comfort``, and the scales."""
    rewards = ("learned", *([control] if isinstance(control, str) else control))
    scales = scales_for_run(run, rewards, controls.normalisation, shaped.ddpg.gamma, env_config.control_dt,
                            env_config.frames, env_config.frame_encoding)
    jobs = []
    for bound in bounds:
        cell = dataclasses.replace(shaped, plain_action_scale=float(bound), stop_patience=-1)
        for reward in rewards:
            for s in controls.seeds:
                # no dot in a tag: it names checkpoint files (bound 0.25 -> b025); "stops": a
                # whole-budget cell that also judged its first finish (older "budget" cells did not)
                jobs.append(cell_job(run, cell, env_config, comfort=comfort, reward=reward, trainer=trainer, seed=s,
                                     scale=scales[reward]["scale"], out=run / ROBUSTNESS_DIR,
                                     tag=f"{reward}_{trainer}_b{round(bound * 100):03d}_stops_seed{s:03d}",
                                     stage="robustness", progress=progress, labels=(("bound", float(bound)),)))
    return jobs, scales


def run_robustness(run_dir: str | Path, shaped: ShapedConfig, controls: ControlsConfig, env_config: EnvConfig, *,
                   comfort: ComfortConfig, bounds: Sequence[float] | None = None,
                   control: str | Sequence[str] = DEFAULT_CONTROLS, trainer: str | None = None, workers: int | None = None,
                   progress: bool = True, log: Callable[[str], None] | None = None, executor: Any = None) -> dict[str, Any]:
    """Train, select (no oracle) and judge (by ``comfort``, the run's [comfort]) the grid; write and
    return ``RUN/robustness/summary.json``."""
    from ..analysis.stats import fisher_exact_greater

    run = Path(run_dir)
    bounds = tuple(bounds or dict.fromkeys((shaped.plain_action_scale, 0.25)))
    if any(not 0 < b <= 1 for b in bounds):
        raise ValueError(f"robustness: bounds {list(bounds)}: expected fractions of the steering lock in (0, 1]")
    (run / ROBUSTNESS_DIR).mkdir(parents=True, exist_ok=True)
    # the shaped stage's trainer when it takes the bound (plain, discriminating); else the paper's plain
    trainer = trainer or (shaped.trainer if shaped.trainer in BOUND_TRAINERS else "plain")
    if trainer not in BOUND_TRAINERS:
        raise ValueError(f"robustness: trainer {trainer!r}: expected one whose bound is shaped.plain_action_scale, "
                         f"{' or '.join(BOUND_TRAINERS)}")
    jobs, scales = robustness_jobs(run, shaped, controls, env_config, bounds, control, progress, comfort=comfort,
                                   trainer=trainer)
    workers = cell_workers(controls.workers if workers is None else workers, env_config)
    t0 = time.perf_counter()
    done = run_cells(jobs, workers, progress=progress,
                     executor=executor if env_config.simulator == "builtin" else None, **({"log": log} if log else {}))
    rewards = list(dict.fromkeys(j.reward for j in jobs))
    rows = []
    for bound in bounds:
        for stop, which in STOPS.items():
            cells = {r: [stop_metrics(done[j.tag], which) for j in jobs if j.label("bound") == bound and j.reward == r]
                     for r in rewards}
            learned = cells["learned"]
            for reward, ms in cells.items():
                row = {"bound": float(bound), "stop": stop, "reward": reward, "n": len(ms),
                       "comfortable": sum(m["comfortable"] for m in ms), "finished": sum(m["success"] for m in ms),
                       "summary": summarize_cells(ms)}
                if reward != "learned":
                    row["comfort_p_learned_better"] = fisher_exact_greater(
                        sum(m["comfortable"] for m in learned), len(learned), row["comfortable"], len(ms))
                rows.append(row)
    controls_run = [r for r in rewards if r != "learned"]
    result = {"rows": rows, "trainer": trainer, "bounds": list(bounds), "stops": list(STOPS), "control": controls_run[0],
              "controls": controls_run, "seeds": list(controls.seeds), "comfort_threshold_g": comfort.threshold_g,
              "measure": comfort.measure, "reward_scale": {r: scales[r]["scale"] for r in rewards},
              "wall_s": time.perf_counter() - t0,  # the cells' training (cells kept from an earlier call cost none)
              "note": "each (bound, reward, seed) trained once for the whole budget; its first-finish stop is its first "
                      "finished evaluation, judged (the policy a first-finish run reports)"}
    write_json(run / ROBUSTNESS_DIR / "summary.json", result)
    return result


def run_grid(run_dir: str | Path, grid: GridConfig, shaped: ShapedConfig, controls: ControlsConfig, env_config: EnvConfig, *,
             comfort: ComfortConfig, progress: bool = True, executor: Any = None) -> dict[str, Any] | None:
    """The grid stage: ``run_robustness`` with ``[grid]``'s bounds, controls and trainer; None (and
    nothing written) when ``grid.bounds`` is empty. Left out: the permuted labels when the controls
    stage did not train their model, and a reward the simulator cannot pay (``controls.payable``)."""
    if not grid.bounds:
        return None
    names = [c for c in grid.controls if (c != "permuted" or c in controls.rewards) and payable(c, env_config)]
    return run_robustness(Path(run_dir), shaped, controls, env_config, comfort=comfort, bounds=grid.bounds, control=tuple(names),
                          trainer=grid.trainer or None, progress=progress, executor=executor)
