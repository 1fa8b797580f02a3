"""The hand-written DDPG update equals the autograd one (same losses, same Adam)."""

import dataclasses

import numpy as np
import pytest
import torch

from comfort_irl.agents.ddpg import DDPGConfig
from comfort_irl.agents.learner import START_STATES, Adam, Learner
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


def test_start_term_and_range_sigma_match_autograd():
    """The hand-written start term λ_0·mean‖μ(s₀)‖² and the per-sensor spatial σ give the
    autograd update's numbers (31 TORCS features, range finders perturbed with their own σ)."""
    cfg = DDPGConfig(hidden_sizes=(16, 8), smooth_temporal=0.3, smooth_spatial=0.7, smooth_sigma_range=0.5,
                     smooth_start=2.0)
    torch.manual_seed(0)
    manual = Learner(cfg, OBS_DIM, 1)
    auto = Learner(cfg, OBS_DIM, 1)
    starts = np.random.default_rng(0).standard_normal((3, OBS_DIM))
    manual.add_start_states(starts)
    auto.load_tensors({k: v.numpy().copy() for k, v in manual.tensors().items()}, "test")
    auto.manual = False
    assert int(auto.start_count) == 3 and torch.equal(auto.start_states[:3], torch.tensor(starts, dtype=torch.float32))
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


def test_start_term_pulls_the_first_action_to_the_initial_steering():
    """With only the start term (critic's output weights zeroed), μ(s₀) goes to 0, the car's
    steering before its first step; the ring keeps the last START_STATES reset observations."""
    cfg = DDPGConfig(hidden_sizes=(16,), smooth_start=1.0, actor_lr=1e-2, action_scale=1.0)
    torch.manual_seed(0)
    lrn = Learner(cfg, 5, 1)
    s0 = torch.full((1, 5), 0.7)
    with torch.no_grad():
        lrn.actor.net[-1].bias.fill_(0.5)  # a policy that steers at the start
    lrn.add_start_states(s0.numpy())
    first = lambda: float(lrn.actor.unit(s0).abs())
    with torch.no_grad():
        before = first()
    for _ in range(100):
        with torch.no_grad():
            lrn.critic.net[-1].weight.zero_()
        lrn.update(batch())
    with torch.no_grad():
        assert before > 0.3 and first() < 0.1 * before
    lrn.add_start_states(np.arange((START_STATES + 2) * 5, dtype=np.float32).reshape(-1, 5))
    assert int(lrn.start_count) == START_STATES + 3
    # one row was in, so new row k went to slot (1 + k) % START_STATES: slot 0 holds row 63, slot 2 the newest
    assert float(lrn.start_states[0, 0]) == (START_STATES - 1) * 5
    assert float(lrn.start_states[2, 0]) == (START_STATES + 1) * 5
