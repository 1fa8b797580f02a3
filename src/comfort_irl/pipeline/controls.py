"""The controls of the shaped-reward result: is it the learned reward that makes the policy
comfortable, or the trainer?

Every condition of ``rewards.REWARDS`` (the learned reward, the hand-written ``kai`` and
``tutorial`` rewards, a survival-only reward and the permutation control) is trained under two
trainers with the same seeds, settings and oracle-free stop as the shaped stage
(``shaped.train_and_select``), each reward normalised the same way (``rewards``):

* ``constrained``: ``shaped.ddpg`` as given (CAPS smoothness terms, the mirror actor, ±0.05 bound);
* ``plain``: DDPG as in the paper, no smoothness terms, no mirror, and an actor bound
  (``shaped.plain_action_scale``) that lets the car exceed the comfort threshold.

The learned reward's cell under the shaped stage's own trainer (``shaped.trainer``, plain by
default) is the shaped stage's result when its key matches (it is
copied, not retrained). Each cell is written when it finishes, so a killed stage resumes with
the cells still missing. ``RUN/controls/summary.json`` holds per condition the finished and
comfort rates, median max |a_y| (physical, proxy) and max lateral jerk with 95 % bootstrap
intervals, the comfort measures of rollout/measures.py (``summary["measures"]``), the difference
to the learned reward with its interval, and training wall time.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable

from ..config import field, to_dict
from ..io import read_json, write_json
from ..sim.env import EnvConfig
from ..jobs.cells import TrainJob, cell_workers
from ..layout import CONTROLS_DIR, PERMUTED_MODEL, SHAPED_DIR, RunLayout
from ..rollout.comfort import ComfortConfig
from .rewards import NORMALISATIONS, REWARDS, scales_for_run, train_permuted_model
from .shaped import TRAINERS, ShapedConfig, cell_job, model_digest, run_cells, trainer_config

__all__ = ["ControlsConfig", "TRAINERS", "CONTROLS_DIR", "trainer_config", "controls_jobs", "controls_tag", "run_controls",
           "on_simulator", "payable"]

MIN_SEEDS_FOR_VERDICT = 5  # fewer seeds per condition give counts, not a verdict
UPPER_BOUNDS = ("oracle",)  # conditions that read what no policy state holds: bounds, not controls


@dataclasses.dataclass(frozen=True)
class ControlsConfig:
    """Controls stage: other rewards and a plain trainer, same seeds and stop as the shaped stage."""

    seeds: tuple[int, ...] = field((100, 101, 102, 103, 104), "seeds of every condition (the shaped stage's by default, "
                                                               "so its learned-reward cells are reused)")
    rewards: tuple[str, ...] = field(REWARDS, f"reward conditions, any of {list(REWARDS)}")
    trainers: tuple[str, ...] = field(TRAINERS, f"trainers, any of {list(TRAINERS)}")
    normalisation: str = field("learned_rms", f"reward normalisation, one of {list(NORMALISATIONS)} (see pipeline/rewards.py)")
    permutation_seed: int = field(0, "seed of the episode-label shuffle of the permutation control")
    workers: int = field(0, "parallel processes; 0 = one per core")

    def __post_init__(self) -> None:
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"controls.seeds: expected distinct seeds, got {list(self.seeds)}")
        for name, values, allowed in (("rewards", self.rewards, REWARDS), ("trainers", self.trainers, TRAINERS)):
            bad = [v for v in values if v not in allowed]
            if bad or not values or len(set(values)) != len(values):
                raise ValueError(f"controls.{name}: expected distinct values among {list(allowed)}, got {list(values)}")
        if "learned" not in self.rewards:
            raise ValueError("controls.rewards: the learned reward must be among the conditions (it is what they control)")
        if self.normalisation not in NORMALISATIONS:
            raise ValueError(f"controls.normalisation: expected one of {list(NORMALISATIONS)}, got {self.normalisation!r}")
        if self.workers < 0:
            raise ValueError(f"controls.workers must be >= 0, got {self.workers}")


def _ensure_permuted(run: Path, irl_config: Any, seed: int, env_config: EnvConfig) -> None:
    """Train the permutation control's reward model once per (IRL config, seed, state)."""
    from ..config import config_hash

    stamp = run / PERMUTED_MODEL
    state = {"frames": env_config.frames, "frame_encoding": env_config.frame_encoding}
    want = config_hash({"irl": to_dict(irl_config), "seed": seed, "learned_model": model_digest(run, "learned"),
                        **(state if env_config.frames > 1 else {})})
    labels = stamp.parent / "labels.json"
    if stamp.with_suffix(".json").exists() and labels.exists() and read_json(labels).get("key") == want:
        return
    _, record = train_permuted_model(run, irl_config, seed, frames=env_config.frames,
                                     frame_encoding=env_config.frame_encoding)
    write_json(labels, {**record, "key": want})


