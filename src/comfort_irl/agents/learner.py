"""DDPG's gradient update, written for small MLPs on one CPU thread.

Updates are the bottleneck of DDPG here (SPEC, "Notes that save time"). For MLPs this small
the cost is per-operation overhead, not arithmetic: autograd's graph bookkeeping and
``torch.optim.Adam.step``'s Python wrapper (profiled: ~0.4 ms per step, of which the fused
kernel is 17 µs). So for ReLU and tanh MLPs the forward and backward passes are written out
(``addmm``/``mm`` per layer, the activation derivative from the saved activations), and Adam is
one fused kernel call per network. ELU/SELU fall back to autograd.
``tests/agents/test_learner.py`` checks the hand-written gradients against autograd.

Without the CAPS smoothness terms the update takes a fused path (``Learner._update_fast``) that
cuts the operation count further (~50 tensor calls per update, all into preallocated buffers):
weights live in one (2, P) tensor, online row and target row, so each (online, target) layer
pair is one ``baddbmm`` over strided views of the sampled replay rows, the soft update is one
``lerp_`` and each Adam step one fused call on a contiguous slice; the actor's forward on s rides
along with the target actor's on s' (same weights as when the actor loss needs it); the critic
never sees a ``torch.cat`` (μ'(s') and later μ(s) are written into the batch rows beside s' and
s); all batches of a vector step come from one draw.

Where torch links a usable BLAS ``sgemm_`` (MKL in the x86-64 wheels) the fused path runs as one
compiled Numba call instead (``_numba_update``: the same update, its products through that same
BLAS, everything else in vectorised loops, on the same memory; ~1.7x the updates per CPU-second
of the torch fused path at 64x64 networks and batch 256). ``Learner.use_numba`` chooses (default:
``_numba_update.enabled()``); the torch fused path stays as the fallback and the reference its
tests compare with.

Updates run with denormal floats flushed to zero (``torch.set_flush_denormal``), switched off
again afterwards (torch's default), so the simulator and the rest never see the flag: Adam's
first moments of gradients that stay zero (inactive ReLU units) decay by β₁ per step into the
denormal range, where every multiply takes a slow microcode path (measured: the critic's Adam
step 56 µs instead of 14 µs, the whole update 12 % slower). Values below 1.2e-38 becoming 0
changes nothing the weights can resolve.

The update is Lillicrap et al.'s: critic on the TD target
y = r + γ (1 − done) Q'(s', μ'(s')); actor on −mean Q(s, μ(s)) with the freshly updated critic;
soft target updates θ' ← θ' + τ (θ − θ').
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
        # it); then the state is flat too and ``step_flat`` updates everything in one kernel call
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

    def step_flat(self, grad: torch.Tensor, count: bool = True, grad_scale: torch.Tensor | None = None) -> None:
        """One step given the gradient of the whole ``flat`` tensor (same numbers as ``step``).
        ``count=False``: the caller has already incremented the step counter (``_step``).
        ``grad_scale``: the gradient is ``grad / grad_scale`` (the fused kernel divides before
        anything else; ``grad`` may be overwritten)."""
        if not self._fused:
            if grad_scale is not None:
                grad = grad / grad_scale
            if not count:
                self._step.sub_(1.0)  # step() increments it again
            self.step(_views(grad, self.params))
            return
        if count:
            self._step.add_(1.0)
        torch._fused_adam_([self.flat], [grad], [self.flat_exp_avg], [self.flat_exp_avg_sq], [], [self._step],
                           lr=self.lr, beta1=self.beta1, beta2=self.beta2, weight_decay=self.weight_decay,
                           eps=self.eps, amsgrad=False, maximize=False, grad_scale=grad_scale, found_inf=None)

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


class _MirroredView:
    """The ``_MLPView`` of an ``Actor`` with a mirror, made equivariant like the actor: the
    forward pass runs the MLP once on the stacked batch [s; M s] and returns
    ½ (f(s) + act_sign · f(M s)); the backward pass sends ½ g and ½ act_sign · g back down the two
    halves, so the weight gradients are the sum over both."""

    def __init__(self, view: _MLPView, actor: Actor):
        self.view = view
        self.params = view.params
        self.mirror_obs = actor.mirror_obs
        self.half_act_sign = 0.5 * actor.mirror_act_sign

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        B = x.shape[0]
        both = torch.cat([x, self.mirror_obs(x)], 0)
        out, ins = self.view.forward(both)
        return torch.addcmul(out[:B] * 0.5, out[B:], self.half_act_sign), ins

    def backward(self, g: torch.Tensor, ins: list[torch.Tensor], weight_grads: bool = True,
                 input_cols: slice | None = None) -> tuple[list[torch.Tensor], torch.Tensor | None]:
        if input_cols is not None:
            raise NotImplementedError("_MirroredView.backward: input gradients are not needed for the actor")
        return self.view.backward(torch.cat([g * 0.5, g * self.half_act_sign], 0), ins, weight_grads)


def _actor_mirror(cfg, obs_dim: int, act_dim: int):
    """The actor's mirror (``DDPGConfig.mirror_actor``): the sensors' left-right mirror and a
    sign flip of the one steering action; None when off."""
    if not getattr(cfg, "mirror_actor", False):
        return None
    from ..sim.observation import OBS_DIM, mirror_map

    if obs_dim != OBS_DIM or act_dim != 1:
        raise ValueError(f"DDPGConfig.mirror_actor = True: needs the {OBS_DIM} TORCS sensors and one steering action, "
                         f"the env has {obs_dim} features and {act_dim} action(s)")
    perm, sign = mirror_map()
    return perm, sign, (-1.0,)


class _Workspace:
    """The batch tensor and every intermediate of ``Learner._update_fast`` for batch size B,
    allocated once, with the views the update reads (so it allocates nothing)."""

    def __init__(self, lrn: "Learner", B: int, rows: torch.Tensor | None = None):
        D, A, c = lrn.obs_dim, lrn.act_dim, lrn._cols
        self.B = B
        W = lrn.row_width
        self.rows = rows = torch.zeros((B, W)) if rows is None else rows
        assert rows.shape == (B, W) and rows.is_contiguous()
        so = rows.storage_offset()
        self.r = rows[:, c["r"]:c["r"] + 1]
        self.not_done = rows[:, c["nd"]:c["nd"] + 1]
        self.slot = rows[:, c["slot"]:c["slot"] + A]
        self.u = rows[:, D:D + A]  # the action columns, overwritten by μ(s) for the actor loss
        self.su = rows[:, :D + A]
        a_sizes = [W_.shape[1] for W_, _ in lrn._a_pair]  # Wᵀ pairs: (2, in, out)
        c_sizes = [W_.shape[1] for W_, _ in lrn._c_pair]
        a_out = [W_.shape[2] for W_, _ in lrn._a_pair]
        c_out = [W_.shape[2] for W_, _ in lrn._c_pair]
        self.a_out = [torch.zeros((2, B, k)) for k in a_out]
        self.c_out = [torch.zeros((2, B, k)) for k in c_out]
        self.a_in = [rows.as_strided((2, B, D), (c["s2"], W, 1), so)] + self.a_out[:-1]
        self.c_in = [rows.as_strided((2, B, D + A), (c["s2"], W, 1), so)] + self.c_out[:-1]
        self.a_in0 = [x[0] for x in self.a_in]
        self.c_in0 = [x[0] for x in self.c_in]
        assert a_sizes[0] == D and c_sizes[0] == D + A
        self.pre = self.a_out[-1].unbind(0)  # (online, target) pre-tanh actor outputs
        self.q = self.c_out[-1].unbind(0)  # Q(s, a), Q'(s', μ'(s'))
        self.last_w = lrn._c_W[-1].expand(B, -1)  # dQ/d(last hidden) per row (a view: stays current)
        self.half_b = torch.tensor(B / 2.0)
        self.y = torch.zeros((B, 1))
        self.c_g = [torch.zeros((B, k)) for k in c_out]  # dL/d(output of layer i)
        self.a_g = [torch.zeros((B, k)) for k in a_out]
        self.c_g_t = [g.t() for g in self.c_g]
        self.a_g_t = [g.t() for g in self.a_g]
        self.s_h = [torch.zeros((B, k)) for k in c_out[:-1]]  # critic hidden on (s, μ(s))
        self.s_g = [torch.zeros((B, k)) for k in c_out[:-1]]
        self.tanh_grad = torch.zeros((B, A))
        self.neg_inv_b = torch.tensor(-1.0 / B)


class Learner:
    """Actor, critic, their targets and optimisers, and one DDPG update per ``update`` call.

    Storage: every weight and bias lives in one (2, P) tensor ``flat``, row 0 the online
    networks (actor then critic, each layer's weight then bias), row 1 their targets in the
    same places; the modules' parameters are views of it. So a soft target update is one
    ``lerp_``, each Adam step one fused call on a contiguous slice, and each layer's
    (online, target) weight pair is a (2, out, in) view that one ``baddbmm`` applies to two inputs.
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
        self.manual = cfg.activation in ("relu", "tanh")
        self._pair_views = self._make_flat()
        self.actor_view = _MLPView(self.actor.net, cfg.activation)
        self.critic_view = _MLPView(self.critic.net, cfg.activation)
        self.actor_t_view = _MLPView(self.actor_target.net, cfg.activation)
        self._mirror_np = None  # the actor's mirror for ``act``: (perm, obs_sign, ½ act_sign) as arrays
        if mirror is not None:
            self.actor_view = _MirroredView(self.actor_view, self.actor)
            self.actor_t_view = _MirroredView(self.actor_t_view, self.actor_target)
            a = self.actor
            self._mirror_np = (a.mirror_perm.numpy(), a.mirror_obs_sign.numpy(), 0.5 * a.mirror_act_sign.numpy())
        self.critic_t_view = _MLPView(self.critic_target.net, cfg.activation)
        n_actor = sum(p.numel() for p in self.actor_view.params)
        self.actor_opt = Adam(self.actor_view.params, cfg.actor_lr, flat=self.flat[0, :n_actor])
        self.critic_opt = Adam(self.critic_view.params, cfg.critic_lr, weight_decay=cfg.critic_weight_decay,
                               flat=self.flat[0, n_actor:])
        self.spatial_sigma = _spatial_sigma(cfg, obs_dim)
        self._setup_fast(n_actor)
        self._steps = [self.critic_opt._step, self.actor_opt._step]
        # the fused path as one compiled call (_numba_update) where torch's BLAS is reachable;
        # False: the torch fused path (the same update). COMFORT_IRL_COMPILED_UPDATE=0 turns it off.
        self.use_numba = self.manual and _nbu.enabled()
        self._nb_spaces: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._nb_rows: dict[int, np.ndarray] = {}
        self._nb_multi: dict[tuple[int, int], torch.Tensor] = {}
        if self.fast and self.use_numba:  # compile (or load from Numba's cache) now, in the setup
            meta, ws = self._nb_spaces[cfg.batch_size] = self._numba_workspace(cfg.batch_size)
            _nbu.fused_updates(*self._nb_args, np.zeros(0, np.float32), 0, ws, meta, self._nb_hp)

    def _make_flat(self) -> list[list[tuple[torch.Tensor, torch.Tensor]]]:
        """Move every parameter into ``self.flat`` (values unchanged); return, per network
        (actor, critic), the (2, out, in) weight and (2, 1, out) bias pair views per layer."""
        nets = ((self.actor, self.actor_target), (self.critic, self.critic_target))
        linears = lambda m: [l for l in m.net if isinstance(l, nn.Linear)]  # noqa: E731
        total = sum(p.numel() for net, _ in nets for p in net.parameters())
        self.flat = torch.zeros((2, total), dtype=torch.float32)
        pairs: list[list[tuple[torch.Tensor, torch.Tensor]]] = []
        off = 0
        with torch.no_grad():
            for online, target in nets:
                layers = []
                for lo, lt in zip(linears(online), linears(target)):
                    views = []
                    for name in ("weight", "bias"):
                        po, pt = getattr(lo, name), getattr(lt, name)
                        k = po.numel()
                        self.flat[0, off:off + k].copy_(po.reshape(-1))
                        self.flat[1, off:off + k].copy_(pt.reshape(-1))
                        po.data = self.flat[0, off:off + k].view(po.shape)
                        pt.data = self.flat[1, off:off + k].view(pt.shape)
                        views.append(self.flat[:, off:off + k].unflatten(1, tuple(po.shape)))
                        off += k
                    layers.append((views[0], views[1].unsqueeze(1)))
                pairs.append(layers)
        return pairs

    def _setup_fast(self, n_actor: int) -> None:
        """Views and buffers of the fused update (``_update_fast``), made once: they stay valid
        because ``flat`` is only ever written in place."""
        D, A = self.obs_dim, self.act_dim
        # the replay buffer's row layout: [s | a | r | s' | slot | 1 - done]
        self._cols = row_columns(D, A)
        self.row_width = self._cols["width"]
        (a_pairs, c_pairs) = self._pair_views
        self._a_pair = [(W.transpose(1, 2), b) for W, b in a_pairs]  # baddbmm(b, x, Wᵀ)
        self._c_pair = [(W.transpose(1, 2), b) for W, b in c_pairs]
        # online weights as views of flat (plain tensors: no autograd bookkeeping, usable with out=)
        self._a_W = [W[0] for W, _ in a_pairs]
        self._a_Wt_b = [(W[0].t(), b[0, 0]) for W, b in a_pairs]
        self._c_W = [W[0] for W, _ in c_pairs]
        self._c_Wt_b = [(W[0].t(), b[0, 0]) for W, b in c_pairs]
        self._c_W0a = c_pairs[0][0][0][:, D:]  # first critic layer, action columns (H, A)
        self._a_np = [(Wt.numpy(), b.numpy()) for Wt, b in self._a_Wt_b]  # the same memory
        self._grad = torch.zeros(self.flat.shape[1])  # actor then critic, as in flat
        self._grad_a = self._grad[:n_actor]
        self._grad_c = self._grad[n_actor:]
        self._ga = _views(self._grad_a, self.actor_view.params)
        self._gc = _views(self._grad_c, self.critic_view.params)
        self._ws: dict[int, _Workspace] = {}
        self._multi: dict[tuple[int, int], tuple[torch.Tensor, list[_Workspace]]] = {}
        self._one = torch.ones(())
        self._relu = self.cfg.activation == "relu"
        self._act_ = torch.relu_ if self._relu else torch.tanh_

    @property
    def fast(self) -> bool:
        """Whether ``update`` takes the fused path (ReLU/tanh, no CAPS smoothness terms, no mirror)."""
        return (self.manual and self.cfg.smooth_temporal == 0 and self.cfg.smooth_spatial == 0
                and self.actor.mirror is None)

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
        """One DDPG update on ``batch`` = (s, a, r, s', done) tensors (not modified)."""
        with _denormals_flushed():
            self._update(batch)

    def _update(self, batch) -> None:
        if self.fast:
            s, a, r, s2, d = batch
            B = s.shape[0]
            rows = self._numba_rows(B, 1) if self.use_numba else self._workspace(B).rows
            D, A, c = self.obs_dim, self.act_dim, self._cols
            rows[:, :D].copy_(s)
            rows[:, D:D + A].copy_(a)
            rows[:, c["r"]:c["r"] + 1].copy_(r)
            rows[:, c["s2"]:c["s2"] + D].copy_(s2)
            rows[:, c["nd"]:c["nd"] + 1].copy_(1.0 - d)
            if self.use_numba:
                self._update_numba(rows, B, 1)  # soft update included
                return
            self._update_fast(self._ws[B])
        elif self.manual:
            with torch.no_grad():
                self._update_manual(batch)
        else:
            self._update_autograd(batch)
        self.soft_update()

    def update_sampled(self, buffer, generator: torch.Generator, batch_size: int, count: int = 1) -> None:
        """``count`` DDPG updates, one after the other, each on a batch drawn from ``buffer`` (a
        ``replay.ReplayBuffer``): the same draws and the same updates as ``count`` calls of
        ``update(buffer.sample(batch_size, generator))``. On the fused path the rows of all
        ``count`` batches are drawn with one ``randint`` (torch draws a long index vector
        element by element from the generator, so it equals ``count`` short ones in a row; a
        test checks this) and one ``index_select``, straight into the learner's batch tensors."""
        if not self.fast:
            for _ in range(count):
                self.update(buffer.sample(batch_size, generator))
            return
        if count < 1:
            return
        if buffer.row_width != self.row_width or buffer.slot_col != self._cols["slot"]:
            raise ValueError("Learner.update_sampled: the buffer's row layout is not the learner's")
        key = (batch_size, count)
        if self.use_numba:
            rows = self._numba_rows(batch_size, count)
            buffer.sample_rows(count * batch_size, generator, out=rows)
            with _denormals_flushed():
                self._update_numba(rows, batch_size, count)
            return
        if key not in self._multi:
            rows = torch.zeros((count * batch_size, self.row_width))
            self._multi[key] = (rows, [_Workspace(self, batch_size, rows[k * batch_size:(k + 1) * batch_size])
                                       for k in range(count)])
        rows, spaces = self._multi[key]
        buffer.sample_rows(count * batch_size, generator, out=rows)
        with _denormals_flushed():
            for ws in spaces:
                self._update_fast(ws)
                self.soft_update()

    def _update_numba(self, rows: torch.Tensor, B: int, count: int) -> None:
        """``count`` fused updates with soft updates (``_numba_update.fused_updates``) on the
        consecutive B-row batches of ``rows`` (a contiguous tensor kept by the caller: its NumPy
        view is cached by address)."""
        space = self._nb_spaces.get(B)
        if space is None:
            space = self._nb_spaces[B] = self._numba_workspace(B)
        rows_np = self._nb_rows.get(rows.data_ptr())
        if rows_np is None or rows_np.shape[0] != rows.numel():
            rows_np = self._nb_rows[rows.data_ptr()] = rows.numpy().reshape(-1)
        meta, ws = space
        _nbu.fused_updates(*self._nb_args, rows_np, count, ws, meta, self._nb_hp)

    def _numba_workspace(self, B: int) -> tuple[np.ndarray, np.ndarray]:
        if not hasattr(self, "_nb_args"):
            a, c, cfg = self.actor_opt, self.critic_opt, self.cfg
            self._nb_args = (_nbu.sgemm_address(), self.flat.numpy().reshape(-1), self._grad.numpy(),
                             a.flat_exp_avg.numpy(), a.flat_exp_avg_sq.numpy(), c.flat_exp_avg.numpy(),
                             c.flat_exp_avg_sq.numpy(), a._step.view(1).numpy(), c._step.view(1).numpy())
            if a.beta1 != c.beta1 or a.beta2 != c.beta2 or a.eps != c.eps or a.weight_decay != 0.0:
                raise ValueError("Learner: the compiled update assumes the optimisers' default betas/eps")
            self._nb_hp = np.array([cfg.gamma, cfg.tau, a.lr, c.lr, a.beta1, a.beta2, a.eps, c.weight_decay,
                                    cfg.grad_clip, 1.0 if self._relu else 2.0], dtype=np.float64)
        sizes = lambda view: [view.W[0].shape[1]] + [W.shape[0] for W in view.W]  # noqa: E731
        meta, n = _nbu.layout(B, self.obs_dim, self.act_dim, self._cols, sizes(self.actor_view),
                              sizes(self.critic_view))
        assert meta[11] == self.flat.shape[1] and meta[10] == self._grad_a.numel()
        return meta, torch.zeros(max(n, 1)).numpy()  # torch's allocator: 64-byte aligned

    def soft_update(self) -> None:
        """θ' ← θ' + τ (θ − θ') for all four networks at once."""
        self.flat[1].lerp_(self.flat[0], self.cfg.tau)

    def _numba_rows(self, B: int, count: int) -> torch.Tensor:
        """The compiled path's batch rows for ``count`` batches of B (kept: cached by address)."""
        rows = self._nb_multi.get((B, count))
        if rows is None:
            rows = self._nb_multi[(B, count)] = torch.zeros((count * B, self.row_width))
        return rows

    def _workspace(self, B: int) -> "_Workspace":
        ws = self._ws.get(B)
        if ws is None:
            ws = self._ws[B] = _Workspace(self, B)
        return ws

    def _act_grad_(self, g: torch.Tensor, h: torch.Tensor, out: torch.Tensor) -> None:
        """out ← g · act'(pre-activation), from the activation's output h (out may be g)."""
        if self._relu:
            torch.ops.aten.threshold_backward.grad_input(g, h, 0.0, grad_input=out)
        else:
            torch.mul(g, torch.addcmul(self._one, h, h, value=-1.0), out=out)

    def _backward(self, gouts: list[torch.Tensor], gouts_t: list[torch.Tensor], ins: list[torch.Tensor],
                  Ws: list[torch.Tensor], grads: list[torch.Tensor]) -> None:
        """Weight and bias gradients of an MLP, written into ``grads`` (views of a flat
        gradient): gouts[-1] holds dL/d(output) on entry, gouts[i] receives dL/d(output of
        layer i) (gouts_t: their transposes), ins[i] is layer i's input."""
        for i in range(len(Ws) - 1, -1, -1):
            torch.mm(gouts_t[i], ins[i], out=grads[2 * i])
            torch.sum(gouts[i], 0, out=grads[2 * i + 1])
            if i > 0:
                torch.mm(gouts[i], Ws[i], out=gouts[i - 1])
                self._act_grad_(gouts[i - 1], ins[i], gouts[i - 1])

    @staticmethod
    def _pair_forward(act_, ins: list[torch.Tensor], outs: list[torch.Tensor],
                      pairs: list[tuple[torch.Tensor, torch.Tensor]]) -> None:
        """Online and target MLP at once: ins[0] is (2, B, in), row 0 for the online network;
        layer i reads ins[i] and writes outs[i] (ins[i + 1] is outs[i])."""
        last = len(pairs) - 1
        for i, (Wt, b) in enumerate(pairs):
            torch.baddbmm(b, ins[i], Wt, out=outs[i])
            if i < last:
                act_(outs[i])

    def _clip_flat(self, grad: torch.Tensor) -> None:
        if self.cfg.grad_clip > 0:
            norm = torch.linalg.vector_norm(grad)
            grad.mul_(torch.clamp(self.cfg.grad_clip / (norm + 1e-6), max=1.0))

    def _update_fast(self, ws: "_Workspace") -> None:
        """The update of ``_update_manual`` (no smoothness terms) on the rows ``ws.rows`` in the
        replay layout, with few tensor operations and no
        allocations: the online and target networks' forward passes on s and s' are batched
        (``baddbmm`` on (2, B, ·) strided views of ``rows``: the critic's inputs (s, a) and
        (s', μ'(s')) are the column windows at 0 and at s' once μ'(s') is written into the slot
        after s'), and so is the actor's forward on s, which the actor loss needs later with
        the same (not yet updated) actor weights; the actor loss then reuses ``rows`` with
        μ(s) written over a, after the critic's backward is done with a. Q of the actor loss is
        not evaluated, only its gradient. Every intermediate goes into a preallocated buffer
        (``_Workspace``), gradients into one flat tensor per network, Adam steps once per
        network. The rows are overwritten (a and the slot)."""
        act_ = self._act_
        # actor and actor target on (s, s'), then critic and critic target on ((s, a), (s', μ'(s')))
        self._pair_forward(act_, ws.a_in, ws.a_out, self._a_pair)
        torch.tanh(ws.pre[1], out=ws.slot)  # μ'(s') into the slot after s'
        self._pair_forward(act_, ws.c_in, ws.c_out, self._c_pair)
        # critic: d mean((q - y)^2) / dq with y = r + γ (1 - done) Q'(s', μ'(s'))
        torch.addcmul(ws.r, ws.not_done, ws.q[1], value=self.cfg.gamma, out=ws.y)
        torch.sub(ws.q[0], ws.y, out=ws.c_g[-1])  # (B/2) d mean((q - y)^2) / dq: Adam divides by B/2
        self._backward(ws.c_g, ws.c_g_t, ws.c_in0, self._c_W, self._gc)
        torch._foreach_add_(self._steps, 1.0)  # both optimisers' step counters at once
        if self.cfg.grad_clip > 0:
            self._grad_c.div_(ws.half_b)
            self._clip_flat(self._grad_c)
            self.critic_opt.step_flat(self._grad_c, count=False)
        else:
            self.critic_opt.step_flat(self._grad_c, count=False, grad_scale=ws.half_b)
        # actor: -mean Q(s, μ(s)) with the updated critic, through u = μ(s) = tanh(pre)
        torch.tanh(ws.pre[0], out=ws.u)  # μ(s) over a
        h = ws.su
        for (Wt, b), out in zip(self._c_Wt_b[:-1], ws.s_h):
            if self._relu:
                h = torch._addmm_activation(b, h, Wt, out=out)  # relu(addmm) in one call
            else:
                h = act_(torch.addmm(b, h, Wt, out=out))
        # dQ/d(last hidden) is the last weight row; the factor -1/B comes in at the end
        self._act_grad_(ws.last_w, ws.s_h[-1], ws.s_g[-1])
        for i in range(len(ws.s_h) - 1, 0, -1):
            torch.mm(ws.s_g[i], self._c_W[i], out=ws.s_g[i - 1])
            self._act_grad_(ws.s_g[i - 1], ws.s_h[i - 1], ws.s_g[i - 1])
        gpre = ws.a_g[-1]
        torch.mm(ws.s_g[0], self._c_W0a, out=gpre)
        gpre.mul_(torch.addcmul(ws.neg_inv_b, ws.u, ws.u, value=1.0 / ws.B, out=ws.tanh_grad))  # × -(1 - u²)/B
        self._backward(ws.a_g, ws.a_g_t, ws.a_in0, self._a_W, self._ga)
        self._clip_flat(self._grad_a)
        self.actor_opt.step_flat(self._grad_a, count=False)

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
