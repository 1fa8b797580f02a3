"""RewardModel: eq. 24 on hand-built networks, gradients, terminal pricing, save/load."""

import json

import numpy as np
import pytest
import torch
from torch import nn

from comfort_irl.rollout import ObsNormalizer
from comfort_irl.io import ArtifactError
from comfort_irl.irl import RewardModel, TerminalPricing, mlp

D = 5


def linear_net(w, b):
    net = mlp(len(w), hidden=(), dropout_in=0.0)
    with torch.no_grad():
        net[0].weight.copy_(torch.tensor([w], dtype=torch.float32))
        net[0].bias.fill_(b)
    return net


def linear_model(terminal=None, gamma=0.9):
    """F = x·[1,0,..] , q̃ = x·wq + 1, Ṽ = x·wv − 2 on x = (s − 1)/2."""
    arch = {"in_dim": D, "hidden": [], "dropout_in": 0.0, "dropout_hidden": 0.0, "activation": "selu"}
    norm = ObsNormalizer(np.ones(D), np.full(D, 2.0), "fit")
    return RewardModel(
        linear_net([1, 0, 0, 0, 0], 0.0),
        linear_net([0.5, -1, 0, 2, 0], 1.0),
        linear_net([0, 0, 1, 0, -3], -2.0),
        gamma=gamma, normalizer=norm, architecture=arch, terminal=terminal,
    )


def random_model(seed=0, terminal=None):
    torch.manual_seed(seed)
    arch = {"in_dim": D, "hidden": [6, 3], "dropout_in": 0.2, "dropout_hidden": 0.5, "activation": "selu"}
    nets = [mlp(D, hidden=(6, 3)) for _ in range(3)]
    rng = np.random.default_rng(seed)
    norm = ObsNormalizer.fit(rng.normal(3, 2, (100, D)))
    return RewardModel(*nets, gamma=0.99, normalizer=norm, architecture=arch, terminal=terminal, meta={"note": "test"})


def test_outputs_on_hand_built_linear_networks():
    m = linear_model()
    s = np.array([[3.0, 1.0, 5.0, -1.0, 1.0]])  # x = [1, 0, 2, -1, 0]
    s1 = np.array([[1.0, 1.0, 1.0, 1.0, 3.0]])  # x′ = [0, 0, 0, 0, 1]
    assert m.density_ratio(s)[0] == pytest.approx(1.0)
    assert m.state_cost(s)[0] == pytest.approx(0.5 - 2 + 1)  # −0.5
    assert m.state_value(s)[0] == pytest.approx(2 - 2)  # 0
    assert m.state_value(s1)[0] == pytest.approx(-3 - 2)  # −5
    # eq. 24: −(q̃ + γṼ′ − Ṽ) = −(−0.5 + 0.9·(−5) − 0) = 5.0
    assert m.shaped_reward(s, s1)[0] == pytest.approx(5.0)
    assert m.shaped_reward(s, s1).dtype == np.float32


def test_shaped_reward_is_the_eq24_function(monkeypatch):
    # one implementation of eq. 24: the model's method evaluates losses.shaped_reward
    import comfort_irl.irl.reward_model as rm

    monkeypatch.setattr(rm, "shaped_reward", lambda q, V, V1, g: q * 0 + 42.0)
    assert linear_model().shaped_reward(np.ones((2, D)), np.ones((2, D))).tolist() == [42.0, 42.0]


def test_batched_shapes_and_errors():
    m = random_model()
    s = np.random.default_rng(0).normal(3, 2, (4, 3, D))
    assert m.state_cost(s).shape == (4, 3)
    assert m.shaped_reward(s, s).shape == (4, 3)
    assert m.state_cost(s[0, 0]).shape == ()
    assert np.allclose(m.state_cost(s).reshape(-1), m.state_cost(s.reshape(-1, D)))
    with pytest.raises(ValueError, match=r"expected \(\.\.\., 5\) raw states"):
        m.state_cost(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="differ"):
        m.shaped_reward(s[0], s[1, :2])


def test_inference_has_no_dropout():
    m = random_model()
    s = np.random.default_rng(1).normal(3, 2, (32, D))
    assert np.array_equal(m.shaped_reward(s, s[::-1]), m.shaped_reward(s, s[::-1]))


