"""DDPG's gradient update, in two implementations of the same arithmetic.

The update is Lillicrap et al.'s: critic on the TD target y = r + γ (1 − done) Q'(s', μ'(s'));
actor on −mean Q(s, μ(s)) with the freshly updated critic, plus the CAPS smoothness terms
(Mysore et al. 2021) λ_T mean‖μ(s) − μ(s')‖² and λ_S mean‖μ(s) − μ(s + σε)‖², ε ~ N(0, 1)
drawn from torch's global generator (so ``torch.manual_seed`` and a checkpoint's
``rng.torch_global`` govern it); soft target updates θ' ← θ' + τ (θ − θ').

* ``_update_autograd``: the reference, plain torch modules and autograd; it also serves ELU/SELU
  networks, torch builds without a usable BLAS ``sgemm_`` and COMFORT_IRL_COMPILED_UPDATE=0.
* the compiled update (``_numba_update``): the whole update — forward and backward passes, both
  Adam steps, the soft update — as one Numba call on the memory of ``Learner.flat``, the Adam
  states and the sampled replay rows, for ReLU and tanh MLPs, CAPS terms and mirror actor
  included. ``tests/agents/test_learner.py`` checks it against the reference.

Updates run with denormal floats flushed to zero (``torch.set_flush_denormal``), switched off
again afterwards (torch's default), so the simulator and the rest never see the flag: Adam's
first moments of gradients that stay zero (inactive ReLU units) decay by β₁ per step into the
denormal range, where every multiply takes a slow microcode path. Values below 1.2e-38 becoming
0 changes nothing the weights can resolve.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from typing import Iterator, Mapping

import numpy as np
import torch
from torch import nn

from . import _numba_update as _nbu
from .networks import Actor, Critic
from .replay import row_columns

__all__ = ["Adam", "Learner"]


class Adam:
    """Adam (Kingma & Ba) over a fixed list of tensors, given the gradients explicitly.

    Same update as ``torch.optim.Adam`` (L2 ``weight_decay`` added to the gradient, bias
    correction), through ``torch._fused_adam_`` when present, else ``_foreach`` ops.
    State: ``exp_avg``, ``exp_avg_sq`` per tensor and a shared step count.
    """

    def __init__(self, params: list[torch.Tensor], lr: float, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8, weight_decay: float = 0.0, flat: torch.Tensor | None = None):
        self.params = list(params)
        self.lr, self.beta1, self.beta2, self.eps, self.weight_decay = float(lr), betas[0], betas[1], float(eps), float(weight_decay)
        # flat: one contiguous 1-D tensor whose elements are ``params`` in order (each a view of
        # it); then the state is flat too (``flat_exp_avg``/``_sq``), which the compiled update steps
        self.flat = flat
        if flat is not None:
            off = 0
            for p in self.params:
                if p.data_ptr() != flat[off:].data_ptr() or not p.is_contiguous():
                    raise ValueError("Adam: params are not consecutive views of the flat tensor")
                off += p.numel()
            if off != flat.numel():
                raise ValueError("Adam: params do not cover the flat tensor")
            self.flat_exp_avg = torch.zeros_like(flat)
            self.flat_exp_avg_sq = torch.zeros_like(flat)
            self.exp_avg = _views(self.flat_exp_avg, self.params)
            self.exp_avg_sq = _views(self.flat_exp_avg_sq, self.params)
        else:
            self.exp_avg = [torch.zeros_like(p) for p in self.params]
            self.exp_avg_sq = [torch.zeros_like(p) for p in self.params]
        # one step counter shared by every tensor (they always step together): one increment per step
        self._step = torch.zeros((), dtype=torch.float32)
        self.steps = [self._step] * len(self.params)
        self._fused = hasattr(torch, "_fused_adam_")

    def step(self, grads: list[torch.Tensor]) -> None:
        self._step.add_(1.0)
        if self._fused:
            torch._fused_adam_(self.params, grads, self.exp_avg, self.exp_avg_sq, [], self.steps, lr=self.lr,
                               beta1=self.beta1, beta2=self.beta2, weight_decay=self.weight_decay, eps=self.eps,
                               amsgrad=False, maximize=False)
            return
        t = float(self.steps[0])
        with torch.no_grad():  # params may be module parameters
            if self.weight_decay:
                grads = torch._foreach_add(grads, self.params, alpha=self.weight_decay)
            torch._foreach_lerp_(self.exp_avg, grads, 1.0 - self.beta1)
            torch._foreach_mul_(self.exp_avg_sq, self.beta2)
            torch._foreach_addcmul_(self.exp_avg_sq, grads, grads, value=1.0 - self.beta2)
            denom = torch._foreach_sqrt(self.exp_avg_sq)
            torch._foreach_div_(denom, math.sqrt(1.0 - self.beta2**t))
            torch._foreach_add_(denom, self.eps)
            torch._foreach_addcdiv_(self.params, self.exp_avg, denom, value=-self.lr / (1.0 - self.beta1**t))

    def state_tensors(self, prefix: str) -> dict[str, torch.Tensor]:
        out = {}
        for i in range(len(self.params)):
            out[f"{prefix}.{i}.exp_avg"] = self.exp_avg[i]
            out[f"{prefix}.{i}.exp_avg_sq"] = self.exp_avg_sq[i]
            out[f"{prefix}.{i}.step"] = self.steps[i]
        return out

    def load_state_tensors(self, arrays: Mapping[str, np.ndarray], prefix: str, where: str) -> None:
        for i, p in enumerate(self.params):
            for name, dst in (("exp_avg", self.exp_avg), ("exp_avg_sq", self.exp_avg_sq), ("step", self.steps)):
                if name == "step" and i > 0:
                    continue  # the shared counter is loaded once
                key = f"{prefix}.{i}.{name}"
                if key not in arrays:
                    raise ValueError(f"{where}: missing tensor {key!r}")
                val = torch.from_numpy(np.array(arrays[key], dtype=np.float32))
                if dst[i].dim() == 0 and val.numel() == 1:  # safetensors via io.save_model stores scalars as (1,)
                    val = val.reshape(())
                if val.shape != dst[i].shape:
                    raise ValueError(f"{where}: tensor {key!r} has shape {tuple(val.shape)}, expected {tuple(dst[i].shape)}")
                dst[i].copy_(val)


@contextmanager
def _denormals_flushed() -> Iterator[None]:
    """Denormal floats flushed to zero inside, torch's default (off) again after (module docstring)."""
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


