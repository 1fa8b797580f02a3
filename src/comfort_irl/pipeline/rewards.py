"""The rewards a policy is trained on — the learned one and its controls — and the one way they
are put on a common scale before they reach the trainer.

Conditions (``REWARDS``):

* ``learned``: eq. 24 with the reward model's terminal pricing (``RewardModel.transition_reward``).
* ``permuted``: the same, from a reward model LogReg-IRL learned on the same datasets with the
  expert/baseline labels shuffled at the episode level (class sizes kept): what the method
  learns when the labels carry no information.
* ``kai``: the env's hand-written reward that trained the experts (gym_torcs_kai; it includes a
  term on Yac, the proxy lateral acceleration), with the env's −10 / +10 episode ends.
* ``tutorial``: the TORCS DDPG tutorials' speed-along-the-road reward, with the env's −1 on failure.
* ``oracle``: an upper-bound control, never the method: the env's reward that reads the
  simulator's physical a_y (``sim.episode.oracle_scalar``: progress along the road minus a price
  on |a_y|), which no state and no learned reward sees. It shows what a trainer reaches when the
  reward asks for comfort.
* ``survival``: +1 per step; a failure step earns nothing and ends the returns; a finished course
  is priced as if the car drove on (γ/(1−γ)), so finishing is never worse than surviving.

Normalisation (``NORMALISATIONS``): each reward is multiplied by one factor, applied through
``DDPGConfig.reward_scale`` for every condition alike. The factor is ``target / rms`` where rms is
the root mean square of the reward's per-step values over the non-terminal transitions of the
run's expert and baseline datasets (the (s, s′) pairs LogReg-IRL learned from); terminal tails get
the same factor. ``learned_rms`` (default): target = the learned reward's rms, so the learned
reward is unchanged (factor exactly 1) and every other reward has its per-step scale. ``unit_rms``:
target 1 for all. ``none``: factor 1 for all.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..agents.ddpg import DDPGConfig
from ..io import ArtifactError
from ..layout import PERMUTED_MODEL, RunLayout

__all__ = [
    "REWARDS",
    "NORMALISATIONS",
    "TrainingReward",
    "SurvivalReward",
    "dataset_transitions",
    "reward_scales",
    "permute_episode_labels",
    "train_permuted_model",
    "build_reward",
]

REWARDS = ("learned", "kai", "tutorial", "survival", "permuted", "oracle")
# the hand rewards the env computes in its fused step (EnvConfig.reward)
ENV_REWARDS = ("kai", "tutorial", "oracle")
NORMALISATIONS = ("learned_rms", "unit_rms", "none")
KMH = 3.6


class SurvivalReward:
    """+1 per step; 0 on a failure step (which ends the returns); a success step adds the tail
    γ/(1−γ) of driving on."""

    name = "survival"

    def __init__(self, gamma: float):
        self.gamma = float(gamma)

    def __call__(self, s, s_next, terminated, success=None) -> np.ndarray:
        term = np.asarray(terminated, dtype=bool).reshape(-1)
        succ = np.zeros_like(term) if success is None else np.asarray(success, dtype=bool).reshape(-1)
        r = np.ones(term.shape[0], dtype=np.float32)
        r[term & ~succ] = 0.0
        r[term & succ] += self.gamma / (1.0 - self.gamma) if self.gamma < 1 else 0.0
        return r

    def describe(self) -> dict[str, Any]:
        return {"per_step": 1.0, "failure": 0.0, "success_tail": "gamma/(1-gamma)", "gamma": self.gamma}


@dataclasses.dataclass(frozen=True)
class TrainingReward:
    """One condition as the trainer sees it.

    name: one of ``REWARDS``; env_reward: the env's reward setting the car drives with (the
    hand rewards are the env's own, computed by the fused env step); fn: ``reward(s, s′, term,
    success)`` on the env's (K-frame) states, replacing the env's reward, or None to use it;
    scale: the normalisation factor; frames, frame_encoding: the state ``fn`` reads
    (``sim.frames``), rebuilt from a recorded course run's 31-sensor frames.
    """

    name: str
    env_reward: str
    fn: Callable[..., np.ndarray] | None
    scale: float
    frames: int = 1
    frame_encoding: str = "stack"

    def ddpg_config(self, cfg: DDPGConfig) -> DDPGConfig:
        """``cfg`` with this reward's factor: the single path by which any reward is scaled."""
        return dataclasses.replace(cfg, reward_scale=cfg.reward_scale * self.scale)

    def course_return(self, traj: Any) -> float:
        """The scaled return of one recorded course run under this reward, from its observations
        and episode end only (no comfort infos)."""
        if self.fn is None:
            r = np.asarray(traj.rewards, dtype=np.float64)
        else:
            term = np.asarray(traj.terminated, dtype=bool)
            succ = term & bool(traj.success)
            from ..sim.frames import stack_episode

            obs = stack_episode(traj.observations, self.frames, self.frame_encoding)
            r = np.asarray(self.fn(obs[:-1], obs[1:], term, succ), dtype=np.float64)
        return float(r.sum() * self.scale)


