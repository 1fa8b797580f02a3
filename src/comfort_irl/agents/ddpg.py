"""Vectorised DDPG (Lillicrap et al. 2015) for the 31-sensor driving task and any small
continuous SAME_STEP vector env.

One vector-env call steps all N cars; the replay buffer is one preallocated tensor, filled
with N transitions per call and sampled with one ``index_select`` per batch; there is no
Python loop over transitions. The trainer is a plain function, ``train_ddpg``, that every DDPG
stage calls unchanged: the expert search with the env's hand-written reward, the shaped-reward
stage with ``reward=RewardModel.transition_reward``.

Determinism: the networks are initialised from ``torch.manual_seed(seed)``, batches are drawn
from a dedicated ``torch.Generator`` and exploration noise from a NumPy generator, all derived
from ``seed``; torch runs with a fixed thread count. Two runs with the same seed and config give
bit-identical weights.

Checkpoints and resume: training runs in *segments* of ``checkpoint_interval`` vector steps.
At every segment boundary the checkpoint is written (atomically: networks, target networks,
optimiser states, replay buffer rows, RNG states, counters, history) and the vector env is
reset with a seed derived from (seed, segment). Because the reset happens whether or not the
run was interrupted, a resumed run reproduces the uninterrupted one exactly, without having to
save the simulator's internal state. The cost: an episode running across a boundary is cut
there (its transitions are kept, bootstrapped like a time-limit truncation).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import time
from pathlib import Path
from typing import Any, Callable, Literal, Mapping

import gymnasium as gym
import numpy as np
import torch
from tqdm.auto import tqdm

from ..config import ConfigError, config_hash, field, from_dict, to_dict
from ..io import ArtifactError, atomic_write_text, load_model, save_model
from .learner import Learner
from .networks import Actor
from .noise import ExplorationNoise
from ..rollout.normalization import ObsNormalizer
from .replay import ReplayBuffer

__all__ = [
    "DDPGConfig",
    "Policy",
    "TrainingHistory",
    "train_ddpg",
    "CheckpointError",
    "RUN_LENGTH_KEYS",
]

CHECKPOINT_FORMAT = "comfort_irl.ddpg_checkpoint/1"
POLICY_FORMAT = "comfort_irl.ddpg_policy/1"

RUN_LENGTH_KEYS = frozenset({"total_env_steps", "time_budget_s", "eval_interval", "stop_on_pass"})
"""Config keys that may differ between a checkpoint and the run resuming it (they say how long
to go on and how often to look, not how to learn)."""


class CheckpointError(ArtifactError):
    """A checkpoint is corrupt or belongs to another run; the message names file and field."""


@dataclasses.dataclass(frozen=True)
class DDPGConfig:
    """All hyperparameters of one DDPG run; γ = 0.99 is shared with LogReg-IRL.

    Defaults: the fast settings measured on the Z course (small MLPs, few cars, 1 update per
    vector step). On that course full steering lock at 80 km/h would ask for several g, and
    0.3 g needs |steer| of about 0.04: so the actor's output is bounded to ±0.05 of the lock
    (``action_scale``, about ±1° of wheel angle, 0.35 g at 80 km/h; the arcs need 0.3°) and
    exploration is Gaussian with σ = 0.2 of that bound. The comfort test still judges the
    physics, this only keeps the search among gentle drivers.
    """

    hidden_sizes: tuple[int, ...] = field((64, 64), "hidden layer widths of actor and critic MLPs")
    activation: str = field("relu", "hidden activation: relu | tanh | elu | selu")
    action_scale: float = field(
        0.05, "actor output bound as a fraction of the env's action range (scale · tanh). Critic, buffer "
             "and exploration noise work in units of this bound, so noise_sigma is relative to it")
    actor_lr: float = field(1e-4, "Adam learning rate of the actor")
    critic_lr: float = field(1e-3, "Adam learning rate of the critic")
    critic_weight_decay: float = field(0.0, "L2 weight decay of the critic (Lillicrap et al.: 1e-2)")
    gamma: float = field(0.99, "discount factor γ (the IRL stage uses the same default)")
    tau: float = field(0.005, "soft target update rate τ: θ' ← (1-τ)θ' + τθ after each update")
    batch_size: int = field(256, "minibatch size of each gradient update")
    buffer_size: int = field(200_000, "replay buffer capacity [transitions]")
    num_envs: int = field(4, "cars stepped per vector-env call")
    updates_per_step: float = field(1.0, "gradient updates per vector step (fractions accumulate)")
    warmup_steps: int = field(1_000, "env steps collected before the first update")
    warmup_random: bool = field(False, "uniform random actions during warm-up (else policy + noise)")
    noise: Literal["ou", "gaussian"] = field("gaussian", "exploration noise: Ornstein-Uhlenbeck or Gaussian")
    noise_sigma: float = field(0.2, "noise σ (OU: diffusion per √step; Gaussian: standard deviation)")
    noise_theta: float = field(0.15, "OU mean reversion θ per step")
    noise_sigma_final: float = field(-1.0, "σ at the end of the decay (< 0: no decay)")
    noise_decay_steps: int = field(100_000, "env steps of linear σ decay to noise_sigma_final")
    reward_scale: float = field(1.0, "factor applied to rewards before they enter the buffer")
    grad_clip: float = field(0.0, "max gradient norm per network (0: no clipping)")
    smooth_temporal: float = field(
        0.0, "λ_T of the temporal smoothness term λ_T·mean‖μ(s)−μ(s′)‖² added to the actor loss (CAPS, Mysore et al. "
             "2021; actions in units of action_scale): penalises steering that changes between consecutive steps")
    smooth_spatial: float = field(
        0.0, "λ_S of the spatial smoothness term λ_S·mean‖μ(s)−μ(s̃)‖², s̃ = s + N(0, smooth_sigma²) in normalised units (CAPS)")
    smooth_sigma: float = field(0.05, "σ of the spatial-smoothness perturbation s̃, in normalised observation units")
    smooth_sigma_range: float = field(
        0.0, "σ of the spatial perturbation on the 19 range finders track1..19 alone (normalised units; 0: smooth_sigma). "
             "A larger σ there makes the actor insensitive to the range finders, whose readings jump (e.g. 41 → 200 m in one "
             "step where a ray's hit point leaves a wall) and would jump the steering with them")
    mirror_actor: bool = field(
        False, "make the actor left-right equivariant, μ(M s) = −μ(s) for the mirror M of the 31 sensors "
               "(sim.observation.mirror_map; the car and its physics are symmetric): steering from the "
               "pre-activation ½(f(s) − f(M s)), so a centred, aligned car between symmetric walls steers exactly 0. "
               "Needs the 31 sensors, symmetric range-finder angles and one steering action")
    obs_normalization: Literal["torcs", "identity"] = field(
        "torcs", "observation normaliser: the shared fixed TORCS scales, or identity (toy tasks)")
    total_env_steps: int = field(120_000, "stop after this many env (car) steps")
    time_budget_s: float = field(0.0, "stop after this much wall time [s] (0: no limit)")
    eval_interval: int = field(4_000, "env steps between deterministic evaluations (0: never)")
    stop_on_pass: bool = field(True, "stop as soon as an evaluation reports passed = True")
    checkpoint_interval: int = field(5_000, "vector steps per segment: checkpoint + env reset")
    torch_threads: int = field(1, "torch intra-op threads (1 measured fastest for these sizes)")

    def __post_init__(self) -> None:
        def need(ok: bool, name: str, what: str) -> None:
            if not ok:
                raise ConfigError(f"DDPGConfig.{name} = {getattr(self, name)!r}: expected {what}")

        need(len(self.hidden_sizes) >= 1 and all(h >= 1 for h in self.hidden_sizes), "hidden_sizes", "positive widths")
        need(self.activation in ("relu", "tanh", "elu", "selu"), "activation", "relu | tanh | elu | selu")
        need(0 < self.action_scale <= 1, "action_scale", "0 < scale <= 1")
        need(self.actor_lr > 0 and self.critic_lr > 0, "actor_lr", "positive learning rates")
        need(self.critic_weight_decay >= 0, "critic_weight_decay", ">= 0")
        need(0 < self.gamma <= 1, "gamma", "0 < γ <= 1")
        need(0 < self.tau <= 1, "tau", "0 < τ <= 1")
        need(self.batch_size >= 1, "batch_size", ">= 1")
        need(self.buffer_size >= self.batch_size, "buffer_size", ">= batch_size")
        need(self.num_envs >= 1, "num_envs", ">= 1")
        need(self.updates_per_step >= 0 and math.isfinite(self.updates_per_step), "updates_per_step", ">= 0")
        need(self.warmup_steps >= 0, "warmup_steps", ">= 0")
        need(self.noise in ("ou", "gaussian"), "noise", "'ou' or 'gaussian'")
        need(self.noise_sigma >= 0, "noise_sigma", ">= 0")
        need(0 <= self.noise_theta <= 1, "noise_theta", "0 <= θ <= 1")
        need(self.noise_decay_steps >= 1, "noise_decay_steps", ">= 1")
        need(self.reward_scale > 0, "reward_scale", "> 0")
        need(self.grad_clip >= 0, "grad_clip", ">= 0")
        need(self.smooth_temporal >= 0 and self.smooth_spatial >= 0, "smooth_temporal", "λ_T, λ_S >= 0")
        need(self.smooth_sigma > 0, "smooth_sigma", "> 0")
        need(self.smooth_sigma_range >= 0, "smooth_sigma_range", ">= 0 (0: smooth_sigma)")
        need(self.total_env_steps >= 1, "total_env_steps", ">= 1")
        need(self.time_budget_s >= 0, "time_budget_s", ">= 0")
        need(self.eval_interval >= 0, "eval_interval", ">= 0")
        need(self.checkpoint_interval >= 1, "checkpoint_interval", ">= 1")
        need(self.torch_threads >= 1, "torch_threads", ">= 1")

    def noise_scale(self, env_steps: int) -> float:
        """Multiplier on σ after ``env_steps`` (linear decay to noise_sigma_final)."""
        if self.noise_sigma_final < 0 or self.noise_sigma == 0:
            return 1.0
        frac = min(env_steps / self.noise_decay_steps, 1.0)
        sigma = self.noise_sigma + frac * (self.noise_sigma_final - self.noise_sigma)
        return sigma / self.noise_sigma


# ----------------------------------------------------------------------------- policy


class Policy:
    """A deterministic DDPG actor with its observation normaliser.

    ``policy(obs)`` maps raw observations (N, D) (or one (D,)) to actions (N, A) in [-1, 1].
    ``meta`` holds what the JSON sidecar records: config, seed, reward used, metrics, ...
    """

    def __init__(self, actor: Actor, normalizer: ObsNormalizer, meta: Mapping[str, Any] | None = None):
        self.actor = actor.eval()
        self.normalizer = normalizer
        self.meta: dict[str, Any] = dict(meta or {})

    @property
    def obs_dim(self) -> int:
        return self.normalizer.dim

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        single = obs.ndim == 1
        x = torch.from_numpy(self.normalizer(obs.reshape(1, -1) if single else obs))
        with torch.no_grad():
            a = self.actor(x).numpy()
        return a[0] if single else a

    def save(self, stem: str | Path, extra_meta: Mapping[str, Any] | None = None) -> tuple[Path, Path]:
        """Write STEM.safetensors (actor weights) and STEM.json (everything else), atomically."""
        meta = dict(self.meta)
        meta.update(extra_meta or {})
        meta["format"] = POLICY_FORMAT
        meta["normalizer"] = self.normalizer.to_dict()
        meta["architecture"] = _architecture(self.actor, self.normalizer.dim)
        return save_model(stem, {f"actor.{k}": v for k, v in self.actor.state_dict().items()}, meta)

    @classmethod
    def load(cls, stem: str | Path) -> "Policy":
        """Load a policy saved by ``save``; errors name the file and the problem."""
        stem = Path(stem)
        arrays, meta = load_model(stem)
        sidecar = stem.with_suffix(".json")
        if meta.get("format") != POLICY_FORMAT:
            raise ArtifactError(f"{sidecar}: format {meta.get('format')!r}, expected {POLICY_FORMAT!r}")
        try:
            arch = meta["architecture"]
            normalizer = ObsNormalizer.from_dict(meta["normalizer"])
            actor = Actor(int(arch["obs_dim"]), int(arch["act_dim"]), tuple(arch["hidden_sizes"]), arch["activation"],
                          action_scale=float(arch.get("action_scale", 1.0)), mirror=_mirror_field(arch.get("mirror")))
        except (KeyError, TypeError, ValueError) as exc:
            raise ArtifactError(f"{sidecar}: bad or missing architecture/normalizer field ({exc})") from exc
        state = {k[len("actor."):]: torch.from_numpy(v) for k, v in arrays.items() if k.startswith("actor.")}
        try:
            actor.load_state_dict(state)
        except RuntimeError as exc:
            raise ArtifactError(f"{stem.with_suffix('.safetensors')}: weights do not match the architecture "
                                f"in {sidecar}: {exc}") from exc
        return cls(actor, normalizer, meta)


def _mirror_field(rec: Any) -> tuple | None:
    if rec is None:
        return None
    if not isinstance(rec, dict):
        raise ValueError(f"architecture.mirror must be null or an object, got {rec!r}")
    return rec["obs_perm"], rec["obs_sign"], rec["act_sign"]


def _architecture(actor: Actor, obs_dim: int) -> dict[str, Any]:
    linears = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
    acts = [type(m).__name__.lower() for m in actor.net if not isinstance(m, torch.nn.Linear)]
    return {
        "obs_dim": int(obs_dim),
        "act_dim": int(linears[-1].out_features),
        "hidden_sizes": [int(m.out_features) for m in linears[:-1]],
        "activation": acts[0] if acts else "relu",
        "output": "action_scale * tanh",
        "action_scale": float(actor.action_scale),
        "mirror": None if actor.mirror is None else dict(zip(("obs_perm", "obs_sign", "act_sign"),
                                                             (list(m) for m in actor.mirror))),
    }


# ---------------------------------------------------------------------------- history

CURVE_COLUMNS = (
    "kind", "env_steps", "updates", "wall_s", "episode_return", "env_return", "length", "success",
    "terminated", "max_abs_lat_acc_g", "max_abs_lat_acc_proxy_g", "distance_m", "passed",
)


@dataclasses.dataclass
class TrainingHistory:
    """Learning curves and a summary of one ``train_ddpg`` run.

    episodes: one row per finished training episode (env steps and updates so far, wall time,
      return under the training reward and under the env's reward, length, success, max |a_y|
      both measures [g], distance [m]); evals: one row per deterministic evaluation (its
      metrics, e.g. passed, max |a_y|); summary: totals, rates, why training stopped.
    """

    episodes: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    evals: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    summary: dict[str, Any] = dataclasses.field(default_factory=dict)

    def to_csv_text(self) -> str:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=CURVE_COLUMNS, extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        rows = [dict(r, kind="episode") for r in self.episodes] + [dict(r, kind="eval") for r in self.evals]
        rows.sort(key=lambda r: (r.get("env_steps", 0), r["kind"]))
        for r in rows:
            writer.writerow({k: _fmt(r.get(k, "")) for k in CURVE_COLUMNS})
        return buf.getvalue()

    def to_csv(self, path: str | Path) -> Path:
        """Write episode and evaluation rows (``kind`` column) as one CSV, atomically."""
        return atomic_write_text(path, self.to_csv_text())

    @property
    def last_eval(self) -> dict[str, Any] | None:
        return self.evals[-1] if self.evals else None


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return f"{v:.6g}"
    return v


# ---------------------------------------------------------------------------- env glue


def _is_same_step(venv: gym.vector.VectorEnv) -> bool:
    mode = (getattr(venv, "metadata", None) or {}).get("autoreset_mode")
    return mode == gym.vector.AutoresetMode.SAME_STEP or str(getattr(mode, "value", mode)).lower() == "same-step"


def _build_env(env: Any, num_envs: int, seed: int) -> tuple[gym.vector.VectorEnv, Any, bool]:
    """(vector env, env config or id for evaluation, whether we own and must close it)."""
    if isinstance(env, gym.vector.VectorEnv):
        if not _is_same_step(env):
            raise ValueError(f"train_ddpg: the vector env must use SAME_STEP autoreset, its metadata says "
                             f"{env.metadata.get('autoreset_mode')!r}")
        return env, None, False
    if isinstance(env, str):
        try:
            venv = gym.make_vec(env, num_envs=num_envs, vectorization_mode="vector_entry_point")
        except Exception:  # no vector entry point registered: fall back to a synchronous wrapper
            venv = gym.make_vec(env, num_envs=num_envs, vectorization_mode="sync",
                                vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP})
        if not _is_same_step(venv):
            raise ValueError(f"train_ddpg: {env!r} does not give a SAME_STEP vector env")
        return venv, env, True
    from ..rollout.envs import make_vector_env  # an EnvConfig: the built-in simulator or SCR clients

    return make_vector_env(env, num_envs=num_envs, seed=seed), env, True


def _default_evaluator(env_spec: Any, seed: int) -> Callable[["Policy"], dict[str, Any]] | None:
    """Deterministic course run + comfort test (0.3 g, physical) for sim envs."""
    if env_spec is None:
        return None
    from ..rollout import comfort_test, rollout_course

    def evaluate(policy: Policy) -> dict[str, Any]:
        if isinstance(env_spec, str):
            venv = gym.make_vec(env_spec, num_envs=1, vectorization_mode="vector_entry_point")
            try:
                traj = rollout_course(policy, venv, num_cars=1, seed=seed)[0]
            finally:
                venv.close()
        else:
            traj = rollout_course(policy, env_spec, num_cars=1, seed=seed)[0]
        return comfort_test(traj).to_dict()

    return evaluate


def _check_mirror_task(env_spec: Any, act_space: gym.spaces.Box) -> None:
    """``mirror_actor`` flips the sign of the action: the action range must be symmetric, and
    the env's range finders (when its config is known) must have a mirror."""
    low, high = np.asarray(act_space.low, dtype=np.float64), np.asarray(act_space.high, dtype=np.float64)
    if not np.array_equal(low, -high):
        raise ConfigError(f"DDPGConfig.mirror_actor = True: the action space [{low.tolist()}, {high.tolist()}] is not "
                          "symmetric about 0, so the mirrored steering −a is not the same action")
    angles = getattr(env_spec, "track_angles_deg", None)
    if angles is not None:
        from ..sim.observation import mirror_map

        try:
            mirror_map(tuple(angles))
        except ValueError as exc:
            raise ConfigError(f"DDPGConfig.mirror_actor = True: env.track_angles_deg: {exc}") from exc


