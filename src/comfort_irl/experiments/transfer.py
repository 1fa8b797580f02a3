"""Does a reward learned on one course carry to others? (``comfort-irl transfer``)

For each listed course, one trainer (``--trainer``: plain, the paper's DDPG, or constrained;
default the shaped stage's, ``shaped.trainer``) is run with the reward model learned on the
run's own course (no new IRL), under the same DDPG settings, seeds and oracle-free stop as the
shaped stage and the controls (``shaped.train_and_select``), and judged by the same comfort
test; beside it the same for one hand-reward control (``kai`` by default, normalised as in the
controls). On the run's own course the cells are the shaped stage's and the controls' (same
keys, copied, not retrained).

The reward model learned what comfortable driving is from the training course's expert states.
For each course the lane keeper drives it once, and the summary says how many of its
range-finder readings fall outside the central 99 % of the experts' readings of that finder, how
far out in the model's normalised units, and what the learned reward pays along that drive
against the experts' states: a course whose finders see nearer (sharper bends, a narrower road)
or farther (a wider road) puts the model where it extrapolates. (Against both datasets the
range is empty of meaning: baseline cars leave the road and their finders read 0–200 m.)
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..io import write_json
from ..rollout.comfort import ComfortConfig
from ..sim.env import EnvConfig
from ..sim.observation import OBS_DIM, SENSOR_INDEX
from ..sim.track import load_track
from ..jobs.cells import TrainJob, cell_workers
from ..layout import CONTROLS_DIR, SHAPED_DIR, TRANSFER_DIR, RunLayout
from ..pipeline.controls import controls_tag
from ..pipeline.rewards import REWARDS, scales_for_run
from ..pipeline.shaped import TRAINERS, ShapedConfig, cell_job, run_cells, summarize_cells

__all__ = ["TRANSFER_DIR", "run_transfer", "sensor_coverage", "expert_reference", "course_env"]

def course_env(env_config: EnvConfig, source: str) -> EnvConfig:
    """The run's task on another course: the same settings, with the time limit scaled by the
    course's length against the training course's (so a 2 km course is not cut at 600 m's limit)."""
    ratio = load_track(source).length_m / load_track(env_config.track).length_m
    steps = max(env_config.max_episode_steps, math.ceil(env_config.max_episode_steps * ratio))
    return dataclasses.replace(env_config, track=source, max_episode_steps=steps)


def _lane_keeper(half_width_m: float) -> Callable[[np.ndarray], np.ndarray]:
    from ..sim.controller import LaneKeepingParams, lane_keeping_steer

    params = LaneKeepingParams(half_width_m=half_width_m)  # trackPos is relative to the course's half width
    return lambda obs: lane_keeping_steer(obs, params).reshape(-1, 1)


def expert_reference(run: Path, env_config: EnvConfig | None = None) -> dict[str, np.ndarray]:
    """The expert dataset's non-terminal (s, s′) transitions, as the run's K-frame states: the
    states where the learned reward says what comfortable driving is (the baseline's also span
    every off-road reading)."""
    from ..data.loader import load_irl_arrays

    env_config = env_config or EnvConfig()
    a = load_irl_arrays(run, env_config.frames, env_config.frame_encoding)
    keep = ~a.expert_terminated
    return {"s": a.expert_s[keep], "s_next": a.expert_s_next[keep]}


def sensor_coverage(run: Path, env_config: EnvConfig, model=None, reference: dict[str, np.ndarray] | None = None,
                    central: float = 0.99) -> dict[str, Any]:
    """How the lane keeper's drive of ``env_config``'s course sits against the expert states the
    run's reward model learned from (``reference``, default ``expert_reference``): share of steps
    with a range finder outside the ``central`` share of that finder's expert readings, shares of
    readings above it (sees farther) and below it (sees nearer), the largest |z| of a finder in
    the model's input normalisation on the course against the same quantile of the experts', and
    the learned reward's per-step median on both."""
    from ..irl import RewardModel
    from ..rollout import rollout_course

    model = model or RewardModel.load(RunLayout(run).reward_model)
    from ..sim.frames import stack_episode

    ref = reference or expert_reference(run, env_config)
    keeper = _lane_keeper(load_track(env_config.track).half_width_m)
    traj = rollout_course(keeper, env_config, num_cars=1, seed=0, steer_noise=0.0, comfort_info=False)[0]
    obs = stack_episode(traj.observations, env_config.frames, env_config.frame_encoding).astype(np.float64)
    # the present frame's range finders (the last 31 values of a K-frame state)
    cols = [obs.shape[1] - OBS_DIM + SENSOR_INDEX[f"track{i}"] for i in range(1, 20)]
    tail = 100 * (1 - central) / 2
    lo, hi = np.percentile(ref["s"][:, cols], [tail, 100 - tail], axis=0)
    finders = obs[:, cols]
    above, below = finders > hi + 1e-6, finders < lo - 1e-6
    norm = model.normalizer  # the model's input map (obs - offset) / scale, on the finder columns

    def abs_z(s):
        return np.abs((np.asarray(s, np.float64)[:, cols] - norm.offset[cols]) / norm.scale[cols])

    n = len(obs) - 1
    term = np.zeros(n, dtype=bool)
    r_course = model.transition_reward(obs[:-1], obs[1:], term, term)
    m = len(ref["s"])
    r_ref = model.transition_reward(ref["s"], ref["s_next"], np.zeros(m, bool), np.zeros(m, bool))
    return {"lane_keeper_finished": bool(traj.success), "steps": int(traj.num_steps), "central_share": central,
            "steps_outside_frac": float(np.mean((above | below).any(axis=1))),
            "readings_above_frac": float(np.mean(above)), "readings_below_frac": float(np.mean(below)),
            "max_abs_z_course": float(abs_z(obs).max()),
            "abs_z_experts_quantile": float(np.percentile(abs_z(ref["s"]), 100 * central)),
            "finder_range_course_m": [float(finders.min()), float(finders.max())],
            "finder_range_experts_m": [float(lo.min()), float(hi.max())],
            "learned_reward_median_course": float(np.median(r_course)),
            "learned_reward_median_experts": float(np.median(r_ref))}


def _jobs(run: Path, tracks: Sequence[str], env_config: EnvConfig, shaped: ShapedConfig, comfort: ComfortConfig,
          seeds: Sequence[int], control: str, scale: float, progress: bool,
          trainer: str) -> tuple[list[TrainJob], dict[str, dict[str, Any]]]:
    # the constrained trainer's tags keep their older form ({course}_{reward}_seedNNN)
    part = "" if trainer == "constrained" else f"_{trainer}"
    courses: dict[str, dict[str, Any]] = {}
    jobs = []
    out = run / TRANSFER_DIR  # one folder; tags carry the course (run_cells keys its results by tag)
    for source in tracks:
        track = load_track(source)
        if track.name in courses:
            raise ValueError(f"transfer: two tracks named {track.name!r} ({courses[track.name]['source']!r} and {source!r}); "
                             f"give each course its own name")
        env_c = course_env(env_config, source)
        courses[track.name] = {"source": source, "env": env_c, "length_m": float(track.length_m),
                               "max_episode_steps": env_c.max_episode_steps,
                               "centripetal_floor_g": track.centripetal_floor_g(env_config.target_speed_kmh)}
        same = env_c == env_config  # the run's own course: the shaped stage's and the controls' cells
        for reward, sc in (("learned", 1.0), (control, scale)):
            for s in seeds:
                # on the run's own course a cell may be the shaped stage's or the controls' (equal keys only)
                reuse_tag = (f"seed{s:03d}" if reward == "learned" and trainer == shaped.trainer
                             else controls_tag(reward, trainer, s)) if same else None
                jobs.append(cell_job(run, shaped, env_c, comfort=comfort, reward=reward, trainer=trainer, seed=s, scale=sc, out=out,
                                     tag=f"{track.name}_{reward}{part}_seed{s:03d}", stage="transfer", reuse_tag=reuse_tag,
                                     progress=progress, labels=(("course", track.name),)))
    return jobs, courses


def _condition(cells: list[dict[str, Any]], reward: str, floor_g: float) -> dict[str, Any]:
    from ..analysis.stats import summarize

    row = {"reward": reward, "n": len(cells), "summary": summarize_cells(cells),
           "seeds": [{k: m.get(k) for k in ("seed", "success", "comfortable", "max_lat_acc_g", "max_lat_acc_proxy_g",
                                             "distance_m", "selected_env_steps", "stop_reason")} for m in cells]}
    # ratio to the floor only where the car followed the road to the end (a crash's a_y says nothing)
    if floor_g > 0:
        ratios = [m["max_lat_acc_g"] / floor_g for m in cells if m["success"]]
        row["floor_ratio"] = summarize(ratios) if ratios else None
    return row  # the comfort measures' medians are in summary["measures"] (summarize_cells)


def run_transfer(run_dir: str | Path, tracks: Sequence[str], env_config: EnvConfig, shaped: ShapedConfig, *,
                 comfort: ComfortConfig, control: str = "kai", normalisation: str = "learned_rms", seeds: Sequence[int] | None = None,
                 trainer: str = "constrained",
                 workers: int | None = None, progress: bool = True,
                 log: Callable[[str], None] | None = None, executor: Any = None) -> dict[str, Any]:
    """Train, select (no oracle) and judge (by ``comfort``, the run's [comfort]) the learned reward
    and ``control`` on every course of ``tracks``; write ``RUN/transfer/summary.json`` and return it."""
    run = Path(run_dir)
    RunLayout(run).require_reward_model()
    if control not in REWARDS or control in ("learned", "permuted"):
        raise ValueError(f"transfer: control {control!r}: expected a hand reward, one of "
                         f"{[r for r in REWARDS if r not in ('learned', 'permuted')]}")
    if not tracks:
        raise ValueError("transfer: no tracks given")
    seeds = tuple(shaped.seeds if seeds is None else seeds)
    if trainer not in TRAINERS:
        raise ValueError(f"transfer: trainer {trainer!r}: expected one of {list(TRAINERS)}")
    scales = scales_for_run(run, ("learned", control), normalisation, shaped.ddpg.gamma, env_config.control_dt,
                            env_config.frames, env_config.frame_encoding)
    jobs, courses = _jobs(run, tracks, env_config, shaped, comfort, seeds, control, scales[control]["scale"], progress,
                          trainer)
    (run / TRANSFER_DIR).mkdir(parents=True, exist_ok=True)
    workers = cell_workers(shaped.workers if workers is None else workers, env_config)  # 1 on scr://
    done = run_cells(jobs, workers, reuse=[run / SHAPED_DIR, run / CONTROLS_DIR], progress=progress,
                     executor=executor if env_config.simulator == "builtin" else None, **({"log": log} if log else {}))
    from ..irl import RewardModel

    model, ref = RewardModel.load(RunLayout(run).reward_model), expert_reference(run, env_config)
    own = load_track(env_config.track).name
    rows = []
    for name, c in courses.items():
        cond = [_condition([done[j.tag] for j in jobs if j.label("course") == name and j.reward == r], r,
                           c["centripetal_floor_g"]) for r in ("learned", control)]
        rows.append({"track": name, "source": c["source"], "length_m": c["length_m"], "max_episode_steps": c["max_episode_steps"],
                     "centripetal_floor_g": c["centripetal_floor_g"], "trained_on": name == own,
                     "conditions": cond, "sensors": sensor_coverage(run, c["env"], model, ref)})
    result = {"courses": rows, "control": control, "trainer": trainer, "reward_scale": {r: scales[r]["scale"] for r in ("learned", control)},
              "normalisation": normalisation, "seeds": list(seeds), "trained_on": own,
              "stop_patience": shaped.stop_patience, "comfort_threshold_g": comfort.threshold_g, "measure": comfort.measure,
              "target_speed_kmh": env_config.target_speed_kmh}
    write_json(run / TRANSFER_DIR / f"summary_{trainer}.json", result)  # each trainer's table kept
    write_json(run / TRANSFER_DIR / "summary.json", result)  # the latest, which the report shows
    return result
