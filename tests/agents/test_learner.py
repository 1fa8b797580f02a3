"""The compiled DDPG update equals the autograd reference (same losses, same Adam)."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from comfort_irl.agents import _numba_update
from comfort_irl.agents.ddpg import DDPGConfig
from comfort_irl.agents.learner import Adam, Learner
from comfort_irl.sim.observation import OBS_DIM, SENSOR_INDEX

sys.path.insert(0, str(Path(__file__).parents[1]))
from float_bounds import actor_pre_error, gamma, tanh_diff_bound  # noqa: E402

needs_compiled = pytest.mark.compiled


@pytest.fixture(autouse=True)
def _compiled_update_present(request):
    """Tests marked ``compiled`` skip where torch links no usable BLAS ``sgemm_``, but fail there
    when COMFORT_IRL_REQUIRE_COMPILED=1 (CI sets it: the compiled update must be tested there)."""
    if request.node.get_closest_marker("compiled") is None or _numba_update.available():
        return
    flag = os.environ.get("COMFORT_IRL_REQUIRE_COMPILED", "")
    why = "torch links no usable BLAS sgemm_, so the compiled DDPG update (agents._numba_update) is unavailable"
    if flag == "1":
        pytest.fail(f"{why}, and COMFORT_IRL_REQUIRE_COMPILED=1 requires it")
    if flag not in ("", "0"):
        pytest.fail(f"COMFORT_IRL_REQUIRE_COMPILED={flag!r}: expected 1 (require the compiled update) or 0/unset")
    pytest.skip(f"{why} (COMFORT_IRL_REQUIRE_COMPILED=1 makes this a failure)")

SHAPED = dict(smooth_temporal=300.0, smooth_spatial=1000.0, smooth_sigma_range=1.0, mirror_actor=True)


def batch(B=64, D=5, seed=0, A=1):
    g = torch.Generator().manual_seed(seed)
    s = torch.randn(B, D, generator=g)
    a = torch.rand(B, A, generator=g) * 2 - 1
    r = torch.randn(B, 1, generator=g)
    s2 = torch.randn(B, D, generator=g)
    d = (torch.rand(B, 1, generator=g) < 0.2).float()
    return s, a, r, s2, d


def _pair(cfg, D, A=1):
    """A compiled learner and an autograd one with the same weights."""
    torch.manual_seed(0)
    comp = Learner(cfg, D, A)
    comp.compiled = True  # whatever COMFORT_IRL_COMPILED_UPDATE says: these tests are about this path
    ref = Learner(cfg, D, A)
    ref.load_tensors({k: v.numpy().copy() for k, v in comp.tensors().items()}, "test")
    ref.compiled = False
    return comp, ref


# tol: float32, an estimate, not a bound (none is derived for several Adam steps): the compiled
# update and autograd sum the batch (64-256 rows) and the layers (fan-in <= 64) in other orders,
# a gradient element within gamma(B + fan_in) ~ 2e-5 of its terms' magnitude; Adam's step
# lr m^/sqrt(v^) is scale-free, so that relative error reaches a weight as ~ lr 2e-5 = 2e-8 a step
# (lr 1e-3), more where a gradient nearly cancels and through the later gradients: atol 1e-6 is
# ~10 x that over 5 steps; rtol 1e-4 for the Adam moments, which scale with the gradients.
# Seen: <= 4 % of it (3.3e-7 on the shaped stage's actor weights), AVX2 and AVX-512 alike.
_UPDATE_RTOL, _UPDATE_ATOL = 1e-4, 1e-6


def _tensors_close(x: Learner, y: Learner) -> None:
    for (k, v), w in zip(x.tensors().items(), y.tensors().values()):
        torch.testing.assert_close(v, w, rtol=_UPDATE_RTOL, atol=_UPDATE_ATOL, msg=k)  # tol: _UPDATE_ATOL


def _updates_match_autograd(cfg, D=OBS_DIM, A=1, steps=4, B=64):
    """``steps`` updates of the compiled path and of the autograd path from the same weights
    (the spatial term's draws seeded alike; the batches not modified): the same numbers.
    Returns the compiled learner."""
    comp, ref = _pair(cfg, D, A)
    for k in range(steps):
        b = batch(B=B, D=D, seed=k, A=A)
        kept = [t.clone() for t in b]
        torch.manual_seed(100 + k)  # the spatial-smoothness perturbation draws from torch's RNG
        comp.update(b)
        torch.manual_seed(100 + k)
        ref.update(b)
        assert all(torch.equal(t, u) for t, u in zip(b, kept))
    _tensors_close(comp, ref)
    assert float(comp.actor_opt.steps[0]) == float(comp.critic_opt.steps[0]) == steps
    assert not torch.equal(comp.flat[0], comp.flat[1])  # the targets trail the online networks
    return comp


@needs_compiled
@pytest.mark.parametrize("activation,smooth", [("relu", 0.0), ("tanh", 0.0), ("relu", 0.7), ("tanh", 0.7)])
def test_compiled_update_matches_autograd(activation, smooth):
    cfg = DDPGConfig(hidden_sizes=(16, 8), activation=activation, critic_weight_decay=0.01, tau=0.1, gamma=0.9,
                     smooth_temporal=smooth, smooth_spatial=smooth)
    comp = _updates_match_autograd(cfg, D=5, steps=5)
    assert not torch.equal(comp.actor.net[0].weight, Learner(cfg, 5, 1).actor.net[0].weight)


@needs_compiled
@pytest.mark.parametrize("hidden,act_dim,activation,clip,wd", [((12,), 1, "relu", 0.0, 0.0), ((16, 8, 8), 2, "relu", 0.05, 0.0),
                                                               ((16, 8), 2, "tanh", 0.0, 0.01), ((16, 8), 1, "tanh", 0.05, 0.0),
                                                               ((16, 8), 1, "relu", 0.05, 0.01)])
def test_compiled_update_matches_autograd_other_shapes(hidden, act_dim, activation, clip, wd):
    """1 and 3 hidden layers, a 2-D action (the slot is wider than one column), gradient clipping."""
    cfg = DDPGConfig(hidden_sizes=hidden, activation=activation, critic_weight_decay=wd, tau=0.1, gamma=0.9,
                     grad_clip=clip, actor_lr=1e-3)
    _updates_match_autograd(cfg, D=5, A=act_dim, steps=5)


@needs_compiled
@pytest.mark.parametrize("terms", [dict(smooth_temporal=0.3), dict(smooth_spatial=0.7, smooth_sigma_range=0.5),
                                   dict(smooth_temporal=0.3, smooth_spatial=0.7), dict(mirror_actor=True),
                                   dict(mirror_actor=True, smooth_spatial=0.7, smooth_sigma_range=0.5),
                                   dict(mirror_actor=True, smooth_temporal=0.3, smooth_spatial=0.7, smooth_sigma_range=0.5,
                                        activation="tanh", grad_clip=0.05, critic_weight_decay=0.01),
                                   dict(mirror_actor=True, smooth_temporal=0.3, hidden_sizes=(12,)),
                                   dict(mirror_actor=True, smooth_spatial=0.7, hidden_sizes=(16, 8, 8), activation="tanh")])
def test_compiled_caps_and_mirror_match_autograd(terms):
    """Each CAPS term alone and together, the per-sensor spatial σ on the 31 TORCS features, the
    mirror actor alone and with them, with 1 to 3 hidden layers."""
    _updates_match_autograd(DDPGConfig(**{"hidden_sizes": (16, 8), "tau": 0.1, **terms}))


@needs_compiled
def test_shaped_stage_update_matches_autograd():
    """The shaped stage's own settings (64x64, batch 256, λ 300/1000, σ_range 1.0, mirror)."""
    _updates_match_autograd(DDPGConfig(**SHAPED), B=256, steps=3)


def test_reference_without_compiled_update(monkeypatch):
    """COMFORT_IRL_COMPILED_UPDATE=0 and ELU/SELU networks take the autograd reference."""
    assert not Learner(DDPGConfig(hidden_sizes=(4,), activation="elu"), 5, 1).compiled
    monkeypatch.setenv("COMFORT_IRL_COMPILED_UPDATE", "0")
    lrn = Learner(DDPGConfig(hidden_sizes=(4,)), 5, 1)
    assert not lrn.compiled
    before = lrn.flat.clone()
    lrn.update(batch())
    assert not torch.equal(before, lrn.flat)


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
        # bit for bit: torch.optim.Adam (its _foreach ops on CPU), torch._fused_adam_ and our
        # _foreach fallback do the same float32 operations in the same order (lerp, mul and
        # addcmul, sqrt, div, add eps, addcdiv); so on ATen's default, AVX2 and AVX-512 kernels
        assert torch.equal(p, ref.detach()), (fused, float((p - ref.detach()).abs().max()))
        assert float(mine.steps[0]) == 6


def test_adam_over_a_flat_tensor_keeps_flat_state():
    """Adam on consecutive views of one tensor: the same steps as on separate tensors, its state
    in one flat tensor each (what the compiled update steps)."""
    torch.manual_seed(0)
    flat_a = torch.randn(20)
    flat_b = flat_a.clone()
    pa = [flat_a[:12].view(4, 3), flat_a[12:]]
    pb = [flat_b[:12].view(4, 3), flat_b[12:]]
    A = Adam(pa, lr=1e-2, weight_decay=0.1, flat=flat_a)
    Bo = Adam(pb, lr=1e-2, weight_decay=0.1)
    for _ in range(4):
        g = torch.randn(20)
        A.step([g[:12].view(4, 3), g[12:]])
        Bo.step([g[:12].view(4, 3), g[12:]])
    # the same elementwise steps on the same numbers, through views or not: the same bits
    assert torch.equal(flat_a, flat_b)
    assert torch.equal(A.flat_exp_avg[:12].view(4, 3), A.exp_avg[0]) and torch.equal(A.flat_exp_avg_sq[12:], A.exp_avg_sq[1])
    assert torch.equal(A.flat_exp_avg_sq[12:], Bo.exp_avg_sq[1])
    assert float(A.steps[0]) == 4
    with pytest.raises(ValueError, match="consecutive views"):
        Adam([flat_a[12:], flat_a[:12]], lr=1e-2, flat=flat_a)


def test_grad_clip_bounds_the_step():
    cfg = DDPGConfig(hidden_sizes=(8,), grad_clip=1e-3, critic_lr=1.0, actor_lr=1.0)
    torch.manual_seed(0)
    L = Learner(cfg, 5, 1)
    g = L._clip([torch.full((3,), 10.0), torch.full((4,), 10.0)])
    norm = torch.sqrt(sum((x**2).sum() for x in g))
    # tol: the clip scales to grad_clip·n/(n + 1e-6), n = sqrt(700): 1e-6/n below 1e-3; then float32
    # roundings: the two norms (squares, <= 3 sums, sqrt; of the 2, again), the factor's add and
    # division, the product, the test's squares, sums and sqrt: fewer than 20
    assert float(norm) == pytest.approx(1e-3, rel=1e-6 / np.sqrt(700) + gamma(20))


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


def _buffer(n=300, D=5, A=1, seed=0):
    from comfort_irl.agents.replay import ReplayBuffer

    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(n + 200, D, A)
    buf.add(rng.standard_normal((n, D)), rng.uniform(-1, 1, (n, A)), rng.standard_normal(n),
            rng.standard_normal((n, D)), (rng.random(n) < 0.2).astype(np.float32))
    return buf, rng


@pytest.mark.parametrize("compiled", [pytest.param(True, marks=needs_compiled), False])
@pytest.mark.parametrize("terms", [{}, dict(SHAPED, hidden_sizes=(16, 8))])
def test_update_sampled_equals_update_on_sample_and_act_equals_actor(compiled, terms):
    """update_sampled(count) draws the same batches (and spatial-term noise) as count calls of
    update(buffer.sample(...)), and gives the same weights bit for bit."""
    cfg = DDPGConfig(**{"hidden_sizes": (16, 8), "tau": 0.1, **terms})
    D = OBS_DIM if terms else 5
    buf, rng = _buffer(D=D)
    torch.manual_seed(0)
    one, two = Learner(cfg, D, 1), Learner(cfg, D, 1)
    one.compiled = two.compiled = compiled
    two.load_tensors({k: v.numpy().copy() for k, v in one.tensors().items()}, "test")
    g1, g2 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    for k in range(4):
        torch.manual_seed(10 + k)
        one.update_sampled(buf, g1, 64)
        torch.manual_seed(10 + k)
        two.update(buf.sample(64, g2))
    for (k, v), w in zip(one.tensors().items(), two.tensors().values()):
        assert torch.equal(v, w), k
    assert torch.equal(g1.get_state(), g2.get_state())
    torch.manual_seed(20)
    one.update_sampled(buf, g1, 64, count=3)  # three batches from one draw
    torch.manual_seed(20)
    for _ in range(3):
        two.update_sampled(buf, g2, 64)
    for (k, v), w in zip(one.tensors().items(), two.tensors().values()):
        assert torch.equal(v, w), k
    assert torch.equal(g1.get_state(), g2.get_state())
    one.update_sampled(buf, g1, 64, count=0)
    assert torch.equal(g1.get_state(), g2.get_state())
    obs = rng.standard_normal((7, D)).astype(np.float32)
    with torch.no_grad():
        pre = one.actor.pre(torch.from_numpy(obs)).numpy().astype(np.float64)
        ref = one.actor.unit(torch.from_numpy(obs)).numpy().astype(np.float64)
    # tol: tests/float_bounds.py: NumPy's and torch's float32 forwards (other BLAS, other
    # summation order) each within e_p of the exact pre-activation p, so their tanh differ by
    # <= 2 e_p sech²(near p) + 4 ulps of each tanh
    bound = tanh_diff_bound(pre, pre, 2 * actor_pre_error(one.actor, obs))
    err = np.abs(one.act(obs) - ref)
    assert np.all(err <= bound), (err.max(), bound[err > bound])
    assert one.act(obs).dtype == np.float64


def test_parameters_live_in_one_flat_tensor_and_soft_update_is_lerp():
    cfg = DDPGConfig(hidden_sizes=(8,), tau=0.25)
    torch.manual_seed(0)
    lrn = Learner(cfg, 5, 1)
    assert torch.equal(lrn.flat[0], lrn.flat[1])  # targets start as copies
    with torch.no_grad():
        lrn.actor.net[0].weight.add_(1.0)  # a module parameter is a view of flat
    assert torch.equal(lrn.flat[0, :40], lrn.actor.net[0].weight.reshape(-1))
    before = lrn.actor_target.net[0].weight.clone()
    lrn.soft_update()
    torch.testing.assert_close(lrn.actor_target.net[0].weight, before + 0.25)


@pytest.mark.parametrize("compiled", [pytest.param(True, marks=needs_compiled), False])
def test_update_leaves_denormals_on(compiled):
    """Updates flush denormals to zero internally and switch the flag off again."""
    cfg = DDPGConfig(hidden_sizes=(8,))
    torch.manual_seed(0)
    lrn = Learner(cfg, 5, 1)
    lrn.compiled = compiled
    lrn.update(batch())
    assert float(torch.tensor([1e-39]) * 1.0) > 0.0


@needs_compiled
def test_compiled_update_matches_autograd_with_unfused_adam():
    """The reference with Adam's ``_foreach`` fallback (torch builds without ``_fused_adam_``)."""
    cfg = DDPGConfig(hidden_sizes=(16, 8), critic_weight_decay=0.01, tau=0.1, gamma=0.9)
    comp, ref = _pair(cfg, 5)
    ref.actor_opt._fused = ref.critic_opt._fused = False
    for k in range(3):
        comp.update(batch(seed=k))
        ref.update(batch(seed=k))
    _tensors_close(comp, ref)


def _mirror_of(x: torch.Tensor) -> torch.Tensor:
    from comfort_irl.sim.observation import mirror_map

    perm, sign = mirror_map()
    return x[:, list(perm)] * torch.tensor(sign)


@pytest.mark.parametrize("compiled", [pytest.param(True, marks=needs_compiled), False])
def test_mirror_actor_stays_equivariant_after_updates(compiled):
    """With ``mirror_actor`` and the CAPS terms, after updates (of either path) μ(M s) = −μ(s)
    for the actor and its target, and the NumPy acting path is the same function."""
    cfg = DDPGConfig(hidden_sizes=(16, 8), smooth_temporal=0.3, smooth_spatial=0.7, smooth_sigma_range=0.5,
                     mirror_actor=True, tau=0.1)
    torch.manual_seed(0)
    lrn = Learner(cfg, OBS_DIM, 1)
    lrn.compiled = compiled
    before = lrn.flat.clone()
    for k in range(4):
        lrn.update(batch(D=OBS_DIM, seed=k))
    assert not torch.equal(before, lrn.flat)
    s = batch(D=OBS_DIM, seed=9)[0]
    x = s.numpy()

    def within(a: torch.Tensor, b: torch.Tensor, actor) -> None:
        # tol: tests/float_bounds.py: μ(Ms) and −μ(s) (and the NumPy and torch forwards) are tanh
        # of pre-activations each within e_p of ∓p (two float32 forwards of fan-in 31, 16, 8 whose
        # f(s), f(Ms) may round differently from one call to the next: BLAS blocking, SIMD width,
        # alignment), so they differ by <= 2 e_p sech²(near p) + 4 ulps of each tanh
        with torch.no_grad():
            pre = actor.pre(s).numpy().astype(np.float64)
        bound = tanh_diff_bound(pre, pre, 2 * actor_pre_error(actor, x))
        err = np.abs(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))
        assert np.all(err <= bound), (err.max(), bound[err > bound])

    with torch.no_grad():
        u, u_m = lrn.actor.unit(s), lrn.actor.unit(_mirror_of(s))
        within(-u_m, u, lrn.actor)
        assert u.abs().max() > 1e-4  # not trivially zero
        # the target actor is mirrored too (it gives the TD target its μ'(s'))
        within(-lrn.actor_target.unit(_mirror_of(s)), lrn.actor_target.unit(s), lrn.actor_target)
    within(lrn.act(x), u, lrn.actor)