def _reward_record(reward: Any, env_spec: Any) -> dict[str, Any]:
    if reward is None:
        name = getattr(env_spec, "reward", None) if env_spec is not None and not isinstance(env_spec, str) else None
        return {"source": "env", "name": name if isinstance(name, str) else (env_spec if isinstance(env_spec, str) else "env")}
    desc = getattr(reward, "describe", None)
    rec = {"source": "callable", "name": getattr(reward, "name", None) or getattr(reward, "__qualname__", type(reward).__name__)}
    if callable(desc):
        rec["details"] = desc()
    return rec


def _segment_seed(seed: int, segment: int) -> int:
    return int(np.random.SeedSequence([int(seed), 0xE57, int(segment)]).generate_state(1)[0] % (2**31 - 1))


# ---------------------------------------------------------------------------- trainer


def train_ddpg(
    env: Any,
    config: DDPGConfig,
    *,
    reward: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
    seed: int = 0,
    callback: Callable[[dict[str, Any]], bool | None] | None = None,
    checkpoint: str | Path | None = None,
    progress: bool = True,
    evaluator: Callable[[Policy], Mapping[str, Any]] | None = None,
    curves: str | Path | None = None,
    comfort_info: bool = True,
) -> tuple[Policy, TrainingHistory]:
    """Train DDPG on ``env`` and return the deterministic policy and its learning curves.

    env: a gymnasium env id, a ``comfort_irl.sim.EnvConfig``, or a built SAME_STEP
      ``gymnasium.vector.VectorEnv`` (used as is; ``config.num_envs`` is then ignored).
    reward: optional ``reward(obs, next_obs, terminated, success) -> (N,)`` on RAW observation
      batches, replacing the env's reward (the shaped-reward stage passes its reward model).
    callback: called with event dicts (``event`` = "episode" | "eval" | "checkpoint", counters,
      metrics); returning True stops training.
    checkpoint: a file stem; if STEM.json exists training resumes from it (a corrupt or
      mismatched checkpoint raises ``CheckpointError`` naming the file and field), and it is
      rewritten at every segment boundary.
    evaluator: ``evaluator(policy) -> metrics`` run every ``config.eval_interval`` env steps;
      default for sim envs: a noise-free course run and the 0.3 g comfort test. With
      ``config.stop_on_pass`` training stops at the first evaluation with ``passed`` true.
    curves: CSV path for the learning curves (written at checkpoints and at the end; default
      STEM.curves.csv beside a checkpoint).
    comfort_info: read the env's lateral-acceleration infos for the episode curves. False: never
      read them (the curves hold NaN), so a stage that must not see the comfort measure provably
      does not; the default evaluator reads them, so pass your own ``evaluator`` then.
    """
    if not isinstance(config, DDPGConfig):
        raise TypeError(f"train_ddpg: config must be a DDPGConfig, got {type(config).__name__}")
    torch.set_num_threads(config.torch_threads)
    t_start = time.perf_counter()
    venv, env_spec, own_env = _build_env(env, config.num_envs, seed)
    try:
        if not comfort_info and evaluator is None and config.eval_interval > 0:
            raise ValueError("train_ddpg: comfort_info=False needs an evaluator of your own (the default one runs the "
                             "comfort test)")
        return _train(venv, env_spec, config, reward, int(seed), callback, checkpoint, progress,
                      evaluator, curves, t_start, comfort_info)
    finally:
        if own_env:
            venv.close()


