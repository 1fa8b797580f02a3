"""Is the verdict robust, or tuned? The learned reward and a hand-reward control under the plain
trainer on a 2 x 2 grid: the actor bound (``shaped.plain_action_scale`` and a wider one) times the
stop rule (the oracle-free first-finish stop and the whole step budget, where the reported policy
is the best finished evaluation by the training reward's return).

Every cell is ``shaped.train_and_select`` + ``judge`` with the run's seeds (``controls.seeds``),
exactly as the controls train theirs: the corner (bound, stop) of the run's own settings *is* the
controls' plain cells, copied when their keys match. ``RUN/robustness/summary.json`` holds per
(bound, stop, reward) the comfortable and finished counts, median max |a_y| with its interval and
the one-sided Fisher p that the learned reward is comfortable more often than the control.

    comfort-irl robustness --run RUN [--bounds 0.1,0.25] [--control kai]
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable, Sequence

from ..io import write_json
from ..rollout.comfort import ComfortConfig
from ..sim.env import EnvConfig
from ..jobs.cells import TrainJob, cell_workers
from ..layout import CONTROLS_DIR, ROBUSTNESS_DIR, SHAPED_DIR
from ..pipeline.controls import ControlsConfig, controls_tag
from ..pipeline.rewards import scales_for_run
from ..pipeline.shaped import ShapedConfig, cell_job, run_cells, summarize_cells

__all__ = ["ROBUSTNESS_DIR", "STOPS", "robustness_jobs", "run_robustness"]

STOPS = {"first finish": 0, "whole budget": -1}  # name -> shaped.stop_patience


def robustness_jobs(run: Path, shaped: ShapedConfig, controls: ControlsConfig, env_config: EnvConfig,
                    bounds: Sequence[float], control: str, progress: bool, *,
                    comfort: ComfortConfig) -> tuple[list[TrainJob], dict[str, Any]]:
    """The grid's cells (tags name bound, stop, reward and seed; labels bound and stop), judged by
    ``comfort``, and the scales."""
    scales = scales_for_run(run, ("learned", control), controls.normalisation, shaped.ddpg.gamma, env_config.control_dt,
                            env_config.frames, env_config.frame_encoding)
    jobs = []
    for bound in bounds:
        for stop, patience in STOPS.items():
            cell = dataclasses.replace(shaped, plain_action_scale=float(bound), stop_patience=patience)
            stop_tag = "first" if patience == 0 else "budget"
            for reward in ("learned", control):
                for s in controls.seeds:
                    # no dot in a tag: it names checkpoint files (bound 0.25 -> b025)
                    jobs.append(cell_job(run, cell, env_config, comfort=comfort, reward=reward, trainer="plain", seed=s,
                                         scale=scales[reward]["scale"], out=run / ROBUSTNESS_DIR,
                                         tag=f"{reward}_plain_b{round(bound * 100):03d}_{stop_tag}_seed{s:03d}",
                                         stage="robustness", reuse_tag=controls_tag(reward, "plain", s), progress=progress,
                                         labels=(("bound", float(bound)), ("stop", stop))))
    return jobs, scales


def run_robustness(run_dir: str | Path, shaped: ShapedConfig, controls: ControlsConfig, env_config: EnvConfig, *,
                   comfort: ComfortConfig, bounds: Sequence[float] | None = None, control: str = "kai", workers: int | None = None,
                   progress: bool = True, log: Callable[[str], None] | None = None, executor: Any = None) -> dict[str, Any]:
    """Train, select (no oracle) and judge (by ``comfort``, the run's [comfort]) the grid; write and
    return ``RUN/robustness/summary.json``."""
    from ..analysis.stats import fisher_exact_greater

    run = Path(run_dir)
    bounds = tuple(bounds or dict.fromkeys((shaped.plain_action_scale, 0.25)))
    if any(not 0 < b <= 1 for b in bounds):
        raise ValueError(f"robustness: bounds {list(bounds)}: expected fractions of the steering lock in (0, 1]")
    (run / ROBUSTNESS_DIR).mkdir(parents=True, exist_ok=True)
    jobs, scales = robustness_jobs(run, shaped, controls, env_config, bounds, control, progress, comfort=comfort)
    workers = cell_workers(controls.workers if workers is None else workers, env_config)
    done = run_cells(jobs, workers, reuse=[run / CONTROLS_DIR, run / SHAPED_DIR], progress=progress,
                     executor=executor if env_config.simulator == "builtin" else None, **({"log": log} if log else {}))
    rows = []
    for bound in bounds:
        for stop in STOPS:
            cells = {r: [done[j.tag] for j in jobs if j.label("bound") == bound and j.label("stop") == stop and j.reward == r]
                     for r in ("learned", control)}
            learned = cells["learned"]
            for reward, ms in cells.items():
                row = {"bound": float(bound), "stop": stop, "reward": reward, "n": len(ms),
                       "comfortable": sum(m["comfortable"] for m in ms), "finished": sum(m["success"] for m in ms),
                       "summary": summarize_cells(ms)}
                if reward != "learned":
                    row["comfort_p_learned_better"] = fisher_exact_greater(
                        sum(m["comfortable"] for m in learned), len(learned), row["comfortable"], len(ms))
                rows.append(row)
    result = {"rows": rows, "bounds": list(bounds), "stops": list(STOPS), "control": control,
              "seeds": list(controls.seeds), "comfort_threshold_g": comfort.threshold_g, "measure": comfort.measure,
              "reward_scale": {r: scales[r]["scale"] for r in ("learned", control)}}
    write_json(run / ROBUSTNESS_DIR / "summary.json", result)
    return result
