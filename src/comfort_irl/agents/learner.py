"""DDPG's gradient update, written for small MLPs on one CPU thread.

Updates are the bottleneck of DDPG here (SPEC, "Notes that save time"). For MLPs this small
the cost is per-operation overhead, not arithmetic: autograd's graph bookkeeping and
``torch.optim.Adam.step``'s Python wrapper (profiled: ~0.4 ms per step, of which the fused
kernel is 17 µs). So for ReLU and tanh MLPs the forward and backward passes are written out
(``addmm``/``mm`` per layer, the activation derivative from the saved activations) under
``torch.no_grad``, and Adam is one fused kernel call per network. ELU/SELU fall back to autograd.
``tests/agents/test_learner.py`` checks the hand-written gradients against autograd.

The update is Lillicrap et al.'s: critic on the TD target
y = r + γ (1 − done) Q'(s', μ'(s')); actor on −mean Q(s, μ(s)) with the freshly updated critic;
soft target updates θ' ← θ' + τ (θ − θ').
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np
import torch
from torch import nn

from .networks import Actor, Critic

__all__ = ["Adam", "Learner"]


class Adam:
    """Adam (Kingma & Ba) over a fixed list of tensors, given the gradients explicitly.

    Same update as ``torch.optim.Adam`` (L2 ``weight_decay`` added to the gradient, bias
    correction), through ``torch._fused_adam_`` when present, else ``_foreach`` ops.
    State: ``exp_avg``, ``exp_avg_sq`` per tensor and a shared step count.
    """

    def __init__(self, params: list[torch.Tensor], lr: float, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8, weight_decay: float = 0.0):
        self.params = list(params)
        self.lr, self.beta1, self.beta2, self.eps, self.weight_decay = float(lr), betas[0], betas[1], float(eps), float(weight_decay)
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


class _MLPView:
    """The Linear layers of an ``nn.Sequential`` MLP with a hand-written forward and backward."""

    def __init__(self, seq: nn.Sequential, activation: str):
        lin = [m for m in seq if isinstance(m, nn.Linear)]
        self.W = [m.weight for m in lin]
        self.b = [m.bias for m in lin]
        self.activation = activation
        self.params = [t for pair in zip(self.W, self.b) for t in pair]  # W0, b0, W1, b1, ...

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Output (no final activation) and the inputs of every layer (for backward)."""
        ins = []
        h = x
        last = len(self.W) - 1
        for i, (W, b) in enumerate(zip(self.W, self.b)):
            ins.append(h)
            z = torch.addmm(b, h, W.t())
            if i < last:
                h = torch.relu(z) if self.activation == "relu" else torch.tanh(z)
            else:
                h = z
        return h, ins

    def backward(self, g: torch.Tensor, ins: list[torch.Tensor], weight_grads: bool = True,
                 input_cols: slice | None = None) -> tuple[list[torch.Tensor], torch.Tensor | None]:
        """Gradients [gW0, gb0, gW1, gb1, ...] (if ``weight_grads``) and, if ``input_cols`` is
        given, the gradient with respect to those input columns."""
        n = len(self.W)
        grads: list[torch.Tensor] = [None] * (2 * n)  # type: ignore[list-item]
        g_in = None
        for i in range(n - 1, -1, -1):
            h_in = ins[i]
            if weight_grads:
                grads[2 * i] = g.t().mm(h_in)
                grads[2 * i + 1] = g.sum(0)
            if i > 0:
                g = g.mm(self.W[i])
                if self.activation == "relu":
                    g = torch.ops.aten.threshold_backward(g, h_in, 0.0)
                else:
                    g = g * (1.0 - h_in * h_in)
            elif input_cols is not None:
                g_in = g.mm(self.W[0][:, input_cols])
        return grads, g_in


def _spatial_sigma(cfg, obs_dim: int) -> float | torch.Tensor:
    """σ of the spatial-smoothness perturbation: ``smooth_sigma`` on every feature, or, with
    ``smooth_sigma_range`` > 0, a per-feature vector with that σ on the 19 range finders."""
    if cfg.smooth_sigma_range <= 0:
        return float(cfg.smooth_sigma)
    from ..sim.observation import OBS_DIM, SENSOR_INDEX

    if obs_dim != OBS_DIM:
        raise ValueError(f"DDPGConfig.smooth_sigma_range = {cfg.smooth_sigma_range}: needs the {OBS_DIM} TORCS sensors, "
                         f"the observation has {obs_dim} features")
    sigma = torch.full((obs_dim,), float(cfg.smooth_sigma))
    for i in range(1, 20):
        sigma[SENSOR_INDEX[f"track{i}"]] = float(cfg.smooth_sigma_range)
    return sigma