def test_mirror_actor_steers_exactly_zero_on_a_symmetric_state():
    """A state that is its own mirror (centred, aligned, symmetric range finders, equal left
    and right wheels) gets steering 0, whatever the weights: the Z course's start state."""
    torch.manual_seed(3)
    lrn = Learner(DDPGConfig(hidden_sizes=(16, 16), mirror_actor=True), OBS_DIM, 1)
    plain = Learner(DDPGConfig(hidden_sizes=(16, 16)), OBS_DIM, 1)
    with torch.no_grad():
        for p in (*lrn.actor.parameters(), *plain.actor.parameters()):
            p.normal_(0.0, 0.5)
    s = torch.randn(8, OBS_DIM)
    s = 0.5 * (s + _mirror_of(s))  # symmetric states
    torch.testing.assert_close(_mirror_of(s), s)
    with torch.no_grad():
        assert lrn.actor.unit(s).abs().max() < 1e-6
        assert plain.actor.unit(s).abs().max() > 1e-2  # an unconstrained actor does steer there
    assert np.abs(lrn.act(s.numpy())).max() < 1e-6


def test_mirror_actor_needs_the_torcs_sensors_and_one_action():
    with pytest.raises(ValueError, match="mirror_actor.*31"):
        Learner(DDPGConfig(hidden_sizes=(4,), mirror_actor=True), 5, 1)
    with pytest.raises(ValueError, match="mirror_actor.*2 action"):
        Learner(DDPGConfig(hidden_sizes=(4,), mirror_actor=True), OBS_DIM, 2)


