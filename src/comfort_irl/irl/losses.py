"""LogReg-IRL losses and the shaped reward as pure functions of network outputs (paper §II-B).

Every log-likelihood is written with softplus, ``-ln σ(x) = softplus(-x)``, which is finite for
any logit; no ``exp`` of a raw logit appears. Labels: η = +1 expert (D*), η = −1 baseline (D̄).
"""

from __future__ import annotations

from typing import Iterable

import torch
import torch.nn.functional as Fn
from torch import nn

__all__ = [
    "density_ratio_loss",
    "transition_logit",
    "transition_loss",
    "shaped_reward",
    "l2_penalty",
    "logistic_loss",
]


def logistic_loss(logit_expert: torch.Tensor, logit_baseline: torch.Tensor) -> torch.Tensor:
    """Per-class-mean negative log-likelihood of eq. 21 (without the L2 term):

        −(1/N̄) Σ_j ln C(−1|·_j) − (1/N*) Σ_i ln C(+1|·_i),   C(η|·) = σ(η·logit),

    i.e. ``mean(softplus(−logit_expert)) + mean(softplus(logit_baseline))``. Each class is
    averaged over its own count, so the optimum logit is ln p*/p̄ itself whatever N*/N̄ is
    (a loss pooled over both sets would give ln p*/p̄ − ln(N̄/N*), the form of eq. 20).
    """
    if logit_expert.numel() == 0 or logit_baseline.numel() == 0:
        raise ValueError("logistic_loss: both classes need at least one sample")
    return Fn.softplus(-logit_expert).mean() + Fn.softplus(logit_baseline).mean()


def density_ratio_loss(F_expert: torch.Tensor, F_baseline: torch.Tensor) -> torch.Tensor:
    """Eq. 21 for the density-ratio network F, data term only: F_expert = F(s*_i) on expert
    states, F_baseline = F(s̄_j) on baseline states, C(η|s) = 1/(1 + exp(−η F(s))) (eqs. 17–18).
    Add ``l2_penalty`` for the (λ/2)‖w‖² term."""
    return logistic_loss(F_expert, F_baseline)


def transition_logit(
    F_s: torch.Tensor, q_s: torch.Tensor, V_s: torch.Tensor, V_next: torch.Tensor, gamma: float
) -> torch.Tensor:
    """The exponent of the transition classifier of eq. 23, F(s) − q̃(s) − γṼ(s′) + Ṽ(s), an
    estimate of ln p*(s, s′)/p̄(s, s′) (eq. 22, up to eq. 20's constant)."""
    return F_s - q_s - gamma * V_next + V_s


def shaped_reward(q_s: torch.Tensor, V_s: torch.Tensor, V_next: torch.Tensor, gamma: float) -> torch.Tensor:
    """The shaped reward of eq. 24, r(s, s′) = −(q̃(s) + γṼ(s′) − Ṽ(s)), from q̃(s), Ṽ(s), Ṽ(s′)."""
    return -(q_s + gamma * V_next - V_s)


def transition_loss(logit_expert: torch.Tensor, logit_baseline: torch.Tensor) -> torch.Tensor:
    """The eq. 21 loss form applied to the transition classifier of eq. 23 (the weights of q̃
    and Ṽ are fitted with it, paper: "estimated using Eqs. (21), (23)"): per-class means of
    −ln C(+1|s*, s*′) and −ln C(−1|s̄, s̄′), logits from ``transition_logit``."""
    return logistic_loss(logit_expert, logit_baseline)


def l2_penalty(nets: nn.Module | Iterable[nn.Module], lam: float) -> torch.Tensor:
    """(λ/2)‖w‖² of eq. 21 over the weight matrices of ``nets``.

    Biases are left out (our choice; the paper's w is not itemised): a penalised output bias
    would pull F's level away from ln p*/p̄, and that level feeds q̃ one-to-one.
    """
    if isinstance(nets, nn.Module):
        nets = [nets]
    total = torch.zeros(())
    for net in nets:
        for m in net.modules():
            if isinstance(m, nn.Linear):
                total = total + m.weight.pow(2).sum()
    return 0.5 * lam * total
