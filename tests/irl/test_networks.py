"""The paper's MLP: 31→24→12→6→1, SELU, dropout 0.2 on the input and 0.5 on hidden layers."""

import pytest
import torch
from torch import nn

from comfort_irl.irl.networks import (
    NETWORK_NAMES,
    FastDropout,
    architecture,
    build_networks,
    density_ratio_net,
    mlp,
    state_cost_net,
    state_value_net,
)


def test_paper_architecture():
    net = mlp(31)
    lin = [m for m in net if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in lin] == [(31, 24), (24, 12), (12, 6), (6, 1)]
    assert sum(isinstance(m, nn.SELU) for m in net) == 3
    drops = [m.p for m in net if isinstance(m, FastDropout)]
    assert drops == [0.2, 0.5, 0.5, 0.5]
    assert isinstance(net[0], FastDropout)  # dropout on the input layer


def test_any_input_dimension_and_shapes():
    torch.manual_seed(0)
    for d in (1, 5, 31):
        for make in (density_ratio_net, state_cost_net, state_value_net):
            assert make(d)(torch.randn(7, d)).shape == (7, 1)


def test_build_networks_from_the_architecture_record():
    arch = architecture(31)
    assert arch == {"in_dim": 31, "hidden": [24, 12, 6], "dropout_in": 0.2, "dropout_hidden": 0.5, "activation": "selu"}
    nets = build_networks(arch)
    assert tuple(nets) == NETWORK_NAMES == ("density_ratio_net", "state_cost_net", "state_value_net")
    for net in nets.values():
        lin = [m for m in net if isinstance(m, nn.Linear)]
        assert [(m.in_features, m.out_features) for m in lin] == [(31, 24), (24, 12), (12, 6), (6, 1)]
        assert [m.p for m in net if isinstance(m, FastDropout)] == [0.2, 0.5, 0.5, 0.5]
    small = build_networks(architecture(3, hidden=(), dropout_in=0.0))["state_value_net"]
    assert len(small) == 1 and (small[0].in_features, small[0].out_features) == (3, 1)
    with pytest.raises(ValueError, match="activation 'relu'"):
        build_networks(dict(arch, activation="relu"))


def test_eval_mode_is_deterministic_train_mode_is_not():
    torch.manual_seed(0)
    net = mlp(31)
    x = torch.randn(64, 31)
    net.eval()
    assert torch.equal(net(x), net(x))
    net.train()
    assert not torch.equal(net(x), net(x))


def test_linear_and_dropout_free_options():
    net = mlp(4, hidden=(), dropout_in=0.0)
    assert len(net) == 1 and isinstance(net[0], nn.Linear)
    assert not any(isinstance(m, FastDropout) for m in mlp(4, dropout_in=0.0, dropout_hidden=0.0))


def test_lecun_normal_init():
    torch.manual_seed(0)
    w = mlp(400, hidden=(300,))[1].weight.detach()
    # tol: statistics: the std of N = 120000 normal draws has a relative standard error 1/sqrt(2N)
    # = 0.2 %: 5 of it
    assert float(w.std()) == pytest.approx(1 / 20, rel=5 / (2 * w.numel()) ** 0.5)


@pytest.mark.parametrize("kwargs", [{"in_dim": 0}, {"in_dim": 3, "hidden": (0,)}, {"in_dim": 3, "dropout_in": 1.0}])
def test_bad_arguments(kwargs):
    with pytest.raises(ValueError):
        mlp(**kwargs)


@pytest.mark.parametrize("p", [0.2, 0.5])
def test_fast_dropout_rate_scale_and_gradient(p):
    torch.manual_seed(0)
    d = FastDropout(p)
    x = torch.ones(400_000, requires_grad=True)
    y = d(x)
    kept = y > 0
    # tol: statistics: the drop fraction of N = 400000 draws has the binomial sd sqrt(p(1-p)/N)
    # (6e-4 to 8e-4 here): 5 of it
    assert float(1 - kept.float().mean()) == pytest.approx(p, abs=5 * (p * (1 - p) / x.numel()) ** 0.5)
    assert torch.allclose(y[kept], torch.tensor(1 / (1 - p)))
    y.sum().backward()
    assert torch.equal(x.grad, y.detach())  # d(x·m/(1−p))/dx = m/(1−p)
    d.eval()
    assert d(x) is x
    torch.manual_seed(5)
    a = FastDropout(p).train()(torch.ones(100))
    torch.manual_seed(5)
    assert torch.equal(a, FastDropout(p).train()(torch.ones(100)))