def dataset_transitions(run_dir: str | Path, frames: int = 1, frame_encoding: str = "stack") -> dict[str, np.ndarray]:
    """The non-terminal (s, s′) transitions of both datasets of a run, pooled (the normalisation's
    reference set), as K-frame states (``sim.frames``), with each step's physical a_y [g]."""
    from ..data.loader import load_irl_arrays

    a = load_irl_arrays(run_dir, frames, frame_encoding)
    keep_e, keep_b = ~a.expert_terminated, ~a.baseline_terminated
    return {"s": np.concatenate([a.expert_s[keep_e], a.baseline_s[keep_b]]),
            "s_next": np.concatenate([a.expert_s_next[keep_e], a.baseline_s_next[keep_b]]),
            "lat_acc_g": np.concatenate([a.expert_lat_acc_g[keep_e], a.baseline_lat_acc_g[keep_b]])}


def _per_step_values(name: str, fn: Callable | None, s: np.ndarray, s_next: np.ndarray, control_dt: float,
                     lat_acc_g: np.ndarray | None = None) -> np.ndarray:
    from ..sim.episode import kai_reward, oracle_reward, tutorial_reward
    from ..sim.frames import current_frame
    from ..sim.observation import IDX_SPEED_Y

    term = np.zeros(s.shape[0], dtype=bool)
    if name in ENV_REWARDS:  # the env's rewards read the present sensors
        s, s_next = current_frame(s), current_frame(s_next)
    if name == "oracle":
        if lat_acc_g is None:
            raise ValueError("the oracle's per-step values need each transition's physical a_y (lat_acc_g)")
        return oracle_reward(s_next, lat_acc_g)[0]
    if name == "kai":  # kai's Yac is Δ speedY / Δt [km/h/s], as gym_torcs_kai computes it from the sensors
        yac = (s_next[:, IDX_SPEED_Y].astype(np.float64) - s[:, IDX_SPEED_Y]) / control_dt
        return kai_reward(s_next, yac)[0]
    if name == "tutorial":
        return tutorial_reward(s_next)[0]
    return np.asarray(fn(s, s_next, term, term), dtype=np.float64)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(np.asarray(x, dtype=np.float64)))))


def reward_scales(values: dict[str, np.ndarray], normalisation: str) -> dict[str, dict[str, float]]:
    """{name: {"rms", "scale"}} from each reward's per-step values on the reference transitions."""
    if normalisation not in NORMALISATIONS:
        raise ValueError(f"normalisation: expected one of {list(NORMALISATIONS)}, got {normalisation!r}")
    out = {}
    for name, v in values.items():
        rms = _rms(v)
        if not (rms > 0 and np.isfinite(rms)):
            raise ValueError(f"reward {name!r}: per-step rms over the datasets is {rms!r}; cannot normalise it")
        out[name] = {"rms": rms}
    if normalisation == "learned_rms" and "learned" not in out:
        raise ValueError("normalisation 'learned_rms' needs the learned reward among the conditions")
    target = out["learned"]["rms"] if normalisation == "learned_rms" else 1.0
    for rec in out.values():
        rec["scale"] = 1.0 if normalisation == "none" else target / rec["rms"]
    return out


def permute_episode_labels(n_expert: int, n_baseline: int, seed: int) -> np.ndarray:
    """Which of the pooled episodes (experts first, then baselines) the permutation control calls
    expert: a seeded, balanced swap of half of the smaller class's episodes (k = min(n*, n̄) // 2
    experts relabelled baseline and k baselines relabelled expert), so class sizes are kept and the
    new labels are as uninformative about the true ones as the class sizes allow."""
    if n_expert < 1 or n_baseline < 1 or min(n_expert, n_baseline) < 2:
        raise ValueError(f"permute_episode_labels: need at least 2 episodes of each class, got {n_expert} and {n_baseline}")
    k = min(n_expert, n_baseline) // 2
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x9E4]))
    labels = np.r_[np.ones(n_expert, bool), np.zeros(n_baseline, bool)]
    labels[rng.choice(n_expert, k, replace=False)] = False
    labels[n_expert + rng.choice(n_baseline, k, replace=False)] = True
    return labels


