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

Parts: ``policy.Policy`` (the result, save/load), ``history.TrainingHistory`` (the curves),
``checkpoint`` (save, check, restore), ``events`` (the run's counters, the callback's events);
this module holds the config and the training loop (``_Run``: collect, update, evaluate, checkpoint).

Checkpoints and resume: training runs in *segments* of ``checkpoint_interval`` vector steps.
At every segment boundary the checkpoint is written (atomically: networks, target networks,
optimiser states, replay buffer rows, RNG states, counters, history) and the vector env is
reset with a seed derived from (seed, segment). Because the reset happens whether or not the
run was interrupted, a resumed run reproduces the uninterrupted one exactly, without having to
save the simulator's internal state. The cost: an episode running across a boundary is cut
there (its transitions are kept, bootstrapped like a time-limit truncation).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any, Callable, Literal, Mapping

import gymnasium as gym
import numpy as np
import torch

from ..config import ConfigError, config_hash, field, from_dict, to_dict
from ..progress import Progress
from ..rollout.normalization import ObsNormalizer
from ..vector import info_array, true_next_obs
from .checkpoint import learning_part, load_checkpoint, save_checkpoint
from .events import Counters, EventKind, TrainingEvent
from .history import EpisodeStats, TrainingHistory
from .learner import Learner
from .networks import Actor
from .noise import ExplorationNoise
from .policy import Policy
from .replay import ReplayBuffer

__all__ = ["DDPGConfig", "TrainingEvent", "train_ddpg", "evaluation_env_config"]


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
    noise: Literal["ou", "gaussian", "pink"] = field(
        "gaussian", "exploration noise: Ornstein-Uhlenbeck, Gaussian (white), or pink (power spectrum 1/f, drawn per "
                    "episode: Eberhard et al., ICLR 2023); σ is its standard deviation")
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
        0.0, "σ of the spatial perturbation on the range finders track1..19 alone (normalised units; 0: smooth_sigma): "
             "a larger σ there keeps the steering from following the finders' jumps (41 → 200 m where a ray leaves a wall)")
    mirror_actor: bool = field(
        False, "left-right equivariant actor, μ(M s) = −μ(s) for the sensors' mirror M (the car is symmetric): a centred "
               "car between symmetric walls steers 0; needs symmetric range-finder angles and one steering action")
    obs_normalization: Literal["torcs", "identity"] = field(
        "torcs", "observation normaliser: the shared fixed TORCS scales, or identity (toy tasks)")
    total_env_steps: int = field(120_000, "stop after this many env (car) steps")
    time_budget_s: float = field(0.0, "stop after this much wall time [s] (0: no limit)")
    eval_interval: int = field(4_000, "env steps between deterministic evaluations (0: never)")
    stop_on_pass: bool = field(True, "stop as soon as an evaluation reports passed = True")
    checkpoint_interval: int = field(5_000, "vector steps per segment: checkpoint + env reset")
    torch_threads: int = field(1, "torch intra-op threads of a training process (its cells run in parallel processes)")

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
        need(self.noise in ("ou", "gaussian", "pink"), "noise", "'ou', 'gaussian' or 'pink'")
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


# ---------------------------------------------------------------------------- history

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


def evaluation_env_config(env_spec: Any, num_envs: int) -> Any:
    """The env the evaluations drive: the training env's, except on an SCR server, where the
    training cars hold ports PORT..PORT+num_envs-1 while an evaluation runs, so it drives the car
    on PORT+num_envs (serve num_envs + 1 cars; a second client on a training car's port would
    take that car over)."""
    import dataclasses

    from ..sim.address import SimulatorAddress

    sim = getattr(env_spec, "simulator", None)
    if not isinstance(sim, str) or SimulatorAddress.parse(sim).builtin:
        return env_spec
    return dataclasses.replace(env_spec, simulator=str(SimulatorAddress.parse(sim).shifted(num_envs)))


def _default_evaluator(env_spec: Any, seed: int) -> Callable[["Policy"], dict[str, Any]] | None:
    """Deterministic course run + comfort test by ``rollout.ComfortConfig()`` (the [comfort]
    default) for sim envs; a pipeline stage passes its own evaluator."""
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
    callback: Callable[[TrainingEvent], bool | None] | None = None,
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
    callback: called with a ``TrainingEvent`` (kind "episode" | "eval" | "checkpoint", env steps,
      the curve row or counters); returning True stops training.
    checkpoint: a file stem; if STEM.json exists training resumes from it (a corrupt or
      mismatched checkpoint raises ``CheckpointError`` naming the file and field), and it is
      rewritten at every segment boundary.
    evaluator: ``evaluator(policy) -> metrics`` run every ``config.eval_interval`` env steps;
      default for sim envs: a noise-free course run and the comfort test of ``ComfortConfig()``. With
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
        run = _Run(venv, env_spec, config, int(seed), reward=reward, evaluator=evaluator, comfort_info=comfort_info,
                   checkpoint=checkpoint, curves=curves, t_start=t_start)
        return run.train(callback, progress)
    finally:
        if own_env:
            venv.close()