_SEEDED_RUN = textwrap.dedent("""
    import hashlib, sys, numpy as np, torch
    from comfort_irl.agents.ddpg import DDPGConfig
    from comfort_irl.agents.learner import Learner
    from comfort_irl.agents.replay import ReplayBuffer
    torch.set_num_threads(1)
    n, D = 2000, 31
    out = []
    for terms in ({}, dict(smooth_temporal=300.0, smooth_spatial=1000.0, smooth_sigma_range=1.0, mirror_actor=True)):
        torch.manual_seed(0)
        rng = np.random.default_rng(0)
        buf = ReplayBuffer(n, D, 1)
        buf.add(rng.standard_normal((n, D)), rng.uniform(-1, 1, (n, 1)), rng.standard_normal(n),
                rng.standard_normal((n, D)), (rng.random(n) < 0.05).astype(np.float32))
        lrn = Learner(DDPGConfig(**terms), D, 1)  # the default 64x64 networks, batch 256
        gen = torch.Generator().manual_seed(1)
        for count in (1, 4, 1, 2):
            lrn.update_sampled(buf, gen, 256, count)
        h = hashlib.sha256()
        for k, v in lrn.tensors().items():
            h.update(k.encode() + v.numpy().tobytes())
        out += [str(lrn.compiled), h.hexdigest()]
    print(*out)
""")