class Learner:
    """Actor, critic, their targets and optimisers, and one DDPG update per ``update`` call."""

    def __init__(self, cfg, obs_dim: int, act_dim: int):
        self.cfg = cfg
        self.obs_dim, self.act_dim = obs_dim, act_dim
        h = tuple(cfg.hidden_sizes)
        self.actor = Actor(obs_dim, act_dim, h, cfg.activation, action_scale=cfg.action_scale)
        self.critic = Critic(obs_dim, act_dim, h, cfg.activation)
        self.actor_target = Actor(obs_dim, act_dim, h, cfg.activation, action_scale=cfg.action_scale)
        self.critic_target = Critic(obs_dim, act_dim, h, cfg.activation)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        for p in (*self.actor_target.parameters(), *self.critic_target.parameters()):
            p.requires_grad_(False)
        self.manual = cfg.activation in ("relu", "tanh")
        self.actor_view = _MLPView(self.actor.net, cfg.activation)
        self.critic_view = _MLPView(self.critic.net, cfg.activation)
        self.actor_t_view = _MLPView(self.actor_target.net, cfg.activation)
        self.critic_t_view = _MLPView(self.critic_target.net, cfg.activation)
        self.actor_opt = Adam(self.actor_view.params, cfg.actor_lr)
        self.critic_opt = Adam(self.critic_view.params, cfg.critic_lr, weight_decay=cfg.critic_weight_decay)
        self.spatial_sigma = _spatial_sigma(cfg, obs_dim)
        self.target_params = [*self.actor_t_view.params, *self.critic_t_view.params]
        self.online_params = [*self.actor_view.params, *self.critic_view.params]

    # -- the update
    def update(self, batch) -> None:
        if self.manual:
            with torch.no_grad():
                self._update_manual(batch)
        else:
            self._update_autograd(batch)
        with torch.no_grad():
            torch._foreach_lerp_(self.target_params, self.online_params, self.cfg.tau)

    def _clip(self, grads: list[torch.Tensor]) -> list[torch.Tensor]:
        if self.cfg.grad_clip <= 0:
            return grads
        norm = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads]))
        factor = torch.clamp(self.cfg.grad_clip / (norm + 1e-6), max=1.0)
        return torch._foreach_mul(grads, factor)

    def _update_manual(self, batch) -> None:
        s, a, r, s2, d = batch
        cfg, D = self.cfg, self.obs_dim
        B = s.shape[0]
        a2 = torch.tanh(self.actor_t_view.forward(s2)[0])
        q2 = self.critic_t_view.forward(torch.cat([s2, a2], 1))[0]
        y = torch.addcmul(r, 1.0 - d, q2, value=cfg.gamma)
        q, ins = self.critic_view.forward(torch.cat([s, a], 1))
        g = (q - y).mul_(2.0 / B)  # d mean((q - y)^2) / dq
        grads, _ = self.critic_view.backward(g, ins)
        self.critic_opt.step(self._clip(grads))
        pre, a_ins = self.actor_view.forward(s)
        u = torch.tanh(pre)
        _, c_ins = self.critic_view.forward(torch.cat([s, u], 1))
        gq = torch.full((B, 1), -1.0 / B)  # d(-mean Q)/dQ
        _, gu = self.critic_view.backward(gq, c_ins, weight_grads=False, input_cols=slice(D, None))
        gpre = gu * (1.0 - u * u)
        agrads, _ = self.actor_view.backward(gpre, a_ins)
        for lam, other in self._smoothness_partners(s, s2):
            # λ·mean‖u − u′‖²: d/du = 2λ(u − u′)/B, and the opposite for u′ (both through tanh)
            pre_o, o_ins = self.actor_view.forward(other)
            u_o = torch.tanh(pre_o)
            g = (u - u_o).mul_(2.0 * lam / B)
            agrads = torch._foreach_add(agrads, self.actor_view.backward(g * (1.0 - u * u), a_ins)[0])
            agrads = torch._foreach_add(agrads, self.actor_view.backward(-g * (1.0 - u_o * u_o), o_ins)[0])
        self.actor_opt.step(self._clip(agrads))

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
        grads = list(torch.autograd.grad(critic_loss, self.critic_view.params))
        self.critic_opt.step(self._clip(grads))
        u = self.actor.unit(s)
        actor_loss = -self.critic(s, u).mean()
        for lam, other in self._smoothness_partners(s, s2):
            actor_loss = actor_loss + lam * (u - self.actor.unit(other)).pow(2).sum(1).mean()
        agrads = list(torch.autograd.grad(actor_loss, self.actor_view.params))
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