def train_permuted_model(run_dir: str | Path, irl_config: Any, seed: int, *, progress: bool = False,
                         frames: int = 1, frame_encoding: str = "stack"):
    """LogReg-IRL with the same configuration on the run's datasets (the same K-frame states as
    the learned reward's), episode labels shuffled; saved to ``RUN/controls/permuted/reward_model``.
    Returns (model, record)."""
    from ..data.loader import load_irl_arrays
    from ..io import write_json
    from ..irl import train_logreg_irl

    run = Path(run_dir)
    a = load_irl_arrays(run, frames, frame_encoding)
    pools = []  # (episode key, s, s_next) of every pooled episode, experts first
    for cls in ("expert", "baseline"):
        s, s_next, ep = getattr(a, f"{cls}_s"), getattr(a, f"{cls}_s_next"), getattr(a, f"{cls}_episode")
        for e in np.unique(ep):
            m = ep == e
            pools.append((f"{cls}:{int(e)}", s[m], s_next[m]))
    n_e = len(np.unique(a.expert_episode))
    labels = permute_episode_labels(n_e, len(pools) - n_e, seed)
    chosen = {True: [p for p, l in zip(pools, labels) if l], False: [p for p, l in zip(pools, labels) if not l]}

    def stack(items):
        groups = np.concatenate([np.full(len(s), i, dtype=np.int64) for i, (_, s, _) in enumerate(items)])
        return np.concatenate([s for _, s, _ in items]), np.concatenate([sn for _, _, sn in items]), groups

    es, esn, eg = stack(chosen[True])
    bs, bsn, bg = stack(chosen[False])
    model, history = train_logreg_irl(es, esn, bs, bsn, irl_config, progress=progress, expert_groups=eg, baseline_groups=bg)
    out = run / PERMUTED_MODEL
    model.save(out)
    record = {"seed": int(seed), "expert_episodes": [k for k, *_ in chosen[True]],
              "baseline_episodes": [k for k, *_ in chosen[False]],
              "swapped_episodes": int(np.sum(labels[:n_e] == 0)),
              "transitions": {"expert": int(len(es)), "baseline": int(len(bs))}, "wall_s": history.get("wall_s")}
    write_json(out.parent / "labels.json", record)
    return model, record


def build_reward(name: str, run_dir: str | Path, gamma: float, scale: float = 1.0, frames: int = 1,
                 frame_encoding: str = "stack") -> TrainingReward:
    """The condition ``name`` of a run, ready for the trainer (models loaded from the run and
    checked to read ``frames`` frames of the sensors)."""
    from ..sim.observation import OBS_DIM

    if name not in REWARDS:
        raise ValueError(f"reward condition {name!r}: expected one of {list(REWARDS)}")
    run = Path(run_dir)
    if name in ("learned", "permuted"):
        from ..irl import RewardModel

        stem = RunLayout(run).model_of(name)
        if not stem.with_suffix(".json").exists():
            raise ArtifactError(f"{stem}.json: no {name} reward model")
        model = RewardModel.load(stem, expected_obs_dim=frames * OBS_DIM)
        return TrainingReward(name, "kai", model.transition_reward, scale, frames, frame_encoding)
    if name == "survival":
        return TrainingReward(name, "kai", SurvivalReward(gamma), scale, frames, frame_encoding)
    return TrainingReward(name, name, None, scale, frames, frame_encoding)  # kai, tutorial, oracle: the env's own


def scales_for_run(run_dir: str | Path, names: tuple[str, ...], normalisation: str, gamma: float,
                   control_dt: float, frames: int = 1, frame_encoding: str = "stack") -> dict[str, dict[str, float]]:
    """Normalisation factors of the conditions ``names`` on a run's datasets (K-frame states)."""
    ref = dataset_transitions(run_dir, frames, frame_encoding)
    needed = set(names) | ({"learned"} if normalisation == "learned_rms" else set())
    values = {}
    for name in [n for n in REWARDS if n in needed]:
        fn = build_reward(name, run_dir, gamma, frames=frames, frame_encoding=frame_encoding).fn
        values[name] = _per_step_values(name, fn, ref["s"], ref["s_next"], control_dt, ref["lat_acc_g"])
    return reward_scales(values, normalisation)