def _train(venv, env_spec, cfg: DDPGConfig, reward, seed, callback, checkpoint, progress, evaluator,
           curves, t_start, comfort_info=True) -> tuple[Policy, TrainingHistory]:
    n = int(venv.num_envs)
    obs_space = venv.single_observation_space
    act_space = venv.single_action_space
    obs_dim = int(np.prod(obs_space.shape))
    act_dim = int(np.prod(act_space.shape))
    if cfg.obs_normalization == "torcs":
        base = ObsNormalizer.torcs().dim
        if obs_dim < base:
            raise ValueError(f"train_ddpg: obs_normalization 'torcs' needs the 31 sensors first, the env has {obs_dim} features")
        normalizer = ObsNormalizer.torcs(extra=obs_dim - base)
    else:
        normalizer = ObsNormalizer.identity(obs_dim)
    if evaluator is None:
        evaluator = _default_evaluator(env_spec, seed)
    reward_rec = _reward_record(reward, env_spec)

    if cfg.mirror_actor:
        _check_mirror_task(env_spec, act_space)
    torch.manual_seed(seed)
    learner = Learner(cfg, obs_dim, act_dim)
    buffer = ReplayBuffer(cfg.buffer_size, obs_dim, act_dim)
    sample_gen = torch.Generator().manual_seed(seed + 1)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xD06]))
    noise = ExplorationNoise(cfg.noise, n, act_dim, cfg.noise_sigma, cfg.noise_theta)
    history = TrainingHistory()
    counters = {"env_steps": 0, "vector_steps": 0, "updates": 0, "segment": 0, "update_credit": 0.0,
                "next_eval": cfg.eval_interval, "elapsed_s": 0.0, "num_envs": n}
    ckpt_stem = Path(checkpoint) if checkpoint is not None else None
    if curves is None and ckpt_stem is not None:
        curves = ckpt_stem.with_name(ckpt_stem.name + ".curves.csv")
    base_meta = {
        "config": to_dict(cfg), "config_hash": config_hash(_learning_part(cfg)), "seed": seed,
        "reward": reward_rec, "obs_dim": obs_dim, "act_dim": act_dim, "num_envs": n,
    }
    if ckpt_stem is not None and ckpt_stem.with_suffix(".json").exists():
        _load_checkpoint(ckpt_stem, base_meta, learner, buffer, sample_gen, rng, noise, history, counters)
    elapsed_before = float(counters["elapsed_s"])
    t0 = time.perf_counter()

    def elapsed() -> float:
        return elapsed_before + (time.perf_counter() - t0)

    def make_policy() -> Policy:
        actor = Actor(obs_dim, act_dim, tuple(cfg.hidden_sizes), cfg.activation, action_scale=cfg.action_scale,
                      mirror=learner.actor.mirror)
        actor.load_state_dict(learner.actor.state_dict())
        return Policy(actor, normalizer, {**base_meta})

    obs, _ = venv.reset(seed=_segment_seed(seed, counters["segment"]))
    obs = np.asarray(obs, dtype=np.float32).reshape(n, obs_dim)
    obs_n = normalizer(obs)
    ep = _EpisodeStats(n)
    stop_reason = None
    bar = tqdm(total=cfg.total_env_steps, initial=min(counters["env_steps"], cfg.total_env_steps), disable=not progress,
               unit="step", desc=f"ddpg seed {seed}", dynamic_ncols=True, leave=False)
    low, high = act_space.low.reshape(act_dim), act_space.high.reshape(act_dim)
    no_comfort = np.full(n, np.nan)
    from ..vector import info_array, true_next_obs

    try:
        while True:
            if counters["env_steps"] >= cfg.total_env_steps:
                stop_reason = "total_env_steps"
                break
            if cfg.time_budget_s > 0 and elapsed() >= cfg.time_budget_s:
                stop_reason = "time_budget_s"
                break
            # act: the action in units of action_scale, in [-1, 1] (buffer, critic and noise use it)
            if cfg.warmup_random and counters["env_steps"] < cfg.warmup_steps:
                act = rng.uniform(-1.0, 1.0, (n, act_dim))
            else:
                act = learner.act(obs_n)
                if not np.all(np.isfinite(act)):  # the networks diverged: stop, say so, never step the env with NaN
                    stop_reason = "diverged"
                    break
                act = act + noise.sample(rng, cfg.noise_scale(counters["env_steps"]))
            act = np.clip(act, -1.0, 1.0)
            env_act = (low + (cfg.action_scale * act + 1.0) * 0.5 * (high - low)).astype(np.float32)
            next_obs, r_env, term, trunc, info = venv.step(env_act)
            term = np.asarray(term, dtype=bool).reshape(n)
            trunc = np.asarray(trunc, dtype=bool).reshape(n)
            ended = term | trunc
            any_ended = bool(ended.any())
            next_obs = np.asarray(next_obs, dtype=np.float32).reshape(n, obs_dim)
            true_next = true_next_obs(info, next_obs, ended)
            success = info_array(info, "success", n, ended, default=0.0) > 0.5
            r_env = np.asarray(r_env, dtype=np.float64).reshape(n)
            r = r_env if reward is None else np.asarray(reward(obs, true_next, term, success), dtype=np.float64).reshape(n)
            # next_obs normalised is the next step's input; true_next is next_obs unless a car ended
            next_n = normalizer(next_obs)
            true_next_n = normalizer(true_next) if any_ended else next_n
            buffer.add(obs_n, act, r * cfg.reward_scale, true_next_n, term.astype(np.float32))
            counters["env_steps"] += n
            counters["vector_steps"] += 1
            lat = info_array(info, "lat_acc_g", n, ended) if comfort_info else no_comfort
            proxy = info_array(info, "lat_acc_proxy_g", n, ended) if comfort_info else no_comfort
            ep.step(r, r_env, lat, proxy, info_array(info, "distRaced", n, ended))
            bar.update(n)
            if any_ended:
                rows = ep.finish(ended, term, success, counters, elapsed())
                history.episodes.extend(rows)
                noise.reset(ended)
                last = rows[-1]
                bar.set_postfix(ret=f"{last['episode_return']:.1f}", ok=int(last["success"]),
                                ay=f"{last['max_abs_lat_acc_g']:.2f}g", refresh=False)
                if callback is not None and any(callback({"event": "episode", **row}) for row in rows):
                    stop_reason = "callback"
            obs, obs_n = next_obs, next_n

            if counters["env_steps"] >= cfg.warmup_steps and buffer.size >= cfg.batch_size:
                counters["update_credit"] += cfg.updates_per_step
                due = 0
                while counters["update_credit"] >= 1.0:
                    due += 1
                    counters["update_credit"] -= 1.0
                learner.update_sampled(buffer, sample_gen, cfg.batch_size, due)  # one draw for all of them
                counters["updates"] += due

            if evaluator is not None and cfg.eval_interval > 0 and counters["env_steps"] >= counters["next_eval"]:
                counters["next_eval"] += cfg.eval_interval * max(1, math.ceil(
                    (counters["env_steps"] - counters["next_eval"] + 1) / cfg.eval_interval))
                metrics = dict(evaluator(make_policy()))
                row = {"env_steps": counters["env_steps"], "updates": counters["updates"], "wall_s": elapsed(), **metrics}
                history.evals.append(row)
                bar.set_postfix(eval_ok=int(bool(metrics.get("passed"))),
                                eval_ay=f"{metrics.get('max_abs_lat_acc_g', float('nan')):.2f}g", refresh=False)
                if callback is not None and callback({"event": "eval", **row}):
                    stop_reason = "callback"
                if cfg.stop_on_pass and metrics.get("passed"):
                    stop_reason = stop_reason or "passed"
            if stop_reason:
                break

            if counters["vector_steps"] % cfg.checkpoint_interval == 0:
                counters["segment"] += 1
                noise.reset()
                ep.reset()
                obs, _ = venv.reset(seed=_segment_seed(seed, counters["segment"]))
                obs = np.asarray(obs, dtype=np.float32).reshape(n, obs_dim)
                obs_n = normalizer(obs)
                if ckpt_stem is not None:
                    counters["elapsed_s"] = elapsed()
                    _save_checkpoint(ckpt_stem, base_meta, learner, buffer, sample_gen, rng, noise, history, counters)
                    if curves is not None:
                        history.to_csv(curves)
                if callback is not None and callback({"event": "checkpoint", **counters}):
                    stop_reason = "callback"
                    break
    finally:
        bar.close()

    wall = elapsed()
    run_wall = time.perf_counter() - t0
    history.summary = {
        "stop_reason": stop_reason, "env_steps": counters["env_steps"], "updates": counters["updates"],
        "vector_steps": counters["vector_steps"], "wall_s": wall, "setup_s": t0 - t_start,
        "env_steps_per_s": counters["env_steps"] / wall if wall > 0 else float("nan"),
        "updates_per_s": counters["updates"] / wall if wall > 0 else float("nan"),
        "episodes": len(history.episodes), "evals": len(history.evals), "run_wall_s": run_wall,
    }
    if curves is not None:
        history.to_csv(curves)
    policy = make_policy()
    policy.meta["training"] = dict(history.summary)
    if history.evals:
        policy.meta["metrics"] = {k: v for k, v in history.evals[-1].items()}
    return policy, history


