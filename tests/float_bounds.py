"""Forward error bounds for float32 computations, for tolerances that hold on any x86-64 CPU.

The tests' tolerance convention (tests/test_tolerances.py enforces the comment):

* same code path on the same machine (a save/load round trip, a seeded rerun, one kernel
  called twice on the same data): compare exactly (``==``, ``assert_array_equal``,
  ``torch.equal``), no tolerance;
* against a closed form or hand computation in float64: a tolerance with a ``# tol:`` comment
  saying where it comes from (digits of a reference, the float64 depth, a sampling error).
  A bare ``pytest.approx(x)`` (relative 1e-6, ~10^9 float64 ulps) is allowed there without
  comment: it is far above float64 rounding and far below any modelling error we test for;
* mathematically equal results of differently rounded float32 paths (two forwards of an MLP,
  a fused vs a reference kernel, BLAS with another blocking or SIMD width): a bound derived
  from float32 and the depth of the computation, from this module or a written estimate like
  ``gamma(n)``, in the ``# tol:`` comment. Such paths must never be held to a bare 1e-6: the
  summation order of a BLAS kernel changes with the CPU (AVX2 vs AVX-512) and the alignment.

The same derivation holds in float64 with u = ``U64`` = 2^-53: a hand-computed float64 value
is held to ``gamma(n, U64)`` times the magnitudes it sums (n: the roundings on its longest path,
a transcendental counted as 2 ``LIBM_ULPS`` of them: one ulp is <= 2u), written beside it.

Derivation (Higham, *Accuracy and Stability of Numerical Algorithms*, §2-3). Round-to-nearest
float32 has unit roundoff u = 2^-24: fl(a op b) = (a op b)(1 + d), |d| <= u. A product of n such
factors is 1 + t with |t| <= gamma(n) = n u / (1 - n u). An inner product of length n summed in
ANY order (pairwise, blocked, SIMD lanes, with or without FMA) satisfies
|fl(w.x) - w.x| <= gamma(n) |w|.|x|, so an affine layer y = W h + b (n = fan_in, the bias one
more addition) computed from an already perturbed input h^ = h + e, |e| <= err_in, obeys

    |y^ - y| <= gamma(n + 1) (|W| |h^| + |b|) + |W| err_in,        |h^| <= |h| + err_in.

An L-Lipschitz activation (relu, tanh: L = 1; selu: L = λα = 1.76) passes the error on times L
and adds its own rounding: relu is exact, a libm/SLEEF tanh is within a few ulps, and one ulp of
y is <= 2 u |y|, so |phi^(z^) - phi(z)| <= L |z^ - z| + 2 k u |phi(z)| for a k-ulp activation. Iterating gives
``mlp_forward_error``; it is evaluated in float64 from the actual weights and inputs, so the
bound follows the data (a row with large activations gets a large bound) instead of a global
constant. The bounds are worst cases: the observed error is typically sqrt(n) times smaller.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

U32 = 2.0**-24  # float32 unit roundoff (half an ulp of 1)
U64 = 2.0**-53  # float64 unit roundoff: gamma(n, U64) for the float64 paths (NumPy, math, torch.float64)

# ulps of a float64 transcendental (exp, log, sin, sqrt is exact) in the libraries we run on:
# glibc (<= 1), SLEEF u10 in ATen (1), NumPy's SIMD loops (<= 4 with AVX-512 SVML); taken 4
LIBM_ULPS = 4

# ulps of float32 tanh/exp in the libraries we run on (glibc, SLEEF u10 in ATen): 1; taken 4.
# SELU = λ (max(0, z) + min(0, α expm1(z))): its expm1 (4) and two products (1 each), taken 8
ACT_ULPS = {"relu": 0, "identity": 0, "tanh": 4, "selu": 8}
# Lipschitz constants: SELU's slope is λ on z > 0 and λ α e^z <= λ α on z < 0
SELU_ALPHA, SELU_SCALE = 1.6732632423543772, 1.0507009873554805
ACT_LIPSCHITZ = {"relu": 1.0, "identity": 1.0, "tanh": 1.0, "selu": SELU_SCALE * SELU_ALPHA}


def gamma(n: int, u: float = U32) -> float:
    """Higham's gamma_n = n u / (1 - n u): the relative error of n rounded operations."""
    if n * u >= 1:
        raise ValueError(f"gamma({n}): n u >= 1, no bound")
    return n * u / (1 - n * u)


def ulp_bound(y, ulps: float = 1.0) -> np.ndarray:
    """An upper bound on ``ulps`` float32 ulps of y (2 u |y| per ulp; normal numbers)."""
    return 2 * ulps * U32 * np.abs(np.asarray(y, dtype=np.float64))


def sum_error(terms, axis=None) -> np.ndarray:
    """Bound on |fl(sum) - sum| of float32 ``terms`` summed in any order: gamma(n - 1) sum|x|."""
    t = np.abs(np.asarray(terms, dtype=np.float64))
    n = t.size if axis is None else t.shape[axis]
    return gamma(max(n - 1, 0)) * t.sum(axis=axis)


def mean_error(terms, axis=None) -> np.ndarray:
    """Bound on |fl(mean) - mean| of float32 ``terms``: the sum's bound, one division more."""
    t = np.abs(np.asarray(terms, dtype=np.float64))
    n = t.size if axis is None else t.shape[axis]
    return gamma(n) * t.sum(axis=axis) / n