def _views(flat: torch.Tensor, like: list[torch.Tensor]) -> list[torch.Tensor]:
    """Consecutive views of ``flat`` shaped like the tensors ``like``."""
    out, off = [], 0
    for t in like:
        out.append(flat[off:off + t.numel()].view(t.shape))
        off += t.numel()
    return out


def _spatial_sigma(cfg, obs_dim: int) -> float | torch.Tensor:
    """σ of the spatial-smoothness perturbation: ``smooth_sigma`` on every feature, or, with
    ``smooth_sigma_range`` > 0, a per-feature vector with that σ on the 19 range finders."""
    if cfg.smooth_sigma_range <= 0:
        return float(cfg.smooth_sigma)
    from ..sim.observation import OBS_DIM, SENSOR_INDEX

    if obs_dim % OBS_DIM:
        raise ValueError(f"DDPGConfig.smooth_sigma_range = {cfg.smooth_sigma_range}: needs frames of the {OBS_DIM} TORCS "
                         f"sensors, the observation has {obs_dim} features")
    sigma = torch.full((obs_dim,), float(cfg.smooth_sigma))
    for k in range(obs_dim // OBS_DIM):  # the range finders of every frame (sim.frames)
        for i in range(1, 20):
            sigma[k * OBS_DIM + SENSOR_INDEX[f"track{i}"]] = float(cfg.smooth_sigma_range)
    return sigma


def _actor_mirror(cfg, obs_dim: int, act_dim: int):
    """The actor's mirror (``DDPGConfig.mirror_actor``): the sensors' left-right mirror and a
    sign flip of the one steering action; None when off."""
    if not getattr(cfg, "mirror_actor", False):
        return None
    from ..sim.frames import frame_mirror_map
    from ..sim.observation import OBS_DIM

    if obs_dim % OBS_DIM or act_dim != 1:
        raise ValueError(f"DDPGConfig.mirror_actor = True: needs frames of the {OBS_DIM} TORCS sensors and one steering "
                         f"action, the env has {obs_dim} features and {act_dim} action(s)")
    perm, sign = frame_mirror_map(obs_dim // OBS_DIM)
    return perm, sign, (-1.0,)


class Learner:
    """Actor, critic, their targets and optimisers, and one DDPG update per ``update`` call.

    Storage: every weight and bias lives in one (2, P) tensor ``flat``, row 0 the online
    networks (actor then critic, each layer's weight then bias), row 1 their targets in the
    same places; the modules' parameters are views of it, and so are the Adam states' of theirs
    (``Adam(flat=...)``). So a soft target update is one ``lerp_``, and the compiled update works
    on NumPy views of the same memory.

    ``compiled``: whether updates take the compiled path (ReLU/tanh networks and
    ``_numba_update.enabled()``); False takes the autograd reference.
    """

    def __init__(self, cfg, obs_dim: int, act_dim: int):
        self.cfg = cfg
        self.obs_dim, self.act_dim = obs_dim, act_dim
        h = tuple(cfg.hidden_sizes)
        mirror = _actor_mirror(cfg, obs_dim, act_dim)
        self.actor = Actor(obs_dim, act_dim, h, cfg.activation, action_scale=cfg.action_scale, mirror=mirror)
        self.critic = Critic(obs_dim, act_dim, h, cfg.activation)
        self.actor_target = Actor(obs_dim, act_dim, h, cfg.activation, action_scale=cfg.action_scale, mirror=mirror)
        self.critic_target = Critic(obs_dim, act_dim, h, cfg.activation)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        for p in (*self.actor_target.parameters(), *self.critic_target.parameters()):
            p.requires_grad_(False)
        self._make_flat()
        actor_params, critic_params = list(self.actor.parameters()), list(self.critic.parameters())
        n_actor = sum(p.numel() for p in actor_params)
        self.actor_opt = Adam(actor_params, cfg.actor_lr, flat=self.flat[0, :n_actor])
        self.critic_opt = Adam(critic_params, cfg.critic_lr, weight_decay=cfg.critic_weight_decay,
                               flat=self.flat[0, n_actor:])
        self.spatial_sigma = _spatial_sigma(cfg, obs_dim)
        # the replay buffer's row layout: [s | a | r | s' | slot | 1 - done]
        self._cols = row_columns(obs_dim, act_dim)
        self.row_width = self._cols["width"]
        self._relu = cfg.activation == "relu"
        lin = [m for m in self.actor.net if isinstance(m, nn.Linear)]
        self._a_np = [(m.weight.detach().t().numpy(), m.bias.detach().numpy()) for m in lin]  # views of flat
        self._mirror_np = None  # the actor's mirror for ``act``: (perm, obs_sign, ½ act_sign) as arrays
        if mirror is not None:
            a = self.actor
            self._mirror_np = (a.mirror_perm.numpy(), a.mirror_obs_sign.numpy(), 0.5 * a.mirror_act_sign.numpy())
        self._grad = torch.zeros(self.flat.shape[1])  # the compiled update's gradients, laid out as flat
        self.compiled = cfg.activation in ("relu", "tanh") and _nbu.enabled()
        self._nb_spaces: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        # per (batch size, count): the batch rows, the spatial term's ε (None without it) and
        # every argument of ``fused_updates``, bound once (see ``_numba_plan``)
        self._nb_plans: dict[tuple[int, int], tuple[torch.Tensor, torch.Tensor | None, tuple]] = {}
        if self.compiled:  # compile (or load from Numba's cache) now, in the setup
            meta, ws = self._nb_spaces[cfg.batch_size] = self._numba_workspace(cfg.batch_size)
            _nbu.fused_updates(*self._nb_args, np.zeros(0, np.float32), 0, ws, meta, self._nb_hp, self._nb_vec,
                               np.zeros(0, np.float32))

    def _make_flat(self) -> None:
        """Move every parameter into ``self.flat`` (values unchanged): online networks in row 0,
        targets in row 1, actor then critic, each layer's weight then bias."""
        nets = ((self.actor, self.actor_target), (self.critic, self.critic_target))
        total = sum(p.numel() for net, _ in nets for p in net.parameters())
        self.flat = torch.zeros((2, total), dtype=torch.float32)
        off = 0
        with torch.no_grad():
            for online, target in nets:
                for po, pt in zip(online.parameters(), target.parameters()):
                    k = po.numel()
                    self.flat[0, off:off + k].copy_(po.reshape(-1))
                    self.flat[1, off:off + k].copy_(pt.reshape(-1))
                    po.data = self.flat[0, off:off + k].view(po.shape)
                    pt.data = self.flat[1, off:off + k].view(pt.shape)
                    off += k

    # -- acting
    def act(self, obs: np.ndarray) -> np.ndarray:
        """tanh output of the online actor (units of action_scale) for normalised float32
        observations (N, D), as float64; the same function as ``actor.unit`` (up to float
        rounding: another BLAS)."""
        # NumPy on views of flat: for a handful of rows it has less overhead per layer than torch
        h = np.asarray(obs, dtype=np.float32)
        n = h.shape[0]
        if self._mirror_np is not None:  # [s; M s], combined after the last layer
            perm, osign, _ = self._mirror_np
            h = np.concatenate([h, h[:, perm] * osign], 0)
        last = len(self._a_np) - 1
        for i, (Wt, b) in enumerate(self._a_np):
            h = h @ Wt
            h += b
            if i < last:
                if self._relu:
                    np.maximum(h, 0.0, out=h)
                else:
                    np.tanh(h, out=h)
        if self._mirror_np is not None:
            h = h[:n] * np.float32(0.5) + h[n:] * self._mirror_np[2]
        return np.tanh(h, out=h).astype(np.float64)

    # -- the update
    def update(self, batch) -> None:
        """One DDPG update on ``batch`` = (s, a, r, s', done) tensors (not modified), then the
        soft target update."""
        if not self.compiled:
            with _denormals_flushed():
                self._update_autograd(batch)
            self.soft_update()
            return
        s, a, r, s2, d = batch
        B = s.shape[0]
        plan = self._nb_plans.get((B, 1)) or self._numba_plan(B, 1)
        rows = plan[0]
        D, A, c = self.obs_dim, self.act_dim, self._cols
        rows[:, :D].copy_(s)
        rows[:, D:D + A].copy_(a)
        rows[:, c["r"]:c["r"] + 1].copy_(r)
        rows[:, c["s2"]:c["s2"] + D].copy_(s2)
        rows[:, c["nd"]:c["nd"] + 1].copy_(1.0 - d)
        self._run_plan(plan)

    def update_sampled(self, buffer, generator: torch.Generator, batch_size: int, count: int = 1) -> None:
        """``count`` DDPG updates, one after the other, each on a batch drawn from ``buffer`` (a
        ``replay.ReplayBuffer``): the same draws and the same updates as ``count`` calls of
        ``update(buffer.sample(batch_size, generator))``. On the compiled path the rows of all
        ``count`` batches are drawn with one ``randint`` (torch draws a long index vector
        element by element from the generator, so it equals ``count`` short ones in a row; a
        test checks this) and one ``index_select``, straight into the learner's batch rows."""
        if not self.compiled:
            for _ in range(count):
                self.update(buffer.sample(batch_size, generator))
            return
        if count < 1:
            return
        if buffer.row_width != self.row_width or buffer.slot_col != self._cols["slot"]:
            raise ValueError("Learner.update_sampled: the buffer's row layout is not the learner's")
        plan = self._nb_plans.get((batch_size, count)) or self._numba_plan(batch_size, count)
        buffer.sample_rows(count * batch_size, generator, out=plan[0])
        self._run_plan(plan)

    def _run_plan(self, plan: tuple[torch.Tensor, torch.Tensor | None, tuple]) -> None:
        """The updates of a plan (``_numba_plan``) on the rows it holds: ε for each update's
        spatial term drawn here, from torch's global generator, in the order and shape of the
        reference's ``randn_like(s)``, then one ``fused_updates`` call with denormals flushed
        (as ``_denormals_flushed``, without the context manager's cost per update)."""
        noise = plan[1]
        if noise is not None:
            if noise.shape[0] == 1:
                noise.normal_()  # the same draws as noise[0].normal_(): one contiguous fill
            else:
                for k in range(noise.shape[0]):
                    noise[k].normal_()
        torch.set_flush_denormal(True)
        try:
            _nbu.fused_updates(*plan[2])
        finally:
            torch.set_flush_denormal(False)

    def _numba_plan(self, B: int, count: int) -> tuple[torch.Tensor, torch.Tensor | None, tuple]:
        """The kept buffers and the bound arguments of ``count`` compiled updates on batches of B:
        (rows, ε or None, arguments of ``fused_updates``); rows and ε are torch tensors whose
        NumPy views the arguments hold, so they are filled in place."""
        space = self._nb_spaces.get(B)
        if space is None:
            space = self._nb_spaces[B] = self._numba_workspace(B)
        meta, ws = space
        rows = torch.zeros((count * B, self.row_width))
        noise = torch.zeros((count, B, self.obs_dim)) if self.cfg.smooth_spatial > 0 else None
        noise_np = noise.numpy().reshape(-1) if noise is not None else self._nb_vec[:0]
        args = (*self._nb_args, rows.numpy().reshape(-1), count, ws, meta, self._nb_hp, self._nb_vec, noise_np)
        plan = self._nb_plans[(B, count)] = (rows, noise, args)
        return plan

    def _numba_workspace(self, B: int) -> tuple[np.ndarray, np.ndarray]:
        if not hasattr(self, "_nb_args"):
            a, c, cfg = self.actor_opt, self.critic_opt, self.cfg
            self._nb_args = (_nbu.sgemm_address(), self.flat.numpy().reshape(-1), self._grad.numpy(),
                             a.flat_exp_avg.numpy(), a.flat_exp_avg_sq.numpy(), c.flat_exp_avg.numpy(),
                             c.flat_exp_avg_sq.numpy(), a._step.view(1).numpy(), c._step.view(1).numpy())
            if a.beta1 != c.beta1 or a.beta2 != c.beta2 or a.eps != c.eps or a.weight_decay != 0.0:
                raise ValueError("Learner: the compiled update assumes the optimisers' default betas/eps")
            self._nb_hp = np.array([cfg.gamma, cfg.tau, a.lr, c.lr, a.beta1, a.beta2, a.eps, c.weight_decay,
                                    cfg.grad_clip, 1.0 if self._relu else 2.0, cfg.smooth_temporal,
                                    cfg.smooth_spatial], dtype=np.float64)
            D, A = self.obs_dim, self.act_dim
            vec = np.zeros(2 * D + A, np.float32)  # spatial σ per feature | mirror obs signs | ½ act signs
            vec[:D] = self.spatial_sigma.numpy() if torch.is_tensor(self.spatial_sigma) else self.spatial_sigma
            if self._mirror_np is not None:
                vec[D:2 * D], vec[2 * D:] = self._mirror_np[1], self._mirror_np[2]
            self._nb_vec = vec
        sizes = lambda net: [net[0].in_features] + [m.out_features for m in net if isinstance(m, nn.Linear)]  # noqa: E731
        perm = None if self._mirror_np is None else self._mirror_np[0]
        meta, n = _nbu.layout(B, self.obs_dim, self.act_dim, self._cols, sizes(self.actor.net), sizes(self.critic.net),
                              perm=perm, temporal=self.cfg.smooth_temporal > 0, spatial=self.cfg.smooth_spatial > 0)
        assert meta[11] == self.flat.shape[1] and meta[10] == self.actor_opt.flat.numel()
        return meta, torch.zeros(max(n, 1)).numpy()  # torch's allocator: 64-byte aligned

    def losses(self, batch) -> dict[str, float]:
        """The critic's TD loss and the actor's −mean Q(s, μ(s)) (without the CAPS terms) on
        ``batch`` = (s, a, r, s', done), for the learning curves; changes nothing (no gradient,
        no random draw), so a run that records them trains exactly as one that does not."""
        s, a, r, s2, d = batch
        with torch.no_grad():
            y = r + self.cfg.gamma * (1.0 - d) * self.critic_target(s2, self.actor_target.unit(s2))
            critic = torch.nn.functional.mse_loss(self.critic(s, a), y)
            actor = -self.critic(s, self.actor.unit(s)).mean()
        return {"critic_loss": float(critic), "actor_loss": float(actor)}

    def soft_update(self) -> None:
        """θ' ← θ' + τ (θ − θ') for all four networks at once."""
        self.flat[1].lerp_(self.flat[0], self.cfg.tau)

    def _clip(self, grads: list[torch.Tensor]) -> list[torch.Tensor]:
        if self.cfg.grad_clip <= 0:
            return grads
        norm = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads]))
        factor = torch.clamp(self.cfg.grad_clip / (norm + 1e-6), max=1.0)
        return torch._foreach_mul(grads, factor)

    def _smoothness_partners(self, s: torch.Tensor, s2: torch.Tensor) -> list[tuple[float, torch.Tensor]]:
        """The CAPS smoothness terms' partner states: s′ (temporal) and s + σε (spatial)."""
        out = []
        if self.cfg.smooth_temporal > 0:
            out.append((self.cfg.smooth_temporal, s2))
        if self.cfg.smooth_spatial > 0:
            out.append((self.cfg.smooth_spatial, s + self.spatial_sigma * torch.randn_like(s)))
        return out

    def _update_autograd(self, batch) -> None:
        s, a, r, s2, d = batch
        cfg = self.cfg
        with torch.no_grad():
            y = r + cfg.gamma * (1.0 - d) * self.critic_target(s2, self.actor_target.unit(s2))
        critic_loss = torch.nn.functional.mse_loss(self.critic(s, a), y)
        grads = list(torch.autograd.grad(critic_loss, self.critic_opt.params))
        self.critic_opt.step(self._clip(grads))
        u = self.actor.unit(s)
        actor_loss = -self.critic(s, u).mean()
        for lam, other in self._smoothness_partners(s, s2):
            actor_loss = actor_loss + lam * (u - self.actor.unit(other)).pow(2).sum(1).mean()
        agrads = list(torch.autograd.grad(actor_loss, self.actor_opt.params))
        self.actor_opt.step(self._clip(agrads))

    # -- checkpoint state
    def tensors(self) -> dict[str, torch.Tensor]:
        out: dict[str, torch.Tensor] = {}
        for name, mod in (("actor", self.actor), ("critic", self.critic),
                          ("actor_target", self.actor_target), ("critic_target", self.critic_target)):
            for k, v in mod.state_dict().items():
                out[f"{name}.{k}"] = v
        out.update(self.actor_opt.state_tensors("opt_actor"))
        out.update(self.critic_opt.state_tensors("opt_critic"))
        return out

    def load_tensors(self, arrays: Mapping[str, np.ndarray], where: str) -> None:
        """Load what ``tensors`` saved; a missing or misshapen tensor raises ValueError naming it."""
        for name, mod in (("actor", self.actor), ("critic", self.critic),
                          ("actor_target", self.actor_target), ("critic_target", self.critic_target)):
            prefix = name + "."
            state = {k[len(prefix):]: torch.from_numpy(np.array(v)) for k, v in arrays.items() if k.startswith(prefix)}
            try:
                with torch.no_grad():  # in place, so the views and optimisers keep pointing at them
                    own = mod.state_dict()
                    missing = sorted(set(own) - set(state))
                    if missing:
                        raise ValueError(f"missing {missing}")
                    for k, t in own.items():
                        if state[k].shape != t.shape:
                            raise ValueError(f"{k} has shape {tuple(state[k].shape)}, this config's is {tuple(t.shape)}")
                        t.copy_(state[k])
            except ValueError as exc:
                raise ValueError(f"{where}: {name} weights do not match this config's networks: {exc}") from exc
        self.actor_opt.load_state_tensors(arrays, "opt_actor", where)
        self.critic_opt.load_state_tensors(arrays, "opt_critic", where)