def controls_jobs(run_dir: str | Path, controls: ControlsConfig, shaped: ShapedConfig, env_config: EnvConfig,
                  irl_config: Any, *, comfort: ComfortConfig, progress: bool = True) -> tuple[list[TrainJob], dict[str, Any]]:
    """The stage's (reward, trainer, seed) cells, judged by ``comfort``, and the reward scales;
    trains the permutation control's reward model first if it is missing."""
    run = Path(run_dir)
    RunLayout(run).require_reward_model()
    out = run / CONTROLS_DIR
    out.mkdir(parents=True, exist_ok=True)
    if "permuted" in controls.rewards:
        _ensure_permuted(run, irl_config, controls.permutation_seed, env_config)
    gamma = shaped.ddpg.gamma
    scales = scales_for_run(run, controls.rewards, controls.normalisation, gamma, env_config.control_dt,
                            env_config.frames, env_config.frame_encoding)
    jobs = [cell_job(run, shaped, env_config, comfort=comfort, reward=reward, trainer=trainer, seed=s, scale=scales[reward]["scale"],
                     out=out, tag=controls_tag(reward, trainer, s), stage="controls", reuse_tag=f"seed{s:03d}",
                     progress=progress)
            for trainer in controls.trainers for reward in controls.rewards for s in controls.seeds]
    return jobs, scales


def payable(reward: str, env_config: EnvConfig) -> bool:
    """Whether ``env_config``'s simulator can pay ``reward``: the oracle reads the built-in
    simulator's physical a_y, which an SCR server (TORCS) does not send."""
    return env_config.simulator == "builtin" or reward not in UPPER_BOUNDS


def on_simulator(controls: ControlsConfig, env_config: EnvConfig) -> ControlsConfig:
    """``controls`` without the conditions ``env_config``'s simulator cannot pay (``payable``)."""
    rewards = tuple(r for r in controls.rewards if payable(r, env_config))
    return controls if rewards == controls.rewards else dataclasses.replace(controls, rewards=rewards)


def controls_tag(reward: str, trainer: str, seed: int) -> str:
    """The name of a controls cell's record (transfer and robustness reuse these cells by it)."""
    return f"{reward}_{trainer}_seed{seed:03d}"


def run_controls(run_dir: str | Path, controls: ControlsConfig, shaped: ShapedConfig, env_config: EnvConfig,
                 irl_config: Any, *, comfort: ComfortConfig, progress: bool = True,
                 log: Callable[[str], None] | None = None, executor: Any = None) -> dict[str, Any]:
    """Train, select (no oracle) and judge (by ``comfort``) every (reward, trainer, seed) cell;
    write the summary. On an SCR simulator the oracle is left out (``on_simulator``)."""
    run = Path(run_dir)
    controls = on_simulator(controls, env_config)
    jobs, scales = controls_jobs(run, controls, shaped, env_config, irl_config, comfort=comfort, progress=progress)
    # on scr:// one cell at a time, here (the server's ports hold one training run's cars)
    done = run_cells(jobs, cell_workers(controls.workers, env_config), reuse=[run / SHAPED_DIR], progress=progress,
                     executor=executor if env_config.simulator == "builtin" else None, **({"log": log} if log else {}))
    result = summarize_controls(jobs, done, scales, controls, shaped, comfort=comfort)
    write_json(run / CONTROLS_DIR / "summary.json", result)
    return result


