"""Each LogReg-IRL loss on hand-computed values."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from comfort_irl.irl.losses import density_ratio_loss, l2_penalty, shaped_reward, transition_logit, transition_loss

sys.path.insert(0, str(Path(__file__).parents[1]))
from float_bounds import LIBM_ULPS, U64, gamma  # noqa: E402

# The hand values below are float64 (tests/float_bounds.py): a side is within gamma(n, U64) of
# the exact value times the magnitudes it sums, n the roundings on its longest path; an exp or a
# log1p (torch's own, or libm's in math) counts 2 LIBM_ULPS. softplus = log1p(exp(x)) passes a
# relative error of its exp or log1p on with a factor <= 1, and its argument's absolute one
# with its slope σ(x) <= 1.
SOFTPLUS = 2 * 2 * LIBM_ULPS  # roundings of one softplus, relative


def t(*x):
    return torch.tensor(x, dtype=torch.float64)


def test_density_ratio_loss_hand_computed():
    # expert: -ln σ(0) = ln 2, -ln σ(ln 3) = ln(4/3); baseline: -ln σ(-ln 3) = ln 4
    got = density_ratio_loss(t(0.0, math.log(3.0)), t(math.log(3.0)))
    want = (math.log(2.0) + math.log(4.0 / 3.0)) / 2 + math.log(4.0)
    # tol: positive terms, so relative bounds add: got's softplus terms SOFTPLUS each, plus the
    # argument ln 3 (2 LIBM_ULPS relative, times σ·|x|/softplus <= 1); want's logs 2 LIBM_ULPS
    # plus 4/3's rounding (times 1/ln(4/3) = 3.5, taken 4); each side's mean and sum 3 more
    assert float(got) == pytest.approx(want, rel=gamma(SOFTPLUS + 2 * LIBM_ULPS + 3, U64) + gamma(2 * LIBM_ULPS + 4 + 3, U64))
    assert float(density_ratio_loss(t(0.0), t(0.0))) == pytest.approx(2 * math.log(2.0))


def test_per_class_means_ignore_class_sizes():
    # eq. 21 averages each class over its own count: repeating a class changes nothing ...
    fe, fb = t(0.3, -1.2, 2.0), t(0.5, -0.7)
    # tol: the same terms (each within SOFTPLUS of exact: a tail element may take another exp
    # than the SIMD lanes), averaged over 15 and over 3: positive terms, each side within
    # SOFTPLUS plus 14 additions, the division and the final sum
    assert float(density_ratio_loss(fe.repeat(5), fb)) == pytest.approx(float(density_ratio_loss(fe, fb)), rel=2 * gamma(SOFTPLUS + 16, U64))
    # ... so with N* != N̄ the optimal constant logit is 0 = ln p*/p̄ for equal densities
    c = torch.zeros((), dtype=torch.float64, requires_grad=True)
    density_ratio_loss(c.expand(30), c.expand(70)).backward()
    assert abs(float(c.grad)) < 1e-12


def test_losses_are_stable_for_huge_logits():
    # 2 softplus(−1000) = 2 log1p(e^−1000), e^−1000 underflows to 0: 0 is the correctly rounded value
    assert float(density_ratio_loss(t(1000.0), t(-1000.0))) == 0.0
    assert float(density_ratio_loss(t(-1000.0), t(-1000.0))) == pytest.approx(1000.0)
    x = torch.tensor([-1e4, 1e4], dtype=torch.float32, requires_grad=True)
    loss = transition_loss(x[:1], x[1:])
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(x.grad).all()
    assert float(loss.detach()) == pytest.approx(2e4)


def test_transition_logit_eq23():
    # F − q − γV′ + V = 1 − 0.5 − 0.9·3 + 2 = −0.2
    got = transition_logit(t(1.0), t(0.5), t(2.0), t(3.0), 0.9)
    # tol: terms 1 + 0.5 + 2.7 + 2 = 6.2; longest path 0.9's rounding, γ·V′, three additions;
    # the literal −0.2's rounding one more
    assert float(got) == pytest.approx(-0.2, abs=gamma(6, U64) * 6.2)
    # invariance of the classifier to q + c(1−γ), V + c (SPEC "What is identified")
    c, g = 7.0, 0.9
    a = transition_logit(t(0.4), t(1.1), t(-0.3), t(0.8), g)
    b = transition_logit(t(0.4), t(1.1 + c * (1 - g)), t(-0.3 + c), t(0.8 + c), g)
    # tol: equal for the float g exactly, but for the shifted inputs' roundings (two in q + c(1−g),
    # one in V + c) and each side's own: longest path 5 roundings, terms of b <= 0.4 + 1.8 + 7.02
    # + 6.7 < 16, of a < 2.6
    assert float(a) == pytest.approx(float(b), abs=gamma(5, U64) * (16 + 2.6))


def test_shaped_reward_eq24():
    # −(q + γV′ − V) = −(0.5 + 0.9·3 − 2) = −1.2, and elementwise on batches
    # tol: terms 0.5 + 2.7 + 2 = 5.2; longest path 0.9's rounding, γ·V′, two additions, −1.2's own
    assert float(shaped_reward(t(0.5), t(2.0), t(3.0), 0.9)) == pytest.approx(-1.2, abs=gamma(5, U64) * 5.2)
    got = shaped_reward(t(0.5, -1.0, 0.0), t(2.0, 0.0, 4.0), t(3.0, 1.0, -2.0), 0.5)
    # halves and small integers: every operation on either side is exact
    assert got.tolist() == [-(0.5 + 1.5 - 2.0), -(-1.0 + 0.5 - 0.0), -(0.0 - 1.0 - 4.0)]
    # the eq. 23 logit is F plus this reward
    F, q, V, V1 = t(0.7), t(0.5), t(2.0), t(3.0)
    # tol: the logit's terms 0.7 + 0.5 + 2.7 + 2 = 5.9, 5 roundings deep (as above); 0.7 − 1.2 two
    assert float(transition_logit(F, q, V, V1, 0.9)) == pytest.approx(0.7 - 1.2, abs=gamma(5, U64) * 5.9 + gamma(2, U64) * 1.9)
    # invariant to q + c(1−γ), V + c
    c, g = 7.0, 0.9
    a = shaped_reward(t(1.1), t(-0.3), t(0.8), g)
    b = shaped_reward(t(1.1 + c * (1 - g)), t(-0.3 + c), t(0.8 + c), g)
    # tol: as the logit's invariance above (one addition fewer on each side)
    assert float(a) == pytest.approx(float(b), abs=gamma(5, U64) * (16 + 2.6))


def test_transition_loss_uses_eq21_form():
    le, lb = t(0.2, -0.4), t(1.5)
    want = (math.log1p(math.exp(-0.2)) + math.log1p(math.exp(0.4))) / 2 + math.log1p(math.exp(1.5))
    # tol: positive terms: each side's softplus terms SOFTPLUS relative (torch's exp and log1p
    # against libm's), its mean and sum 3 roundings more
    assert float(transition_loss(le, lb)) == pytest.approx(want, rel=2 * gamma(SOFTPLUS + 3, U64))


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
