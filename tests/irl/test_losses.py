"""Each LogReg-IRL loss on hand-computed values."""

import math

import numpy as np
import pytest
import torch
from torch import nn

from comfort_irl.irl.losses import density_ratio_loss, l2_penalty, shaped_reward, transition_logit, transition_loss


def t(*x):
    return torch.tensor(x, dtype=torch.float64)


def test_density_ratio_loss_hand_computed():
    # expert: -ln σ(0) = ln 2, -ln σ(ln 3) = ln(4/3); baseline: -ln σ(-ln 3) = ln 4
    got = density_ratio_loss(t(0.0, math.log(3.0)), t(math.log(3.0)))
    want = (math.log(2.0) + math.log(4.0 / 3.0)) / 2 + math.log(4.0)
    assert float(got) == pytest.approx(want, rel=1e-12)
    assert float(density_ratio_loss(t(0.0), t(0.0))) == pytest.approx(2 * math.log(2.0))


def test_per_class_means_ignore_class_sizes():
    # eq. 21 averages each class over its own count: repeating a class changes nothing ...
    fe, fb = t(0.3, -1.2, 2.0), t(0.5, -0.7)
    assert float(density_ratio_loss(fe.repeat(5), fb)) == pytest.approx(float(density_ratio_loss(fe, fb)), rel=1e-12)
    # ... so with N* != N̄ the optimal constant logit is 0 = ln p*/p̄ for equal densities
    c = torch.zeros((), dtype=torch.float64, requires_grad=True)
    density_ratio_loss(c.expand(30), c.expand(70)).backward()
    assert abs(float(c.grad)) < 1e-12


def test_losses_are_stable_for_huge_logits():
    assert float(density_ratio_loss(t(1000.0), t(-1000.0))) == pytest.approx(0.0, abs=1e-12)
    assert float(density_ratio_loss(t(-1000.0), t(-1000.0))) == pytest.approx(1000.0)
    x = torch.tensor([-1e4, 1e4], dtype=torch.float32, requires_grad=True)
    loss = transition_loss(x[:1], x[1:])
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(x.grad).all()
    assert float(loss.detach()) == pytest.approx(2e4)


def test_transition_logit_eq23():
    # F − q − γV′ + V = 1 − 0.5 − 0.9·3 + 2 = −0.2
    got = transition_logit(t(1.0), t(0.5), t(2.0), t(3.0), 0.9)
    assert float(got) == pytest.approx(-0.2, abs=1e-12)
    # invariance of the classifier to q + c(1−γ), V + c (SPEC "What is identified")
    c, g = 7.0, 0.9
    a = transition_logit(t(0.4), t(1.1), t(-0.3), t(0.8), g)
    b = transition_logit(t(0.4), t(1.1 + c * (1 - g)), t(-0.3 + c), t(0.8 + c), g)
    assert float(a) == pytest.approx(float(b), abs=1e-12)


def test_shaped_reward_eq24():
    # −(q + γV′ − V) = −(0.5 + 0.9·3 − 2) = −1.2, and elementwise on batches
    assert float(shaped_reward(t(0.5), t(2.0), t(3.0), 0.9)) == pytest.approx(-1.2, abs=1e-12)
    got = shaped_reward(t(0.5, -1.0, 0.0), t(2.0, 0.0, 4.0), t(3.0, 1.0, -2.0), 0.5)
    assert got.tolist() == pytest.approx([-(0.5 + 1.5 - 2.0), -(-1.0 + 0.5 - 0.0), -(0.0 - 1.0 - 4.0)], abs=1e-12)
    # the eq. 23 logit is F plus this reward
    F, q, V, V1 = t(0.7), t(0.5), t(2.0), t(3.0)
    assert float(transition_logit(F, q, V, V1, 0.9)) == pytest.approx(0.7 - 1.2, abs=1e-12)
    # invariant to q + c(1−γ), V + c
    c, g = 7.0, 0.9
    a = shaped_reward(t(1.1), t(-0.3), t(0.8), g)
    b = shaped_reward(t(1.1 + c * (1 - g)), t(-0.3 + c), t(0.8 + c), g)
    assert float(a) == pytest.approx(float(b), abs=1e-12)


def test_transition_loss_uses_eq21_form():
    le, lb = t(0.2, -0.4), t(1.5)
    want = (math.log1p(math.exp(-0.2)) + math.log1p(math.exp(0.4))) / 2 + math.log1p(math.exp(1.5))
    assert float(transition_loss(le, lb)) == pytest.approx(want, rel=1e-12)


def test_empty_class_is_an_error():
    with pytest.raises(ValueError, match="both classes"):
        density_ratio_loss(t(), t(1.0))


@torch.no_grad()
def test_l2_penalty_weights_only():
    lin = nn.Linear(2, 1)
    lin.weight.copy_(torch.tensor([[1.0, 2.0]]))
    lin.bias.fill_(10.0)
    lin2 = nn.Linear(1, 1)
    lin2.weight.fill_(3.0)
    # (λ/2)(1 + 4 + 9), biases excluded
    assert float(l2_penalty([lin, nn.Sequential(lin2)], 0.2)) == pytest.approx(0.1 * 14.0)
    assert float(l2_penalty(lin, 0.0)) == 0.0
    assert np.isclose(float(l2_penalty(nn.Sequential(lin, nn.SELU()), 2.0)), 5.0)