def test_state_cost_gradient_is_wrt_raw_state():
    m = linear_model()
    s = np.random.default_rng(0).normal(0, 3, (6, D))
    g = m.state_cost_gradient(s)
    # q̃ = wq·(s − 1)/2 + 1 → ∂q̃/∂s = wq / 2
    assert g.shape == (6, D)
    assert np.allclose(g, np.array([0.5, -1, 0, 2, 0]) / 2)
    # nonlinear net: central finite differences on the raw state
    mr = random_model()
    s = np.random.default_rng(2).normal(3, 2, (3, D))
    g = mr.state_cost_gradient(s)
    h = 1e-2
    for k in range(D):
        e = np.zeros(D)
        e[k] = h
        fd = (mr.state_cost(s + e).astype(np.float64) - mr.state_cost(s - e)) / (2 * h)
        # tol: an estimate, not a bound: central differences of float32 q (|q| ~ 1) over 2h err by
        # the rounding, ~U32 |q|/h = 7e-6 (what is seen), plus the truncation h²/6 times q's third
        # derivative (the smooth SELU net's, not bounded here); 2e-3 leaves room for curvier weights
        assert np.allclose(g[:, k], fd, atol=2e-3)


def test_terminal_pricing_modes_hand_computed():
    s = np.array([[3.0, 1.0, 5.0, -1.0, 1.0]] * 4)
    s1 = np.array([[1.0, 1.0, 1.0, 1.0, 3.0]] * 4)  # shaped reward 5.0 each (see above)
    term = np.array([False, True, True, False])
    succ = np.array([False, False, True, False])
    tail = 0.9 / 0.1  # γ/(1−γ) = 9
    none = linear_model(TerminalPricing("none", -1.0, 2.0))
    assert np.allclose(none.transition_reward(s, s1, term, succ), 5.0)
    ab = linear_model(TerminalPricing("absorbing", -1.0, 2.0))
    assert np.allclose(ab.transition_reward(s, s1, term, succ), [5.0, 5.0 - tail, 5.0 + 2 * tail, 5.0])
    # without a success flag every termination is a failure
    assert np.allclose(ab.transition_reward(s, s1, term), [5.0, 5.0 - tail, 5.0 - tail, 5.0])
    off = linear_model(TerminalPricing("offset", -1.0, 2.0))
    assert np.allclose(off.transition_reward(s, s1, term, succ), [6.0, 6.0, 6.0 + 3 * tail, 6.0])
    no_succ = linear_model(TerminalPricing("absorbing", -1.0, None))
    assert np.allclose(no_succ.transition_reward(s, s1, term, succ), [5.0, 5.0 - tail, 5.0, 5.0])
    out = ab.transition_reward(s, s1, term, succ)
    assert out.dtype == np.float32 and out.shape == (4,)
    with pytest.raises(ValueError, match="terminated has 3 entries for 4"):
        ab.transition_reward(s, s1, term[:3])


def test_one_terminal_pricing_default():
    from comfort_irl.irl import IRLConfig
    from comfort_irl.irl.reward_model import DEFAULT_TERMINAL_PRICING

    # the pipeline's measured choice; TerminalPricing, RewardModel and IRLConfig all read it
    assert DEFAULT_TERMINAL_PRICING == "offset"
    assert TerminalPricing().mode == IRLConfig().terminal_pricing == linear_model().terminal.mode == "offset"
    # a model built without a pricing adds nothing to eq. 24, terminal or not
    s = np.array([[3.0, 1.0, 5.0, -1.0, 1.0]] * 3)
    s1 = np.array([[1.0, 1.0, 1.0, 1.0, 3.0]] * 3)
    got = linear_model().transition_reward(s, s1, [False, True, True], [False, False, True])
    assert got.tolist() == pytest.approx([5.0, 5.0, 5.0])


def test_absorbing_pricing_makes_leaving_the_track_dear():
    """Per-step rewards of −1 (baseline-like driving), the worst baseline step −1.5: with eq. 24
    as printed, crashing now (return −1) beats driving on for 50 more steps; with the absorbing
    failure state it no longer does, and the order of two drive-on policies is unchanged."""
    g = 0.99

    def returns(step_r, fail_tail, n_drive):
        crash = step_r + fail_tail
        drive = sum(g**t * step_r for t in range(n_drive))
        return crash, drive

    crash, drive = returns(-1.0, 0.0, 50)
    assert crash > drive
    tail = g / (1 - g) * -1.5
    crash, drive = returns(-1.0, tail, 50)
    assert crash < drive
    m = linear_model(TerminalPricing("absorbing", -1.5, None), gamma=g)
    assert m.terminal_tails()[0] == pytest.approx(tail)


def test_absorbing_needs_gamma_below_one():
    with pytest.raises(ValueError, match="gamma < 1"):
        linear_model(TerminalPricing("absorbing", -1.0), gamma=1.0)
    with pytest.raises(ValueError, match=r"mode: 'sometimes' is not one of \['absorbing', 'offset', 'none'\]"):
        TerminalPricing("sometimes")


