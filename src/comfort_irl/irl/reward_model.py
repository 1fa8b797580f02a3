"""The trained LogReg-IRL reward: F, q̃, Ṽ behind a NumPy-in/NumPy-out interface.

Inputs are always RAW states (N, D) in the units the data came in; the model normalises them
with the ``ObsNormalizer`` it was trained with. All methods run the networks in eval mode (no
dropout) without gradients, except ``state_cost_gradient``.

Terminal states and the additive constant
-----------------------------------------
The data fix q̃ and Ṽ only up to q̃ + c(1−γ), Ṽ + c; the shaped reward of eq. 24 is invariant to
that c, but its LEVEL is not free of consequence: an RL agent bootstraps zero after a terminal
step, so a terminal state is implicitly priced at 0 per step. When r is mostly negative (as it is
on baseline-like behaviour, where E[r] ≈ −KL(p̄‖p*) in the LMDP), leaving the track then looks
cheaper than driving on. ``TerminalPricing`` fixes this explicitly:

* ``"absorbing"``: a failure terminal is an absorbing state whose every step earns
  ``failure_step_reward`` (from the data: a low quantile of the shaped reward over the baseline
  transitions, i.e. "priced like the worst baseline states"). Its discounted tail,
  γ/(1−γ)·failure_step_reward, is added to the reward of the transition INTO it, which is exactly
  the absorbing state under zero bootstrapping. A finished course (``success``) is priced as if
  the car drove on like the experts: tail γ/(1−γ)·success_step_reward (a typical expert shaped
  reward), or no tail if ``success_step_reward`` is None.
* ``"offset"`` (``DEFAULT_TERMINAL_PRICING``, the default of ``TerminalPricing`` and of
  ``IRLConfig.terminal_pricing``, chosen by measurement on the shaped-reward stage; numbers in
  that field's help): subtract ``failure_step_reward`` from every transition, so that the absorbing
  failure state's per-step reward is 0, which is what termination gives; the same ordering of
  infinite-horizon returns as "absorbing", with no large terminal reward (success tails priced
  relative to the same offset).
* ``"none"``: eq. 24 as printed; terminal transitions get only r(s, s′).
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from ..rollout.normalization import ObsNormalizer
from ..io import ArtifactError, load_model, save_model
from .losses import shaped_reward
from .networks import NETWORK_NAMES, FastDropout, build_networks

__all__ = ["RewardModel", "TerminalPricing", "TerminalMode", "TERMINAL_MODES", "DEFAULT_TERMINAL_PRICING", "FORMAT"]

FORMAT = "comfort_irl.reward_model"
FORMAT_VERSION = 1
_CHUNK = 65536  # rows per forward pass; bounds memory on large arrays

TerminalMode = Literal["absorbing", "offset", "none"]
TERMINAL_MODES: tuple[str, ...] = typing.get_args(TerminalMode)
# The one default terminal pricing, read by TerminalPricing, RewardModel and IRLConfig.terminal_pricing.
DEFAULT_TERMINAL_PRICING: TerminalMode = "offset"


@dataclasses.dataclass(frozen=True)
class TerminalPricing:
    """How ``transition_reward`` prices episode ends (see the module docstring).

    mode: "absorbing", "offset" or "none" (default ``DEFAULT_TERMINAL_PRICING``).
    failure_step_reward: per-step shaped reward of the absorbing failure state.
    success_step_reward: per-step reward a finished course is priced at; None = no tail.
    source: how the two numbers were chosen (recorded with the model).

    With the default numbers (0.0, None) every mode leaves eq. 24 unchanged.
    """

    mode: TerminalMode = DEFAULT_TERMINAL_PRICING
    failure_step_reward: float = 0.0
    success_step_reward: float | None = None
    source: str = "manual"

    def __post_init__(self) -> None:
        if self.mode not in TERMINAL_MODES:
            raise ValueError(f"TerminalPricing.mode: {self.mode!r} is not one of {list(TERMINAL_MODES)}")
        if not np.isfinite(self.failure_step_reward):
            raise ValueError(f"TerminalPricing.failure_step_reward must be finite, got {self.failure_step_reward}")
        if self.success_step_reward is not None and not np.isfinite(self.success_step_reward):
            raise ValueError(f"TerminalPricing.success_step_reward must be finite or None, got {self.success_step_reward}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TerminalPricing":
        try:
            return cls(**d)
        except TypeError as exc:
            raise ValueError(f"TerminalPricing.from_dict: {exc}") from exc


def _eval_ops(net: nn.Module) -> tuple[tuple[torch.Tensor, torch.Tensor, bool], ...] | None:
    """An eval-mode ``networks.mlp`` as (weight, bias, SELU after) per Linear (dropout is the
    identity in eval mode); None for any other module layout (then the module is called)."""
    if not isinstance(net, nn.Sequential):
        return None
    ops: list[list[Any]] = []
    for m in net:
        if isinstance(m, nn.Linear):
            ops.append([m.weight, m.bias, False])
        elif isinstance(m, nn.SELU) and ops and not ops[-1][2] and not m.inplace:
            ops[-1][2] = True
        elif not isinstance(m, (FastDropout, nn.Dropout)):
            return None
    return tuple((w, b, selu) for w, b, selu in ops) if ops else None


class RewardModel:
    """F(s), q̃(s), Ṽ(s) and the shaped reward r(s, s′) = −(q̃(s) + γṼ(s′) − Ṽ(s)) (eq. 24).

    F is the eq. 21 (per-class-mean) optimum, an estimate of ln p*(s)/p̄(s) itself; eq. 20's
    pooled-loss F would be this minus ln(N̄/N*). A constant in F only shifts q̃ by a constant.

    Args:
      density_ratio_net, state_cost_net, state_value_net: the three networks (``networks.build_networks``).
      gamma: the discount γ of eqs. 22–24 (recorded; the RL stage should use the same).
      normalizer: maps raw states to network inputs.
      architecture: the ``networks.architecture`` record the networks were built from (rebuilt on load).
      terminal: ``TerminalPricing`` used by ``transition_reward`` (default: its defaults, which
        add nothing to eq. 24).
      meta: training provenance (data summary, losses, configuration), saved with the model.
    """

    def __init__(
        self,
        density_ratio_net: nn.Module,
        state_cost_net: nn.Module,
        state_value_net: nn.Module,
        *,
        gamma: float,
        normalizer: ObsNormalizer,
        architecture: dict[str, Any],
        terminal: TerminalPricing | None = None,
        meta: dict[str, Any] | None = None,
    ) -> None:
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"RewardModel: gamma must be in (0, 1], got {gamma}")
        if normalizer.dim != int(architecture["in_dim"]):
            raise ValueError(
                f"RewardModel: normaliser has {normalizer.dim} features, networks take {architecture['in_dim']}"
            )
        self.density_ratio_net = density_ratio_net.eval().requires_grad_(False)
        self.state_cost_net = state_cost_net.eval().requires_grad_(False)
        self.state_value_net = state_value_net.eval().requires_grad_(False)
        self.gamma = float(gamma)
        self.normalizer = normalizer
        self.architecture = dict(architecture, hidden=list(architecture["hidden"]))
        self.terminal = terminal or TerminalPricing(source="default")  # zero prices: eq. 24 unchanged
        if self.terminal.mode == "absorbing" and self.gamma >= 1.0:
            raise ValueError("RewardModel: 'absorbing' terminal pricing needs gamma < 1 (its tail is γ/(1−γ))")
        self.meta = dict(meta or {})
        self._scale = torch.as_tensor(1.0 / normalizer.scale, dtype=torch.float32)
        self._ops: dict[int, tuple[tuple[torch.Tensor, torch.Tensor, bool], ...]] = {}

    # ------------------------------------------------------------------ evaluation
    @property
    def obs_dim(self) -> int:
        """Number of state features the model takes."""
        return self.normalizer.dim

    def _flat(self, s: np.ndarray, name: str) -> tuple[np.ndarray, tuple[int, ...]]:
        s = np.asarray(s)
        if s.ndim == 0 or s.shape[-1] != self.obs_dim:
            raise ValueError(f"RewardModel: {name} has shape {s.shape}; expected (..., {self.obs_dim}) raw states")
        return s.reshape(-1, self.obs_dim), s.shape[:-1]

    def _inputs(self, s: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(self.normalizer(s))

    def _run(self, net: nn.Module, x: torch.Tensor) -> torch.Tensor:
        """``net(x)`` in eval mode: the same kernels on the same tensors, called directly
        (``_eval_ops``), where the module calls cost more than the arithmetic on a few rows."""
        ops = self._ops.get(id(net)) if not net.training else None
        if ops is None:
            if net.training or (ops := _eval_ops(net)) is None:
                return net(x)
            self._ops[id(net)] = ops
        for weight, bias, selu in ops:
            x = torch._C._nn.linear(x, weight, bias)
            if selu:
                x = torch.selu(x)
        return x

    @torch.inference_mode()
    def _apply(self, net: nn.Module, s: np.ndarray, name: str = "s") -> np.ndarray:
        flat, lead = self._flat(s, name)
        out = np.empty(flat.shape[0], dtype=np.float32)
        for a in range(0, flat.shape[0], _CHUNK):
            out[a : a + _CHUNK] = self._run(net, self._inputs(flat[a : a + _CHUNK]))[:, 0].numpy()
        return out.reshape(lead)

    def density_ratio(self, s: np.ndarray) -> np.ndarray:
        """F(s), the logit of "expert" for states s (..., D) → (...) float32."""
        return self._apply(self.density_ratio_net, s)

    def state_cost(self, s: np.ndarray) -> np.ndarray:
        """q̃(s) for states (..., D) → (...) float32."""
        return self._apply(self.state_cost_net, s)

    def state_value(self, s: np.ndarray) -> np.ndarray:
        """Ṽ(s) for states (..., D) → (...) float32."""
        return self._apply(self.state_value_net, s)

    @torch.inference_mode()
    def shaped_reward(self, s: np.ndarray, s_next: np.ndarray) -> np.ndarray:
        """r(s, s′) = −(q̃(s) + γṼ(s′) − Ṽ(s)) (eq. 24) for (..., D) pairs → (...) float32."""
        flat, lead = self._flat(s, "s")
        flat_next, lead_next = self._flat(s_next, "s_next")
        if lead != lead_next:
            raise ValueError(f"RewardModel.shaped_reward: s {np.shape(s)} and s_next {np.shape(s_next)} differ")
        out = np.empty(flat.shape[0], dtype=np.float32)
        for a in range(0, flat.shape[0], _CHUNK):
            x = self._inputs(flat[a : a + _CHUNK])
            x_next = self._inputs(flat_next[a : a + _CHUNK])
            n = x.shape[0]
            v = self._run(self.state_value_net, torch.cat([x, x_next]))[:, 0]
            q = self._run(self.state_cost_net, x)[:, 0]
            v, q = v.numpy(), q.numpy()  # eq. 24 on NumPy float32: the same four operations, less overhead
            out[a : a + n] = shaped_reward(q, v[:n], v[n:], self.gamma)
        return out.reshape(lead)

    def terminal_tails(self) -> tuple[float, float]:
        """(reward added on a failure terminal step, reward added on a success terminal step),
        and the constant added to every step is ``step_offset``; see the module docstring."""
        t = self.terminal
        if t.mode == "none":
            return 0.0, 0.0
        tail = self.gamma / (1.0 - self.gamma) if self.gamma < 1.0 else 0.0
        succ = 0.0 if t.success_step_reward is None else t.success_step_reward
        if t.mode == "absorbing":
            return tail * t.failure_step_reward, tail * succ
        # offset: every step is shifted by -failure_step_reward, the failure state's tail is 0
        return 0.0, (0.0 if t.success_step_reward is None else tail * (succ - t.failure_step_reward))

    @property
    def step_offset(self) -> float:
        """Constant added to every transition's shaped reward ("offset" mode only)."""
        return -self.terminal.failure_step_reward if self.terminal.mode == "offset" else 0.0

    def transition_reward(
        self,
        s: np.ndarray,
        s_next: np.ndarray,
        terminated: np.ndarray,
        success: np.ndarray | None = None,
    ) -> np.ndarray:
        """The reward an RL agent should receive for (s, s′) transitions, (N, D) raw states.

        ``terminated[i]`` True: s′ ends the episode (the agent will bootstrap nothing after it).
        ``success[i]`` True: that end is a finished course, not a failure; default all False,
        i.e. every termination is a failure (off track). Truncations are not terminations.
        Returns float32 (N,): shaped reward (eq. 24) + step offset + terminal tail, per
        ``self.terminal``.
        """
        r = np.asarray(self.shaped_reward(s, s_next), dtype=np.float32).reshape(-1)
        n = r.shape[0]
        term = np.asarray(terminated, dtype=bool).reshape(-1)
        if term.shape[0] != n:
            raise ValueError(f"RewardModel.transition_reward: terminated has {term.shape[0]} entries for {n} transitions")
        succ = np.zeros(n, bool) if success is None else np.asarray(success, dtype=bool).reshape(-1)
        if succ.shape[0] != n:
            raise ValueError(f"RewardModel.transition_reward: success has {succ.shape[0]} entries for {n} transitions")
        fail_tail, succ_tail = self.terminal_tails()
        out = r + np.float32(self.step_offset)
        out = out + np.where(term & ~succ, np.float32(fail_tail), np.float32(0.0))
        out = out + np.where(term & succ, np.float32(succ_tail), np.float32(0.0))
        return out.astype(np.float32)

    def state_cost_gradient(self, s: np.ndarray) -> np.ndarray:
        """∂q̃/∂s with respect to the RAW state (chain rule through the normaliser:
        ∂q̃/∂s_k = ∂q̃/∂x_k / scale_k), for states (N, D) → (N, D) float32, units of q̃ per unit
        of each sensor."""
        flat, lead = self._flat(s, "s")
        out = np.empty(flat.shape, dtype=np.float32)
        for a in range(0, flat.shape[0], _CHUNK):
            x = self._inputs(flat[a : a + _CHUNK]).requires_grad_(True)
            with torch.enable_grad():
                q = self.state_cost_net(x)[:, 0].sum()
                (g,) = torch.autograd.grad(q, x)
            out[a : a + x.shape[0]] = (g * self._scale).numpy()
        return out.reshape(*lead, self.obs_dim)

    # ------------------------------------------------------------------ variants
    def with_terminal(self, terminal: TerminalPricing) -> "RewardModel":
        """The same networks with another terminal pricing (networks shared, not copied)."""
        return RewardModel(
            self.density_ratio_net,
            self.state_cost_net,
            self.state_value_net,
            gamma=self.gamma,
            normalizer=self.normalizer,
            architecture=self.architecture,
            terminal=terminal,
            meta=self.meta,
        )

    # ------------------------------------------------------------------ persistence
    def check_compatible(
        self,
        obs_dim: int | None = None,
        normalizer: ObsNormalizer | None = None,
        where: str = "reward model",
    ) -> None:
        """Raise ``ArtifactError`` saying exactly what differs if the model does not take
        ``obs_dim`` features or was trained with another normaliser than ``normalizer``."""
        problems = []
        if obs_dim is not None and int(obs_dim) != self.obs_dim:
            problems.append(f"observation dimension: model takes {self.obs_dim}, data/env has {obs_dim}")
        if normalizer is not None:
            diffs = self.normalizer.differences(normalizer)
            if self.normalizer.kind != normalizer.kind:
                diffs.insert(0, f"kind {self.normalizer.kind!r} vs {normalizer.kind!r}")
            if diffs:
                shown = "; ".join(diffs[:8]) + (f"; ... ({len(diffs) - 8} more)" if len(diffs) > 8 else "")
                problems.append(f"normaliser (model vs expected): {shown}")
        if problems:
            raise ArtifactError(f"{where}: incompatible: " + " | ".join(problems))

    def save(self, stem: str | Path) -> tuple[Path, Path]:
        """Write STEM.safetensors (weights) and STEM.json (architecture, γ, normaliser,
        terminal pricing, training provenance), atomically."""
        tensors = {}
        for name in NETWORK_NAMES:
            for k, v in getattr(self, name).state_dict().items():
                tensors[f"{name}.{k}"] = v
        meta = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "obs_dim": self.obs_dim,
            "architecture": self.architecture,
            "gamma": self.gamma,
            "normalizer": self.normalizer.to_dict(),
            "terminal": self.terminal.to_dict(),
            **{k: v for k, v in self.meta.items() if k not in ("format", "format_version")},
        }
        return save_model(stem, tensors, meta)

    @classmethod
    def load(
        cls,
        stem: str | Path,
        expected_obs_dim: int | None = None,
        expected_normalizer: ObsNormalizer | None = None,
    ) -> "RewardModel":
        """Load a model written by ``save``; check it against the data/env it will be used with
        (``expected_obs_dim``, ``expected_normalizer``) and raise ``ArtifactError`` naming the
        file and every difference."""
        stem = Path(stem)
        arrays, meta = load_model(stem)
        where = str(stem.with_suffix(".json"))
        if meta.get("format") != FORMAT:
            raise ArtifactError(f"{where}: not a reward model (format {meta.get('format')!r}, expected {FORMAT!r})")
        if int(meta.get("format_version", -1)) > FORMAT_VERSION:
            raise ArtifactError(f"{where}: format_version {meta.get('format_version')} is newer than {FORMAT_VERSION}")
        try:
            arch = meta["architecture"]
            normalizer = ObsNormalizer.from_dict(meta["normalizer"])
            gamma = float(meta["gamma"])
            terminal = TerminalPricing.from_dict(meta["terminal"])
            nets = build_networks(arch)
        except (KeyError, ValueError, TypeError) as exc:
            raise ArtifactError(f"{where}: bad or missing field ({exc})") from exc
        for name, net in nets.items():
            expected = net.state_dict()
            got = {k[len(name) + 1 :]: v for k, v in arrays.items() if k.startswith(name + ".")}
            missing = sorted(set(expected) - set(got))
            extra = sorted(set(got) - set(expected))
            if missing or extra:
                raise ArtifactError(
                    f"{stem.with_suffix('.safetensors')}: {name} tensors do not match the architecture "
                    f"in {where}: missing {missing}, unexpected {extra}"
                )
            for k, v in got.items():
                if tuple(v.shape) != tuple(expected[k].shape):
                    raise ArtifactError(
                        f"{stem.with_suffix('.safetensors')}: {name}.{k} has shape {tuple(v.shape)}, "
                        f"architecture wants {tuple(expected[k].shape)}"
                    )
            net.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in got.items()})
        rest = {k: v for k, v in meta.items() if k not in ("format", "format_version", "obs_dim", "architecture", "gamma", "normalizer", "terminal")}
        model = cls(
            nets["density_ratio_net"],
            nets["state_cost_net"],
            nets["state_value_net"],
            gamma=gamma,
            normalizer=normalizer,
            architecture=arch,
            terminal=terminal,
            meta=rest,
        )
        if int(meta.get("obs_dim", model.obs_dim)) != model.obs_dim:
            raise ArtifactError(f"{where}: obs_dim {meta.get('obs_dim')} disagrees with the normaliser ({model.obs_dim})")
        model.check_compatible(expected_obs_dim, expected_normalizer, where=where)
        return model

    def __repr__(self) -> str:
        return (
            f"RewardModel(obs_dim={self.obs_dim}, hidden={self.architecture['hidden']}, gamma={self.gamma}, "
            f"normalizer={self.normalizer.kind!r}, terminal={self.terminal.mode!r})"
        )