def mlp_forward_error(layers: Sequence[tuple[np.ndarray, np.ndarray]], x, activation: str = "relu"):
    """(y, err): the exact (float64) output of y = W_L phi(... phi(W_1 x + b_1) ...) + b_L for
    the float32 input rows ``x`` (B, D) and a bound ``err`` (B, out) on |y^ - y| for ANY float32
    evaluation of it (any summation order, FMA or not). ``layers``: (W (out, in), b (out,)) per
    affine layer; ``activation``: one of ``ACT_ULPS`` (Lipschitz constant ``ACT_LIPSCHITZ``),
    between the layers."""
    k, lip = ACT_ULPS[activation], ACT_LIPSCHITZ[activation]
    phi = {"relu": lambda z: np.maximum(z, 0.0), "tanh": np.tanh, "identity": lambda z: z,
           "selu": lambda z: SELU_SCALE * np.where(z > 0, z, SELU_ALPHA * np.expm1(np.minimum(z, 0.0)))}[activation]
    h = np.asarray(x, dtype=np.float64)
    err = np.zeros_like(h)
    for i, (W, b) in enumerate(layers):
        W, b = np.asarray(W, dtype=np.float64), np.asarray(b, dtype=np.float64)
        aW = np.abs(W)
        z = h @ W.T + b
        err = gamma(W.shape[1] + 1) * ((np.abs(h) + err) @ aW.T + np.abs(b)) + err @ aW.T
        if i < len(layers) - 1:
            h = phi(z)
            err = lip * err + ulp_bound(h, k)
        else:
            h = z
    return h, err


def tanh_diff_bound(a, b, diff_bound, ulps: float = ACT_ULPS["tanh"]) -> np.ndarray:
    """Bound on |tanh^(a') - tanh^(b')| for any a', b' with |a' - b'| <= ``diff_bound`` = d that
    lie within d of the segment [a, b] (a, b: computed estimates; a == b is fine): tanh is
    1-Lipschitz, and better, |tanh a' - tanh b'| <= |a' - b'| max sech^2 on the segment widened
    by d (sech^2 of its distance to 0), plus each computed tanh's rounding."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    d = np.asarray(diff_bound, dtype=np.float64)
    gap = np.where(np.sign(a) == np.sign(b), np.minimum(np.abs(a), np.abs(b)) - d, 0.0)
    slope = 1.0 / np.cosh(np.maximum(gap, 0.0)) ** 2
    return slope * d + ulp_bound(np.tanh(a), ulps) + ulp_bound(np.tanh(b), ulps)


def mirror_actor_pre_error(actor, x) -> np.ndarray:
    """Bound on |p^ - p| of a mirror ``Actor``'s pre-activation p = 1/2 (f(x) - f(M x))
    (one action, act_sign -1) for normalised float32 rows x (B, D), computed any float32 way:
    1/2 (E(x) + E(M x)) for the two forwards (the 1/2 and the sign flip are exact) plus the
    rounding of the subtraction, gamma(1) |p^| <= gamma(1) (|p| + that)."""
    perm, osign, asign = actor.mirror
    if list(asign) != [-1.0]:
        raise ValueError("mirror_actor_pre_error: one action with act_sign -1 only")
    layers, act = _actor_layers(actor)
    x = np.asarray(x, dtype=np.float32)
    xm = x[:, list(perm)] * np.asarray(osign, dtype=np.float32)
    (y, e), (ym, em) = mlp_forward_error(layers, x, act), mlp_forward_error(layers, xm, act)
    fwd = 0.5 * (e + em)
    return fwd + gamma(1) * (np.abs(0.5 * (y - ym)) + fwd)


def _actor_layers(actor):
    """(the (W, b) of each Linear of ``actor.net``, its activation's name) for ``mlp_forward_error``."""
    return sequential_layers(actor.net)


def sequential_layers(net):
    """(the (W, b) of each Linear of an ``nn.Sequential``, the name of the one activation kind
    between them) for ``mlp_forward_error``; dropout layers (the identity in eval mode) are
    skipped."""
    import torch

    names = {torch.nn.ReLU: "relu", torch.nn.Tanh: "tanh", torch.nn.SELU: "selu"}
    layers = [(m.weight.detach().numpy(), m.bias.detach().numpy()) for m in net if isinstance(m, torch.nn.Linear)]
    kinds = {names[type(m)] for m in net if type(m) in names}
    others = [m for m in net if not isinstance(m, torch.nn.Linear) and type(m) not in names and "Dropout" not in type(m).__name__]
    if len(kinds) > 1 or others:
        raise ValueError(f"sequential_layers: not an MLP of Linear layers and one activation: {net}")
    return layers, (kinds.pop() if kinds else "identity")


def net_forward_error(net, x):
    """(y, err) of ``mlp_forward_error`` for an eval-mode ``nn.Sequential`` MLP on float32 rows x."""
    layers, act = sequential_layers(net)
    return mlp_forward_error(layers, np.asarray(x, dtype=np.float32), act)


def actor_pre_error(actor, x) -> np.ndarray:
    """Bound on |p^ - p| of an ``Actor``'s pre-activation ``actor.pre(x)`` (B, act_dim) for
    normalised float32 rows x (B, D), computed any float32 way: ``mlp_forward_error`` of its
    net, or ``mirror_actor_pre_error`` for a mirror actor."""
    if actor.mirror is not None:
        return mirror_actor_pre_error(actor, x)
    layers, act = _actor_layers(actor)
    return mlp_forward_error(layers, np.asarray(x, dtype=np.float32), act)[1]