class _EpisodeStats:
    """Running per-car episode accumulators, vectorised over the N cars."""

    def __init__(self, n: int):
        self.n = n
        self.reset()

    def reset(self) -> None:
        n = self.n
        self.ret = np.zeros(n)
        self.env_ret = np.zeros(n)
        self.length = np.zeros(n, dtype=np.int64)
        self.max_lat = np.full(n, np.nan)  # np.fmax keeps NaN only while every value read is NaN
        self.max_proxy = np.full(n, np.nan)
        self.dist = np.zeros(n)

    def step(self, r, r_env, lat, proxy, dist) -> None:
        self.ret += r
        self.env_ret += r_env
        self.length += 1
        self.max_lat = np.fmax(self.max_lat, np.abs(lat))
        self.max_proxy = np.fmax(self.max_proxy, np.abs(proxy))
        self.dist = np.where(np.isfinite(dist), dist, self.dist)

    def finish(self, ended, term, success, counters, wall) -> list[dict[str, Any]]:
        rows = []
        for i in np.flatnonzero(ended):
            rows.append({
                "env_steps": counters["env_steps"], "updates": counters["updates"], "wall_s": wall,
                "car": int(i), "episode_return": float(self.ret[i]), "env_return": float(self.env_ret[i]),
                "length": int(self.length[i]), "success": bool(success[i]), "terminated": bool(term[i]),
                "max_abs_lat_acc_g": float(self.max_lat[i]), "max_abs_lat_acc_proxy_g": float(self.max_proxy[i]),
                "distance_m": float(self.dist[i]),
            })
        for arr in (self.ret, self.env_ret, self.length, self.dist):
            arr[ended] = 0
        self.max_lat[ended] = np.nan
        self.max_proxy[ended] = np.nan
        return rows