def _normalizer(cfg: DDPGConfig, env_spec: Any, obs_dim: int) -> ObsNormalizer:
    """``cfg.obs_normalization``'s normaliser: the fixed TORCS scales for the env's K-frame state
    (``EnvConfig.frames``, its encoding; features past the K frames pass unscaled), or identity."""
    if cfg.obs_normalization != "torcs":
        return ObsNormalizer.identity(obs_dim)
    frames = int(getattr(env_spec, "frames", 1) or 1)
    base = ObsNormalizer.torcs(frames=frames).dim
    if obs_dim < base:
        raise ValueError(f"train_ddpg: obs_normalization 'torcs' needs {frames} frame(s) of the 31 sensors first, the env "
                         f"has {obs_dim} features")
    return ObsNormalizer.torcs(extra=obs_dim - base, frames=frames, encoding=getattr(env_spec, "frame_encoding", "stack"))


class _Run:
    """One training run, split as SB3 splits ``learn``: ``collect`` one vector step into the replay
    buffer, ``update`` the networks, ``evaluate`` when due, ``checkpoint`` at a segment boundary.
    ``train`` loops over the four and says why it stopped."""

    def __init__(self, venv: gym.vector.VectorEnv, env_spec: Any, cfg: DDPGConfig, seed: int, *, reward, evaluator,
                 comfort_info: bool, checkpoint: str | Path | None, curves: str | Path | None, t_start: float):
        self.venv, self.cfg, self.seed, self.reward, self.comfort_info = venv, cfg, seed, reward, comfort_info
        self.n = n = int(venv.num_envs)
        act_space = venv.single_action_space
        self.obs_dim = obs_dim = int(np.prod(venv.single_observation_space.shape))
        self.act_dim = act_dim = int(np.prod(act_space.shape))
        self.normalizer = _normalizer(cfg, env_spec if env_spec is not None else getattr(venv, "cfg", None), obs_dim)
        self.evaluator = evaluator if evaluator is not None else _default_evaluator(evaluation_env_config(env_spec, n), seed)
        reward_rec = _reward_record(reward, env_spec)
        if cfg.mirror_actor:
            _check_mirror_task(env_spec, act_space)
        # the draw order of this seeded state is part of every result: networks first, then the generators
        torch.manual_seed(seed)
        self.learner = Learner(cfg, obs_dim, act_dim)
        self.buffer = ReplayBuffer(cfg.buffer_size, obs_dim, act_dim)
        self.sample_gen = torch.Generator().manual_seed(seed + 1)
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 0xD06]))
        spec = env_spec if env_spec is not None else getattr(venv, "cfg", None)
        self.noise = ExplorationNoise(cfg.noise, n, act_dim, cfg.noise_sigma, cfg.noise_theta,
                                      horizon=int(getattr(spec, "max_episode_steps", 2500)))
        self.history = TrainingHistory()
        self.counters = Counters(next_eval=cfg.eval_interval, num_envs=n)
        self.ckpt_stem = Path(checkpoint) if checkpoint is not None else None
        if curves is None and self.ckpt_stem is not None:
            curves = self.ckpt_stem.with_name(self.ckpt_stem.name + ".curves.csv")
        self.curves = curves
        self.base_meta = {
            "config": to_dict(cfg), "config_hash": config_hash(learning_part(cfg)), "seed": seed,
            "reward": reward_rec, "obs_dim": obs_dim, "act_dim": act_dim, "num_envs": n,
        }
        if self.ckpt_stem is not None and self.ckpt_stem.with_suffix(".json").exists():
            load_checkpoint(self.ckpt_stem, self.base_meta, *self._saved_state(),
                            learning_part(from_dict(DDPGConfig, self.base_meta["config"])))
        self.low, self.high = act_space.low.reshape(act_dim), act_space.high.reshape(act_dim)
        self.episodes = EpisodeStats(n)
        self.no_comfort = np.full(n, np.nan)  # comfort_info=False: the curves never hold the comfort measure
        self.callback: Callable[[TrainingEvent], bool | None] | None = None
        self.bar: Any = None
        self.elapsed_before = self.counters.elapsed_s
        self.t0 = time.perf_counter()
        self.setup_s = self.t0 - t_start

    def _saved_state(self) -> tuple:
        """What a checkpoint holds, in ``save_checkpoint``'s and ``load_checkpoint``'s argument order."""
        return self.learner, self.buffer, self.sample_gen, self.rng, self.noise, self.history, self.counters

    def elapsed(self) -> float:
        """Training wall time [s], including the runs this one resumed."""
        return self.elapsed_before + (time.perf_counter() - self.t0)

    def policy(self) -> Policy:
        """The deterministic policy of the actor as it is now (a copy: training goes on)."""
        cfg = self.cfg
        actor = Actor(self.obs_dim, self.act_dim, tuple(cfg.hidden_sizes), cfg.activation, action_scale=cfg.action_scale,
                      mirror=self.learner.actor.mirror)
        actor.load_state_dict(self.learner.actor.state_dict())
        return Policy(actor, self.normalizer, {**self.base_meta})

    def _tell(self, kind: EventKind, row: Mapping[str, Any]) -> bool:
        """Pass an event to the callback; True: it asks to stop."""
        return self.callback is not None and bool(self.callback(TrainingEvent.of(kind, row)))

    def _reset_env(self) -> None:
        """Reset all cars with the segment's seed: a resumed run starts its segment as the uninterrupted one did."""
        obs, _ = self.venv.reset(seed=_segment_seed(self.seed, self.counters.segment))
        self.obs = np.asarray(obs, dtype=np.float32).reshape(self.n, self.obs_dim)
        self.obs_n = self.normalizer(self.obs)

    def train(self, callback: Callable[[TrainingEvent], bool | None] | None, progress: bool) -> tuple[Policy, TrainingHistory]:
        cfg = self.cfg
        self.callback = callback
        self._reset_env()
        self.bar = Progress(cfg.total_env_steps, f"ddpg seed {self.seed}", "step", enabled=progress, leave=False,
                            initial=min(self.counters.env_steps, cfg.total_env_steps), early_stop=True)
        try:
            while True:
                stop = self._budget_spent()
                if stop:
                    break
                stop = self.collect()
                if stop == "diverged":
                    break
                self.update()
                evaluated = self.evaluate()  # due evaluations run even when an episode's callback asked to stop
                stop = stop or evaluated
                if stop:
                    break
                if self.counters.vector_steps % cfg.checkpoint_interval == 0:
                    stop = self.checkpoint()
                    if stop:
                        break
        finally:
            self.bar.close()
        return self._finish(stop)

    def _budget_spent(self) -> str | None:
        if self.counters.env_steps >= self.cfg.total_env_steps:
            return "total_env_steps"
        if self.cfg.time_budget_s > 0 and self.elapsed() >= self.cfg.time_budget_s:
            return "time_budget_s"
        return None

    def _action(self) -> np.ndarray | None:
        """The exploring action in units of action_scale, in [-1, 1] (buffer, critic and noise use it);
        None when the networks diverged (the env is never stepped with NaN)."""
        cfg, env_steps = self.cfg, self.counters.env_steps
        if cfg.warmup_random and env_steps < cfg.warmup_steps:
            act = self.rng.uniform(-1.0, 1.0, (self.n, self.act_dim))
        else:
            act = self.learner.act(self.obs_n)
            if not np.all(np.isfinite(act)):
                return None
            act = act + self.noise.sample(self.rng, cfg.noise_scale(env_steps))
        return np.clip(act, -1.0, 1.0)

    def collect(self) -> str | None:
        """Step all cars once and store their transitions; None, "diverged" (nothing stepped) or
        "callback" (an episode's callback asked to stop)."""
        cfg, n, obs_dim = self.cfg, self.n, self.obs_dim
        act = self._action()
        if act is None:
            return "diverged"
        env_act = (self.low + (cfg.action_scale * act + 1.0) * 0.5 * (self.high - self.low)).astype(np.float32)
        next_obs, r_env, term, trunc, info = self.venv.step(env_act)
        term = np.asarray(term, dtype=bool).reshape(n)
        ended = term | np.asarray(trunc, dtype=bool).reshape(n)
        any_ended = bool(ended.any())
        next_obs = np.asarray(next_obs, dtype=np.float32).reshape(n, obs_dim)
        true_next = true_next_obs(info, next_obs, ended)
        success = info_array(info, "success", n, ended, default=0.0) > 0.5
        r_env = np.asarray(r_env, dtype=np.float64).reshape(n)
        r = r_env if self.reward is None else np.asarray(self.reward(self.obs, true_next, term, success),
                                                         dtype=np.float64).reshape(n)
        # next_obs normalised is the next step's input; true_next is next_obs unless a car ended
        next_n = self.normalizer(next_obs)
        true_next_n = self.normalizer(true_next) if any_ended else next_n
        self.buffer.add(self.obs_n, act, r * cfg.reward_scale, true_next_n, term.astype(np.float32))
        self.counters.env_steps += n
        self.counters.vector_steps += 1
        lat = info_array(info, "lat_acc_g", n, ended) if self.comfort_info else self.no_comfort
        proxy = info_array(info, "lat_acc_proxy_g", n, ended) if self.comfort_info else self.no_comfort
        self.episodes.step(r, r_env, lat, proxy, info_array(info, "distRaced", n, ended))
        self.bar.update(n)
        stop = self._episodes_ended(ended, term, success) if any_ended else None
        self.obs, self.obs_n = next_obs, next_n
        return stop

    def _episodes_ended(self, ended: np.ndarray, term: np.ndarray, success: np.ndarray) -> str | None:
        """Record the finished episodes and tell the callback, one event per car until one asks to stop."""
        c = self.counters
        rows = self.episodes.finish(ended, term, success, c.env_steps, c.updates, self.elapsed())
        self.history.episodes.extend(rows)
        self.noise.reset(ended)
        last = rows[-1]
        self.bar.set_postfix(ret=f"{last['episode_return']:.1f}", ok=int(last["success"]),
                             ay=f"{last['max_abs_lat_acc_g']:.2f}g", refresh=False)
        return "callback" if any(self._tell("episode", row) for row in rows) else None

    def update(self) -> None:
        """After warm-up, updates_per_step gradient updates per vector step (fractions carry over), from one draw."""
        cfg, c = self.cfg, self.counters
        if c.env_steps < cfg.warmup_steps or self.buffer.size < cfg.batch_size:
            return
        c.update_credit += cfg.updates_per_step
        due = 0
        while c.update_credit >= 1.0:  # counted down one by one: the float credit is saved in checkpoints
            due += 1
            c.update_credit -= 1.0
        self.learner.update_sampled(self.buffer, self.sample_gen, cfg.batch_size, due)
        c.updates += due

    def evaluate(self) -> str | None:
        """Evaluate the deterministic policy when due; None, "callback" (its callback asked to stop) or
        "passed" (it passed and config.stop_on_pass)."""
        cfg, c = self.cfg, self.counters
        if self.evaluator is None or cfg.eval_interval <= 0 or c.env_steps < c.next_eval:
            return None
        # the next multiple of eval_interval past now (several are skipped when a vector step spans them)
        c.next_eval += cfg.eval_interval * max(1, math.ceil((c.env_steps - c.next_eval + 1) / cfg.eval_interval))
        metrics = dict(self.evaluator(self.policy()))
        row = {"env_steps": c.env_steps, "updates": c.updates, "wall_s": self.elapsed(), **metrics}
        if self.buffer.size:  # the losses on the newest replay rows (no random draw: training is unchanged)
            row.update(self.learner.losses(self.buffer.split(self.buffer.latest_rows(cfg.batch_size))))
        self.history.evals.append(row)
        ay = metrics.get("max_abs_lat_acc_g")  # an oracle-free evaluator measures none: no "eval_ay=nang"
        self.bar.set_postfix(eval_ok=int(bool(metrics.get("passed"))), refresh=False,
                             **({} if ay is None else {"eval_ay": f"{ay:.2f}g"}))
        if self._tell("eval", row):
            return "callback"
        return "passed" if cfg.stop_on_pass and metrics.get("passed") else None

    def checkpoint(self) -> str | None:
        """End a segment: reset noise, episode sums and cars, write checkpoint and curves; "callback" when
        the callback asks to stop."""
        c = self.counters
        c.segment += 1
        self.noise.reset()
        self.episodes.reset()
        self._reset_env()
        if self.ckpt_stem is not None:
            c.elapsed_s = self.elapsed()
            save_checkpoint(self.ckpt_stem, self.base_meta, *self._saved_state())
            if self.curves is not None:
                self.history.to_csv(self.curves)
        return "callback" if self._tell("checkpoint", c.as_dict()) else None

    def _finish(self, stop_reason: str | None) -> tuple[Policy, TrainingHistory]:
        """The summary, the final curves and the policy, its meta holding both and the last evaluation."""
        c, history = self.counters, self.history
        wall = self.elapsed()
        run_wall = time.perf_counter() - self.t0
        history.summary = {
            "stop_reason": stop_reason, "env_steps": c.env_steps, "updates": c.updates,
            "vector_steps": c.vector_steps, "wall_s": wall, "setup_s": self.setup_s,
            "env_steps_per_s": c.env_steps / wall if wall > 0 else float("nan"),
            "updates_per_s": c.updates / wall if wall > 0 else float("nan"),
            "episodes": len(history.episodes), "evals": len(history.evals), "run_wall_s": run_wall,
        }
        if self.curves is not None:
            history.to_csv(self.curves)
        policy = self.policy()
        policy.meta["training"] = dict(history.summary)
        if history.evals:
            policy.meta["metrics"] = {k: v for k, v in history.evals[-1].items()}
        return policy, history
