"""The hand-written DDPG update equals the autograd one (same losses, same Adam)."""

import dataclasses

import numpy as np
import pytest
import torch

from comfort_irl.agents.ddpg import DDPGConfig
from comfort_irl.agents.learner import Adam, Learner
from comfort_irl.sim.observation import OBS_DIM, SENSOR_INDEX


def batch(B=64, D=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    s = torch.randn(B, D, generator=g)
    a = torch.rand(B, 1, generator=g) * 2 - 1
    r = torch.randn(B, 1, generator=g)
    s2 = torch.randn(B, D, generator=g)
    d = (torch.rand(B, 1, generator=g) < 0.2).float()
    return s, a, r, s2, d


@pytest.mark.parametrize("activation,smooth", [("relu", 0.0), ("tanh", 0.0), ("relu", 0.7), ("tanh", 0.7)])
def test_manual_update_matches_autograd(activation, smooth):
    cfg = DDPGConfig(hidden_sizes=(16, 8), activation=activation, critic_weight_decay=0.01, tau=0.1, gamma=0.9,
                     smooth_temporal=smooth, smooth_spatial=smooth)
    torch.manual_seed(0)
    manual = Learner(cfg, 5, 1)
    auto = Learner(cfg, 5, 1)
    auto.load_tensors({k: v.numpy().copy() for k, v in manual.tensors().items()}, "test")
    auto.manual = False
    for k in range(5):
        b = batch(seed=k)
        torch.manual_seed(100 + k)  # the spatial-smoothness perturbation draws from torch's RNG
        manual.update(b)
        torch.manual_seed(100 + k)
        auto.update(b)
    for (k, v), w in zip(manual.tensors().items(), auto.tensors().values()):
        torch.testing.assert_close(v, w, rtol=1e-4, atol=1e-6, msg=k)
    assert not torch.equal(manual.actor.net[0].weight, Learner(cfg, 5, 1).actor.net[0].weight)


def test_adam_matches_torch_adam_both_paths():
    torch.manual_seed(0)
    p0 = torch.randn(4, 3)
    grads = [torch.randn(4, 3) for _ in range(6)]
    ref = p0.clone().requires_grad_(True)
    opt = torch.optim.Adam([ref], lr=1e-2, weight_decay=0.1)
    for g in grads:
        ref.grad = g.clone()
        opt.step()
    for fused in (True, False):
        p = p0.clone()
        mine = Adam([p], lr=1e-2, weight_decay=0.1)
        mine._fused = fused and mine._fused
        for g in grads:
            mine.step([g.clone()])
        torch.testing.assert_close(p, ref.detach(), rtol=1e-5, atol=1e-7)
        assert float(mine.steps[0]) == 6


def test_grad_clip_bounds_the_step():
    cfg = DDPGConfig(hidden_sizes=(8,), grad_clip=1e-3, critic_lr=1.0, actor_lr=1.0)
    torch.manual_seed(0)
    L = Learner(cfg, 5, 1)
    g = L._clip([torch.full((3,), 10.0), torch.full((4,), 10.0)])
    norm = torch.sqrt(sum((x**2).sum() for x in g))
    assert float(norm) == pytest.approx(1e-3, rel=1e-3)


def test_temporal_smoothness_pulls_consecutive_actions_together():
    """With only the CAPS temporal term (no critic signal: Q's input weights zeroed), the
    actor's updates shrink ‖μ(s) − μ(s′)‖ on the batch."""
    cfg = DDPGConfig(hidden_sizes=(16,), smooth_temporal=1.0, actor_lr=1e-2, action_scale=1.0)
    torch.manual_seed(0)
    lrn = Learner(cfg, 5, 1)
    with torch.no_grad():
        lrn.critic.net[-1].weight.zero_()
    s, a, r, s2, d = batch()
    gap = lambda: (lrn.actor.unit(s) - lrn.actor.unit(s2)).pow(2).mean().item()
    with torch.no_grad():
        before = gap()
    for _ in range(50):
        with torch.no_grad():
            lrn.critic.net[-1].weight.zero_()
        lrn.update((s, a, r, s2, d))
    with torch.no_grad():
        assert gap() < 0.2 * before


def test_range_sigma_matches_autograd():
    """With the per-sensor spatial σ (31 TORCS features, the range finders perturbed with their
    own σ) the hand-written update gives the autograd update's numbers."""
    cfg = DDPGConfig(hidden_sizes=(16, 8), smooth_temporal=0.3, smooth_spatial=0.7, smooth_sigma_range=0.5)
    torch.manual_seed(0)
    manual = Learner(cfg, OBS_DIM, 1)
    auto = Learner(cfg, OBS_DIM, 1)
    auto.load_tensors({k: v.numpy().copy() for k, v in manual.tensors().items()}, "test")
    auto.manual = False
    for k in range(4):
        b = batch(D=OBS_DIM, seed=k)
        torch.manual_seed(100 + k)
        manual.update(b)
        torch.manual_seed(100 + k)
        auto.update(b)
    for (k, v), w in zip(manual.tensors().items(), auto.tensors().values()):
        torch.testing.assert_close(v, w, rtol=1e-4, atol=1e-6, msg=k)


def test_range_sigma_is_per_sensor_and_needs_the_torcs_sensors():
    lrn = Learner(DDPGConfig(hidden_sizes=(4,), smooth_spatial=1.0, smooth_sigma=0.05, smooth_sigma_range=0.8), OBS_DIM, 1)
    sigma = lrn.spatial_sigma
    track = [SENSOR_INDEX[f"track{i}"] for i in range(1, 20)]
    assert torch.all(sigma[track] == 0.8)
    others = [i for i in range(OBS_DIM) if i not in track]
    assert len(others) == OBS_DIM - 19 and torch.all(sigma[others] == 0.05)
    assert Learner(DDPGConfig(hidden_sizes=(4,), smooth_sigma=0.05), OBS_DIM, 1).spatial_sigma == 0.05
    with pytest.raises(ValueError, match="smooth_sigma_range.*31"):
        Learner(DDPGConfig(hidden_sizes=(4,), smooth_sigma_range=0.8), 5, 1)