# ---------------------------------------------------------------------------- checkpoints


def _learning_part(cfg: DDPGConfig) -> dict[str, Any]:
    return {k: v for k, v in to_dict(cfg).items() if k not in RUN_LENGTH_KEYS}


def _save_checkpoint(stem: Path, base_meta, learner: Learner, buffer: ReplayBuffer, gen: torch.Generator,
                     rng: np.random.Generator, noise: ExplorationNoise, history: TrainingHistory,
                     counters: dict[str, Any]) -> None:
    tensors: dict[str, Any] = dict(learner.tensors())
    tensors["buffer.data"] = buffer.state_arrays()["data"]
    tensors["rng.torch_sample"] = gen.get_state()
    tensors["rng.torch_global"] = torch.get_rng_state()  # the spatial smoothness term draws from it
    tensors["noise.state"] = noise.state
    meta = {
        "format": CHECKPOINT_FORMAT, **base_meta, "counters": dict(counters),
        "buffer": {"ptr": buffer.ptr, "size": buffer.size, "capacity": buffer.capacity, "width": buffer.width},
        "rng_numpy": rng.bit_generator.state,
        "history": {"episodes": history.episodes, "evals": history.evals},
    }
    save_model(stem, tensors, meta)


def _load_checkpoint(stem: Path, base_meta, learner: Learner, buffer: ReplayBuffer, gen: torch.Generator,
                     rng: np.random.Generator, noise: ExplorationNoise, history: TrainingHistory,
                     counters: dict[str, Any]) -> None:
    sidecar = stem.with_suffix(".json")
    weights = str(stem.with_suffix(".safetensors"))
    try:
        arrays, meta = load_model(stem)
    except ArtifactError as exc:
        raise CheckpointError(f"checkpoint {exc}") from exc
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{sidecar}: format {meta.get('format')!r}, expected {CHECKPOINT_FORMAT!r}")
    for key in ("seed", "obs_dim", "act_dim", "num_envs", "reward"):
        if meta.get(key) != base_meta[key]:
            raise CheckpointError(f"{sidecar}: checkpoint was written with {key} = {meta.get(key)!r}, "
                                  f"this run has {base_meta[key]!r}")
    saved_cfg = {k: v for k, v in (meta.get("config") or {}).items() if k not in RUN_LENGTH_KEYS}
    now_cfg = _learning_part(from_dict(DDPGConfig, base_meta["config"]))
    if saved_cfg != now_cfg:
        diffs = sorted(k for k in set(saved_cfg) | set(now_cfg) if saved_cfg.get(k) != now_cfg.get(k))
        detail = ", ".join(f"{k}: {saved_cfg.get(k)!r} vs {now_cfg.get(k)!r}" for k in diffs)
        raise CheckpointError(f"{sidecar}: checkpoint config differs from this run's ({detail})")
    required = ("buffer.data", "rng.torch_sample", "noise.state")
    missing = [k for k in required if k not in arrays]
    if missing:
        raise CheckpointError(f"{weights}: missing tensor(s) {missing}")
    try:
        learner.load_tensors(arrays, weights)
    except ValueError as exc:
        raise CheckpointError(str(exc)) from exc
    try:
        b = meta["buffer"]
        buffer.load_state(arrays["buffer.data"], int(b["ptr"]), int(b["size"]))
        gen.set_state(torch.from_numpy(np.array(arrays["rng.torch_sample"], dtype=np.uint8)))
        if "rng.torch_global" in arrays:
            torch.set_rng_state(torch.from_numpy(np.array(arrays["rng.torch_global"], dtype=np.uint8)))
        rng.bit_generator.state = meta["rng_numpy"]
        if arrays["noise.state"].shape != noise.state.shape:
            raise ValueError(f"noise state shape {arrays['noise.state'].shape}, expected {noise.state.shape}")
        noise.state[:] = arrays["noise.state"]
        loaded = meta["counters"]
        for k in ("env_steps", "vector_steps", "updates", "segment", "next_eval"):
            counters[k] = int(loaded[k])
        counters["update_credit"] = float(loaded["update_credit"])
        counters["elapsed_s"] = float(loaded["elapsed_s"])
        history.episodes = list(meta["history"]["episodes"])
        history.evals = list(meta["history"]["evals"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{sidecar}: bad checkpoint field ({type(exc).__name__}: {exc})") from exc