def test_seeded_runs_give_bit_identical_weights():
    """Two processes with the same seed end with the same bits in every weight, target and
    Adam state, plain and with the shaped stage's CAPS terms and mirror (the compiled update
    where available)."""
    env = {k: v for k, v in os.environ.items() if k != "COMFORT_IRL_COMPILED_UPDATE"}
    out = [subprocess.run([sys.executable, "-c", _SEEDED_RUN], capture_output=True, text=True, check=True, env=env).stdout
           for _ in range(2)]
    words = out[0].split()
    assert out[0] == out[1] and words[0] == words[2] == str(_numba_update.available())
    assert words[1] != words[3]


@needs_compiled
def test_compiled_hidden_tanh_is_float32_accurate():
    """The compiled update's vectorisable tanh (hidden layers of tanh networks, the actor's
    output on a stacked batch): within 8 ulp of float64 tanh, never beyond ±1, odd, and the
    identity for tiny inputs."""
    pos = np.concatenate([np.linspace(0, 12, 400_001), np.geomspace(1e-9, 12, 100_000)]).astype(np.float32)

    def tanh(x):
        y = x.copy()
        _numba_update._bias_act(y, 0, 1, x.size, np.zeros(x.size, np.float32), 0, 2)  # tanh(x + 0)
        return y

    y, y_neg = tanh(pos), tanh(-pos)
    ref = np.tanh(pos.astype(np.float64))
    ulp = np.abs(y - ref) / np.spacing(np.abs(ref).astype(np.float32))
    assert ulp.max() <= 8 and y.max() <= 1.0
    assert np.array_equal(y_neg, -y)
    tiny = pos < 1e-4
    assert np.array_equal(y[tiny], pos[tiny])
