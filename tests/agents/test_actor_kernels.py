"""The actor's direct kernel calls: the same bits as its modules, forward and backward."""

import torch
from torch import nn

from comfort_irl.agents.networks import Actor, _direct_ops
from comfort_irl.sim.observation import mirror_map


def _module_pre(actor: Actor, x: torch.Tensor) -> torch.Tensor:
    out = actor.net(x)
    if actor.mirror is None:
        return out
    return 0.5 * (out + actor.mirror_act_sign * actor.net(actor.mirror_obs(x)))


def test_direct_calls_give_the_modules_bits_and_gradients():
    perm, sign = mirror_map()
    for activation in ("relu", "tanh"):
        for mirror in (None, (perm, sign, (-1.0,))):
            torch.manual_seed(0)
            actor = Actor(31, 1, (64, 64), activation, action_scale=0.05, mirror=mirror)
            assert len(_direct_ops(actor.net)) == 3
            x = torch.randn(9, 31)
            a = actor.pre(x)
            b = _module_pre(actor, x)
            assert torch.equal(a, b)
            ga = torch.autograd.grad(torch.tanh(a).sum(), list(actor.parameters()))
            gb = torch.autograd.grad(torch.tanh(b).sum(), list(actor.parameters()))
            assert all(torch.equal(u, v) for u, v in zip(ga, gb))
            with torch.no_grad():  # in-place weight changes (the learner's updates) are seen
                actor.net[0].weight.mul_(2.0)
            assert torch.equal(actor.pre(x), _module_pre(actor, x))


def test_other_activations_go_through_the_modules():
    torch.manual_seed(0)
    actor = Actor(5, 1, (8,), "elu")
    assert _direct_ops(actor.net) == ()
    x = torch.randn(3, 5)
    assert torch.equal(actor.pre(x), actor.net(x))
    assert _direct_ops(nn.Sequential(nn.Linear(2, 2), nn.ReLU(inplace=True), nn.Linear(2, 1))) == ()
