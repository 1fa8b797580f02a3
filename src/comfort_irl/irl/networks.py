"""The three LogReg-IRL networks (paper §II-B, §IV-C).

All three are the same kind of MLP: the paper's is 31→24→12→6→1 with SELU activations and
dropout 0.2 on the input, 0.5 on the hidden layers. The input dimension is an argument, so the
same code runs on any state vector; ``hidden=()`` gives a linear model (used by the tabular
known-solution test, where one-hot states make a linear F, q̃, Ṽ exact).

``build_networks(architecture(...))`` is how the trainer makes the three networks and how
``RewardModel.load`` rebuilds them from the saved architecture record, so both read this file.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn

__all__ = [
    "mlp",
    "density_ratio_net",
    "state_cost_net",
    "state_value_net",
    "NETWORK_NAMES",
    "architecture",
    "build_networks",
    "FastDropout",
]

PAPER_HIDDEN: tuple[int, ...] = (24, 12, 6)  # paper §IV-C: (31, 24), (24, 12), (12, 6), (6, 1)


class FastDropout(nn.Module):
    """Inverted dropout, as ``nn.Dropout(p)``, with cheaper random bits.

    Measured here (torch 2.13 CPU, one thread): ``nn.Dropout``'s Bernoulli sampling was ~75 % of
    a training step of the paper's MLP at batch 8192; this version draws 16 random bits per
    element with ``torch.randint`` (the default generator, so ``torch.manual_seed`` governs it)
    and keeps an element when they clear a threshold: the drop rate is ``p`` to within 2⁻¹⁶.
    Identity in eval mode.
    """

    def __init__(self, p: float) -> None:
        super().__init__()
        if not 0.0 <= p < 1.0:
            raise ValueError(f"FastDropout: p must be in [0, 1), got {p}")
        self.p = float(p)
        self._threshold = -32768 + round(self.p * 65536)  # int16 uniform on [-32768, 32767]
        self._scale = 1.0 / (1.0 - self.p)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0.0:
            return x
        n = x.numel()
        words = torch.randint(-(2**31), 2**31 - 1, ((n + 1) // 2,), dtype=torch.int32)
        bits = words.view(torch.int16)[:n].view(x.shape)
        return x * ((bits >= self._threshold).to(x.dtype) * self._scale)

    def extra_repr(self) -> str:
        return f"p={self.p}"


def _lecun_normal_(module: nn.Module) -> None:
    # SELU's self-normalisation assumes LeCun-normal weights (Klambauer et al. 2017, ref. [16]).
    for m in module.modules():
        if isinstance(m, nn.Linear):
            nn.init.normal_(m.weight, mean=0.0, std=1.0 / math.sqrt(m.in_features))
            nn.init.zeros_(m.bias)


def mlp(
    in_dim: int,
    hidden: tuple[int, ...] = PAPER_HIDDEN,
    dropout_in: float = 0.2,
    dropout_hidden: float = 0.5,
) -> nn.Sequential:
    """A scalar-output MLP: FastDropout(dropout_in) → [Linear → SELU → FastDropout(dropout_hidden)]* →
    Linear(·, 1). Input (N, in_dim), output (N, 1).

    Dropout follows the input and every hidden layer (paper §IV-C: "20% and 50% to the input
    layer and the hidden layer"); a rate of 0 leaves the layer out. Weights are LeCun-normal,
    biases zero.
    """
    if in_dim < 1:
        raise ValueError(f"mlp: in_dim must be >= 1, got {in_dim}")
    if any(h < 1 for h in hidden):
        raise ValueError(f"mlp: hidden widths must be >= 1, got {hidden}")
    for name, p in (("dropout_in", dropout_in), ("dropout_hidden", dropout_hidden)):
        if not 0.0 <= p < 1.0:
            raise ValueError(f"mlp: {name} must be in [0, 1), got {p}")
    layers: list[nn.Module] = []
    if dropout_in > 0:
        layers.append(FastDropout(dropout_in))
    width = in_dim
    for h in hidden:
        layers += [nn.Linear(width, h), nn.SELU()]
        if dropout_hidden > 0:
            layers.append(FastDropout(dropout_hidden))
        width = h
    layers.append(nn.Linear(width, 1))
    net = nn.Sequential(*layers)
    _lecun_normal_(net)
    return net


def density_ratio_net(in_dim: int, **kwargs) -> nn.Sequential:
    """F(s) = f_x(s; w_x), the logit of the state classifier (eqs. 17–20). Same args as ``mlp``."""
    return mlp(in_dim, **kwargs)


def state_cost_net(in_dim: int, **kwargs) -> nn.Sequential:
    """q̃(s) = f_q(s; w_q), the state-dependent cost (eqs. 22–24). Same args as ``mlp``."""
    return mlp(in_dim, **kwargs)


def state_value_net(in_dim: int, **kwargs) -> nn.Sequential:
    """Ṽ(s) = f_V(s; w_V), the state value (eqs. 22–24). Same args as ``mlp``."""
    return mlp(in_dim, **kwargs)



# The saved model's tensor prefixes, in the order the networks are built (fixes a seeded init).
NETWORK_NAMES: tuple[str, ...] = ("density_ratio_net", "state_cost_net", "state_value_net")
_CONSTRUCTORS = {"density_ratio_net": density_ratio_net, "state_cost_net": state_cost_net, "state_value_net": state_value_net}


def architecture(
    in_dim: int, hidden: tuple[int, ...] = PAPER_HIDDEN, dropout_in: float = 0.2, dropout_hidden: float = 0.5
) -> dict[str, Any]:
    """The architecture record saved with a reward model (JSON-ready; ``build_networks`` reads it)."""
    return {
        "in_dim": int(in_dim),
        "hidden": [int(h) for h in hidden],
        "dropout_in": float(dropout_in),
        "dropout_hidden": float(dropout_hidden),
        "activation": "selu",
    }


def build_networks(arch: dict[str, Any]) -> dict[str, nn.Sequential]:
    """F, q̃ and Ṽ (keyed by ``NETWORK_NAMES``) from an ``architecture`` record, freshly initialised."""
    if arch.get("activation", "selu") != "selu":
        raise ValueError(f"build_networks: activation {arch['activation']!r}; these networks are SELU only")
    kwargs = dict(
        hidden=tuple(int(h) for h in arch["hidden"]),
        dropout_in=float(arch["dropout_in"]),
        dropout_hidden=float(arch["dropout_hidden"]),
    )
    return {name: _CONSTRUCTORS[name](int(arch["in_dim"]), **kwargs) for name in NETWORK_NAMES}