def summarize_controls(jobs, done, scales, controls: ControlsConfig, shaped: ShapedConfig, *,
                       comfort: ComfortConfig) -> dict[str, Any]:
    """Per (trainer, reward): rates, medians with intervals, and the difference to the learned
    reward; ``comfort``: the criterion the cells were judged by, which the summary and verdict name."""
    from ..analysis.stats import bootstrap_median_diff_ci, fisher_exact_greater, summarize
    from .shaped import summarize_cells

    def jerks(ms):  # None when any cell has no jerk (a run of one step)
        vals = [m.get("max_lat_jerk_g_s") for m in ms]
        return None if any(v is None for v in vals) else vals

    rows = []
    for trainer in controls.trainers:
        cells = {r: [done[j.tag] for j in jobs if j.trainer == trainer and j.reward == r] for r in controls.rewards}
        base = cells["learned"]
        for reward in controls.rewards:
            ms = cells[reward]
            row = {"trainer": trainer, "reward": reward, "n": len(ms), "reward_scale": scales[reward]["scale"],
                   "reward_rms": scales[reward]["rms"], "summary": summarize_cells(ms),
                   "seeds": [{k: m.get(k) for k in ("seed", "success", "comfortable", "max_lat_acc_g", "max_lat_acc_proxy_g",
                                                     "max_lat_jerk_g_s", "distance_m", "selected_env_steps", "train_wall_s", "stop_reason",
                                                     "measures")}
                             for m in ms]}
            jerk = jerks(ms)
            if jerk is not None:
                row["summary"]["max_lat_jerk_g_s"] = summarize(jerk)
            if reward != "learned":
                row["comfort_p_learned_better"] = fisher_exact_greater(
                    sum(m["comfortable"] for m in base), len(base), sum(m["comfortable"] for m in ms), len(ms))
                row["vs_learned"] = {k: bootstrap_median_diff_ci([m[k] for m in ms], [m[k] for m in base])
                                     for k in ("max_lat_acc_g", "max_lat_acc_proxy_g")}
                if jerk is not None and jerks(base) is not None:
                    row["vs_learned"]["max_lat_jerk_g_s"] = bootstrap_median_diff_ci(jerk, jerks(base))
            rows.append(row)
    return {"conditions": rows, "config": to_dict(controls), "normalisation": controls.normalisation,
            "stop_patience": shaped.stop_patience, "comfort_threshold_g": comfort.threshold_g,
            "measure": comfort.measure, "verdict": verdict(rows, comfort.threshold_g)}


def _ci_above(row: dict[str, Any], key: str) -> bool | None:
    d = row.get("vs_learned", {}).get(key)
    return None if d is None else d["ci95"][0] > 0


def clearly_worse(row: dict[str, Any]) -> bool:
    """A control is clearly worse than the learned reward when it gave fewer comfortable policies
    (one-sided Fisher exact p < 0.05) or the 95 % interval of its median max physical a_y minus the
    learned reward's lies above 0. The a_y of a run that left the road early is low, so the rate
    comes first."""
    return bool(row.get("comfort_p_learned_better", 1.0) < 0.05 or _ci_above(row, "max_lat_acc_g"))


def verdict(rows: list[dict[str, Any]], threshold_g: float) -> list[str]:
    """One sentence per trainer: how comfortable the learned reward's policies are, and which
    controls are clearly worse (``clearly_worse``)."""
    out = []
    for trainer in dict.fromkeys(r["trainer"] for r in rows):
        rs = [r for r in rows if r["trainer"] == trainer]
        learned = next(r for r in rs if r["reward"] == "learned")
        others = [r for r in rs if r["reward"] != "learned"]
        sm = learned["summary"]

        def count(r, k):
            return f"{round(r['summary'][k] * r['n'])}/{r['n']}"

        text = (f"**{trainer} trainer**: the learned reward gave {count(learned, 'comfort_rate')} comfortable policies "
                f"(< {threshold_g} g), median max |a_y| {sm['max_lat_acc_g']['median']:.3f} g physical, "
                f"{sm['max_lat_acc_proxy_g']['median']:.4f} g proxy. ")
        # the oracle reads the physical a_y: an upper bound to reach, not a control to beat
        bound = [r for r in others if r["reward"] in UPPER_BOUNDS]
        others = [r for r in others if r["reward"] not in UPPER_BOUNDS]
        worse = [r for r in others if clearly_worse(r)]
        not_worse = [r for r in others if not clearly_worse(r)]
        desc = lambda r: (f"{r['reward']} ({count(r, 'comfort_rate')} comfortable, {count(r, 'success_rate')} finished, "  # noqa: E731
                          f"{r['summary']['max_lat_acc_g']['median']:.3f} g)")
        if bound:
            text += ("Upper bound, a reward that reads the physical a_y: " + ", ".join(desc(r) for r in bound) + ". ")
        if not others:
            text += "No control was run."
        elif min(r["n"] for r in rs) < MIN_SEEDS_FOR_VERDICT:
            text += (f"Controls: {', '.join(desc(r) for r in others)}. With {min(r['n'] for r in rs)} seed(s) per condition "
                     f"this is no verdict (at least {MIN_SEEDS_FOR_VERDICT} are needed; the paper and history profiles run 10).")
        else:
            if worse:
                text += "Clearly worse: " + ", ".join(desc(r) for r in worse) + ". "
            if not_worse:
                text += ("Not clearly worse: " + ", ".join(desc(r) for r in not_worse)
                         + ". Against these the learned reward does not carry the result on its own.")
            else:
                text += "Every control is clearly worse: under this trainer the learned reward carries the result."
        out.append(text)
    return out