def test_save_load_round_trip(tmp_path):
    m = random_model(terminal=TerminalPricing("absorbing", -0.7, 0.2, "test"))
    m.save(tmp_path / "rm")
    assert (tmp_path / "rm.safetensors").exists()
    meta = json.loads((tmp_path / "rm.json").read_text())
    assert meta["gamma"] == 0.99 and meta["architecture"]["hidden"] == [6, 3] and meta["note"] == "test"
    m2 = RewardModel.load(tmp_path / "rm", expected_obs_dim=D, expected_normalizer=m.normalizer)
    s = np.random.default_rng(3).normal(3, 2, (50, D))
    s1 = s + 0.1
    term = np.arange(50) % 7 == 0
    for fn in ("density_ratio", "state_cost", "state_value"):
        assert np.array_equal(getattr(m, fn)(s), getattr(m2, fn)(s))
    assert np.array_equal(m.transition_reward(s, s1, term), m2.transition_reward(s, s1, term))
    assert np.array_equal(m.state_cost_gradient(s), m2.state_cost_gradient(s))
    assert m2.terminal == m.terminal and m2.gamma == m.gamma and m2.meta["note"] == "test"


def test_load_mismatch_says_what_differs(tmp_path):
    m = random_model()
    m.save(tmp_path / "rm")
    with pytest.raises(ArtifactError, match=r"rm\.json.*model takes 5, data/env has 31"):
        RewardModel.load(tmp_path / "rm", expected_obs_dim=31)
    other = ObsNormalizer(m.normalizer.offset + np.array([0, 0, 1.0, 0, 0]), m.normalizer.scale, "fit")
    with pytest.raises(ArtifactError, match=r"normaliser .*feature 2: offset"):
        RewardModel.load(tmp_path / "rm", expected_normalizer=other)
    with pytest.raises(ArtifactError, match=r"kind 'fit' vs 'identity'"):
        RewardModel.load(tmp_path / "rm", expected_normalizer=ObsNormalizer.identity(D))
    with pytest.raises(ArtifactError, match="dimension 5 vs 31"):
        RewardModel.load(tmp_path / "rm", expected_normalizer=ObsNormalizer.torcs())


def test_load_rejects_wrong_files(tmp_path):
    m = random_model()
    m.save(tmp_path / "rm")
    meta = json.loads((tmp_path / "rm.json").read_text())
    meta["architecture"]["hidden"] = [7, 3]
    (tmp_path / "bad.json").write_text(json.dumps(meta))
    (tmp_path / "bad.safetensors").write_bytes((tmp_path / "rm.safetensors").read_bytes())
    with pytest.raises(ArtifactError, match=r"bad\.safetensors: density_ratio_net\.1\.\w+ has shape \(6,.*architecture wants \(7,"):
        RewardModel.load(tmp_path / "bad")
    (tmp_path / "other.json").write_text(json.dumps({"format": "ddpg"}))
    (tmp_path / "other.safetensors").write_bytes((tmp_path / "rm.safetensors").read_bytes())
    with pytest.raises(ArtifactError, match="not a reward model"):
        RewardModel.load(tmp_path / "other")
    with pytest.raises(ArtifactError, match="file not found"):
        RewardModel.load(tmp_path / "missing")


def test_direct_kernel_calls_give_the_modules_bits(monkeypatch):
    # RewardModel._run calls the networks' linear and SELU kernels directly (no module calls):
    # the same bits as the eval-mode modules, on the paper's layout and on a linear net; a
    # network in training mode, or another layout, goes through the module
    import comfort_irl.irl.reward_model as rm

    m = random_model(3)
    s = np.random.default_rng(2).normal(3, 2, (7, D)).astype(np.float32)
    x = torch.from_numpy(m.normalizer(s))
    with torch.inference_mode():
        for net in (m.density_ratio_net, m.state_cost_net, m.state_value_net):
            assert torch.equal(m._run(net, x), net(x))
        lin = linear_model()
        assert torch.equal(lin._run(lin.state_cost_net, x[:, :D]), lin.state_cost_net(x[:, :D]))
    direct = m.transition_reward(s, s[::-1], np.array([0, 0, 1, 0, 0, 0, 1], bool))
    monkeypatch.setattr(rm, "_eval_ops", lambda net: None)  # every network through its module
    via_modules = rm.RewardModel(m.density_ratio_net, m.state_cost_net, m.state_value_net, gamma=m.gamma,
                                 normalizer=m.normalizer, architecture=m.architecture, terminal=m.terminal)
    assert np.array_equal(direct, via_modules.transition_reward(s, s[::-1], np.array([0, 0, 1, 0, 0, 0, 1], bool)))
    monkeypatch.undo()
    assert rm._eval_ops(nn.Sequential(nn.Linear(D, 1), nn.Tanh())) is None
    net = m.state_cost_net
    net.train()
    try:
        torch.manual_seed(0)
        a = m._run(net, x)
        torch.manual_seed(0)
        assert torch.equal(a, net(x)) and not torch.equal(a, net.eval()(x))
    finally:
        net.eval()
