"""DDPG's fused update (``Learner._update_fast`` and the soft update after it) as one Numba call.

What remains of the torch fused path's cost is per-call overhead (~50 tensor calls per update,
several µs each, plus ``baddbmm`` running slower than two plain matrix products): the arithmetic
is ~14 M multiply-adds. Here the whole update — forward passes, backward passes, both Adam
steps, the soft target update — is one compiled function over the very memory the torch code
uses (NumPy views of ``Learner.flat``, the Adam states, the batch rows), so the rest of the
package does not see a difference. Matrix products go straight to the BLAS ``sgemm_`` that
torch itself links (MKL in the x86-64 wheels; ``torch.mm`` calls the same routine), through its
Fortran interface; bias, activations and their derivatives, Adam and the lerp are loops that
LLVM vectorises. Thread count: that BLAS follows ``torch.set_num_threads`` as before.

When torch exposes no ``sgemm_`` (another build), ``available()`` is False and the learner keeps
the torch fused path. ``tests/agents/test_learner.py`` checks this path against the torch path
and autograd, and two seeded runs for bit-identical weights.

Arithmetic: float32 throughout, in the torch path's order where it is cheap to keep (Adam as
``torch._fused_adam_``'s CPU kernel, the lerp as ``torch.lerp``'s); sums over the batch are
accumulated in another order than torch's, and hidden tanh layers use a rational approximation
(within 7 ulp; libm's tanhf is a scalar call, ~2 ms per update with 64-wide tanh layers), so
weights agree with the torch path to float32 rounding, not bit for bit. The same seed gives the
same bits run after run (one BLAS thread; every buffer is allocated by torch, so alignment, and
with it the BLAS's code path, is the same each time; no reassociation, so LLVM's vector width
does not change a result either).

The BLAS is called with 32-bit integers (LP64, as torch's own calls); ``_check_sgemm`` runs one
small product through it before first use.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from ..io import numba_cache_ok

__all__ = ["available", "enabled", "sgemm_address", "layout", "fused_updates", "HEADER", "FIELDS"]


_CACHE = numba_cache_ok(__file__)
_SGEMM: int | None = None


def _check_sgemm(addr: int) -> bool:
    """One small product with a transpose and leading dimensions larger than the rows, through
    ``addr``, against NumPy: catches a routine with another integer width or argument convention
    before anything relies on it. Column-major: C (3 x 2, ldc 4) = Aᵀ B, A 5 x 3 (lda 5), B 5 x 2
    (ldb 7)."""
    fn = ctypes.CFUNCTYPE(None, *([ctypes.c_void_p] * 13))(addr)
    rng = np.random.default_rng(0)
    a = rng.standard_normal(15).astype(np.float32)
    b = rng.standard_normal(14).astype(np.float32)
    c = np.full(8, 7.0, np.float32)
    i = lambda v: ctypes.byref(ctypes.c_int32(v))  # noqa: E731
    f = lambda v: ctypes.byref(ctypes.c_float(v))  # noqa: E731
    fn(ctypes.c_char_p(b"T"), ctypes.c_char_p(b"N"), i(3), i(2), i(5), f(1.0), a.ctypes.data, i(5),
       b.ctypes.data, i(7), f(0.0), c.ctypes.data, i(4))
    want = a.reshape(3, 5) @ np.stack([b[0:5], b[7:12]], axis=1)  # Aᵀ: row j of it is column j of A
    got = np.stack([c[0:3], c[4:7]], axis=1)
    return bool(np.allclose(got, want, rtol=1e-5, atol=1e-5)) and c[3] == 7.0 and c[7] == 7.0


def sgemm_address() -> int:
    """Address of the BLAS ``sgemm_`` that torch links (0 when there is none, or it fails the
    check); looked up once."""
    global _SGEMM
    if _SGEMM is None:
        _SGEMM = 0
        try:
            import torch

            lib = ctypes.CDLL(str(Path(torch.__file__).parent / "lib" / "libtorch_cpu.so"))
            addr = ctypes.cast(lib.sgemm_, ctypes.c_void_p).value or 0
            if addr and _check_sgemm(addr):
                _SGEMM = addr
        except (OSError, AttributeError):
            _SGEMM = 0
    return _SGEMM


def available() -> bool:
    """Whether this torch build links a usable ``sgemm_``."""
    return sgemm_address() != 0


def enabled() -> bool:
    """``available()``, unless the environment sets COMFORT_IRL_COMPILED_UPDATE=0 (then learners
    take the torch fused path: the same update, for comparisons and as an escape hatch)."""
    return os.environ.get("COMFORT_IRL_COMPILED_UPDATE", "1") != "0" and available()


# --- the BLAS call

@intrinsic
def _sgemm(typingctx, fn, transa, transb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc):
    """Fortran ``sgemm_`` at address ``fn`` (column-major C ← α op(A) op(B) + β C): scalars are
    stored on the stack and passed by pointer, matrices are addresses (intp)."""
    sig = types.void(types.intp, types.intp, types.intp, types.intp, types.intp, types.intp, types.float32,
                     types.intp, types.intp, types.intp, types.intp, types.float32, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        i8, i32, f32 = ir.IntType(8), ir.IntType(32), ir.FloatType()
        i8p = i8.as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p] * 13)
        fptr = builder.inttoptr(args[0], fnty.as_pointer())

        def cell(ty, val):
            p = cgutils.alloca_once(builder, ty)
            builder.store(val, p)
            return builder.bitcast(p, i8p)

        def trans(v):
            return cell(i8, builder.select(builder.icmp_signed("!=", v, ir.Constant(v.type, 0)),
                                           ir.Constant(i8, ord("T")), ir.Constant(i8, ord("N"))))

        def int_(v):
            return cell(i32, builder.trunc(v, i32))

        call_args = [trans(args[1]), trans(args[2]), int_(args[3]), int_(args[4]), int_(args[5]), cell(f32, args[6]),
                     builder.inttoptr(args[7], i8p), int_(args[8]), builder.inttoptr(args[9], i8p), int_(args[10]),
                     cell(f32, args[11]), builder.inttoptr(args[12], i8p), int_(args[13])]
        builder.call(fptr, call_args)
        return context.get_dummy_value()

    return sig, codegen


_jit = numba.njit(cache=_CACHE, error_model="numpy", boundscheck=False)
_ONE = np.float32(1.0)
_ZERO = np.float32(0.0)


# Row-major C (M, N) ← op(A) op(B) (β = 0), A, B, C addresses, ld* the row strides in elements;
# the BLAS is column-major, so it is asked for Cᵀ = op(B)ᵀ op(A)ᵀ. One function per pair of
# transposes: Numba compiles a jitted callee once per value of each constant integer argument.
@_jit
def _mm_nt(fn, M, N, K, A, lda, B, ldb, C, ldc):
    """C ← A Bᵀ."""
    _sgemm(fn, 1, 0, N, M, K, _ONE, B, ldb, A, lda, _ZERO, C, ldc)


@_jit
def _mm_tn(fn, M, N, K, A, lda, B, ldb, C, ldc):
    """C ← Aᵀ B."""
    _sgemm(fn, 0, 1, N, M, K, _ONE, B, ldb, A, lda, _ZERO, C, ldc)


@_jit
def _mm_nn(fn, M, N, K, A, lda, B, ldb, C, ldc):
    """C ← A B."""
    _sgemm(fn, 0, 0, N, M, K, _ONE, B, ldb, A, lda, _ZERO, C, ldc)


@intrinsic
def _data(typingctx, arr):
    """The address of a float32 array's first element (as ``arr.ctypes.data``, without the
    ctypes object, which would keep the function out of Numba's cache)."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        return builder.ptrtoint(ary.data, context.get_value_type(types.intp))

    return types.intp(arr), codegen


@_jit
def _ptr(arr, off):
    """The address of arr[off] (float32 elements)."""
    return _data(arr) + 4 * off


# --- layout: which numbers live where (computed once per batch size in Python)

HEADER = 16
FIELDS = 10  # per layer: in, out, W offset, b offset (in flat), then workspace offsets ho, ht, g, sh, sg, (unused)
_IN, _OUT, _W, _B, _HO, _HT, _G, _SH, _SG = range(9)


def layout(B: int, D: int, A: int, cols: dict[str, int], actor_sizes: list[int], critic_sizes: list[int]
           ) -> tuple[np.ndarray, int]:
    """The integer table ``fused_updates`` reads and the workspace length it needs.

    ``actor_sizes``/``critic_sizes``: layer widths including input and output, (D, ..., A) and
    (D + A, ..., 1). Parameters are laid out as in ``Learner.flat``: actor then critic, each
    layer's (out, in) weight row-major, then its bias.

    Workspace blocks (B rows of a layer's width, each on a 64-byte boundary) are shared where
    their lives do not overlap, so that the working set stays in L2 beside the sampled rows: the
    online actor's outputs (HO) live to the actor's backward pass, each in its own block; the
    online critic's live to the critic's backward pass, then its blocks take the critic's hidden
    outputs on (s, μ(s)) (SH); target outputs (HT) alternate between two blocks, layer by layer,
    and so do all gradients with respect to layer outputs (G, and SG for the actor loss), except
    the actor's output gradient, which has its own block (it is computed from SG of layer 0)."""
    nA, nC = len(actor_sizes) - 1, len(critic_sizes) - 1
    meta = np.zeros(HEADER + FIELDS * (nA + nC), np.int64)
    meta[:12] = [B, D, A, cols["width"], cols["r"], cols["s2"], cols["slot"], cols["nd"], nA, nC, 0, 0]
    meta[12] = 0  # the kernel's zero (see _update)
    ws = 0

    def block(n: int) -> int:
        nonlocal ws
        off = ws
        ws += -(-n // 16) * 16
        return off

    widest = max(max(actor_sizes[1:]), max(critic_sizes[1:]))
    target = (block(B * widest), block(B * widest))
    grads = (block(B * widest), block(B * widest))
    p = 0
    for net, sizes, base in (("a", actor_sizes, HEADER), ("c", critic_sizes, HEADER + FIELDS * nA)):
        n = len(sizes) - 1
        for i in range(n):
            k_in, k_out = sizes[i], sizes[i + 1]
            row = meta[base + FIELDS * i: base + FIELDS * (i + 1)]
            row[_IN], row[_OUT], row[_W], row[_B] = k_in, k_out, p, p + k_out * k_in
            p += k_out * k_in + k_out
            row[_HO], row[_HT], row[_G] = block(B * k_out), target[i % 2], grads[i % 2]
            if net == "a" and i == n - 1:
                row[_G] = block(B * k_out)
            if net == "c":
                row[_SH], row[_SG] = row[_HO], grads[i % 2]
        if net == "a":
            meta[10] = p  # parameters of the actor
    meta[11] = p
    return meta, ws


# --- elementwise pieces (on views: loops over range() indices of a view vectorise, ones over
# computed offsets into a whole array do not)

@_jit
def _block(arr, off, rows_n, n):
    """The (rows_n, n) row-major block of the 1-D ``arr`` at ``off`` (a view)."""
    return arr[off:off + rows_n * n].reshape((rows_n, n))


_TANH_CLAMP, _TANH_TINY = np.float32(7.90531110763549805), np.float32(0.0004)
_TA = [np.float32(c) for c in (4.89352455891786e-03, 6.37261928875436e-04, 1.48572235717979e-05, 5.12229709037114e-08,
                               -8.60467152213735e-11, 2.00018790482477e-13, -2.76076847742355e-16)]
_TB = [np.float32(c) for c in (4.89352518554385e-03, 2.26843463243900e-03, 1.18534705686654e-04, 1.19825839466702e-06)]
_A1, _A3, _A5, _A7, _A9, _A11, _A13 = _TA
_B0, _B2, _B4, _B6 = _TB


@numba.njit(cache=_CACHE, error_model="numpy", inline="always")
def _tanh_rational(x):
    """tanh of a float32 as a [13/6] rational function (the approximation Eigen and XLA use):
    only multiplies, adds, one division, so a loop of it vectorises, where libm's tanhf is a
    scalar call of ~12 ns. Measured against float64 tanh on a dense grid: at most 7 ulp, 4e-7
    absolute, |value| <= 1. Used for the hidden layers of tanh networks (the actor's output
    tanh stays libm's)."""
    x = min(max(x, -_TANH_CLAMP), _TANH_CLAMP)
    x2 = x * x
    p = ((((((x2 * _A13 + _A11) * x2 + _A9) * x2 + _A7) * x2 + _A5) * x2 + _A3) * x2 + _A1) * x
    q = ((x2 * _B6 + _B4) * x2 + _B2) * x2 + _B0
    return x if abs(x) < _TANH_TINY else p / q


@_jit
def _bias_act(ws, o, rows_n, n, flat, boff, act):
    """The (rows_n, n) block at ws[o] += bias flat[boff:boff + n], then the activation
    (0: none, 1: ReLU, 2: tanh)."""
    y = _block(ws, o, rows_n, n)
    b = flat[boff:boff + n]
    if act == 1:
        for i in range(rows_n):
            for j in range(n):
                y[i, j] = max(y[i, j] + b[j], _ZERO)
    elif act == 2:
        for i in range(rows_n):
            for j in range(n):
                y[i, j] = _tanh_rational(y[i, j] + b[j])
    else:
        for i in range(rows_n):
            for j in range(n):
                y[i, j] = y[i, j] + b[j]


@_jit
def _act_grad(ws, go, ho, count, relu):
    """ws[go:go + count] ← g · act'(z), from the activation's output h = ws[ho:ho + count]
    (ReLU: 0 where h <= 0, like ``threshold_backward``; tanh: g (1 − h²))."""
    g = ws[go:go + count]
    h = ws[ho:ho + count]
    if relu:
        for k in range(count):  # both loads and the store unconditional: a select, vectorised
            gk = g[k]
            g[k] = _ZERO if h[k] <= _ZERO else gk
    else:
        for k in range(count):
            g[k] = g[k] * (_ONE - h[k] * h[k])


@_jit
def _col_sum(ws, go, rows_n, n, grad, boff):
    """grad[boff:boff + n] ← column sums of the (rows_n, n) block at ws[go]."""
    g = _block(ws, go, rows_n, n)
    out = grad[boff:boff + n]
    for j in range(n):
        out[j] = _ZERO
    for i in range(rows_n):
        for j in range(n):
            out[j] += g[i, j]


@_jit
def _clip(grad, lo, hi, max_norm):
    """grad[lo:hi] ×= min(max_norm / (‖grad[lo:hi]‖ + 1e-6), 1) (as ``Learner._clip_flat``)."""
    g = grad[lo:hi]
    acc = 0.0
    for k in range(g.shape[0]):
        acc += np.float64(g[k]) * np.float64(g[k])
    factor = np.float32(min(max_norm / (np.float32(np.sqrt(acc)) + np.float32(1e-6)), 1.0))
    for k in range(g.shape[0]):
        g[k] = g[k] * factor


@_jit
def _adam(flat, lo, grad, m, v, step, lr, beta1, beta2, eps, weight_decay, grad_scale):
    """Adam on flat[lo:lo + len(m)] with gradient grad[lo:...] / grad_scale (the quotient is
    stored back, as the fused kernel does), as the CPU kernel of ``torch._fused_adam_``: scalars
    in float64, cast to float32 for the elementwise arithmetic."""
    n = m.shape[0]
    p = flat[lo:lo + n]
    g = grad[lo:lo + n]
    bc1 = 1.0 - beta1 ** step
    step_size = np.float32(lr / bc1)
    bc2_sqrt = np.float32(np.sqrt(1.0 - beta2 ** step))
    b1, b2 = np.float32(beta1), np.float32(beta2)
    c1, c2 = np.float32(1.0 - beta1), np.float32(1.0 - beta2)
    e, wd, gs = np.float32(eps), np.float32(weight_decay), np.float32(grad_scale)
    if grad_scale != 1.0:
        for k in range(n):
            g[k] = g[k] / gs
    if weight_decay != 0.0:
        for k in range(n):
            gk = g[k] + p[k] * wd
            mk = m[k] * b1 + gk * c1
            vk = v[k] * b2 + gk * gk * c2
            m[k] = mk
            v[k] = vk
            p[k] = p[k] - step_size * mk / (np.sqrt(vk) / bc2_sqrt + e)
    else:
        for k in range(n):
            gk = g[k]
            mk = m[k] * b1 + gk * c1
            vk = v[k] * b2 + gk * gk * c2
            m[k] = mk
            v[k] = vk
            p[k] = p[k] - step_size * mk / (np.sqrt(vk) / bc2_sqrt + e)


@_jit
def _lerp(flat, P, tau):
    """flat[P:2P] ← lerp(flat[P:2P], flat[:P], τ), rounded as ``torch.lerp``."""
    w = np.float32(tau)
    src = flat[:P]
    dst = flat[P:2 * P]
    if tau < 0.5:
        for k in range(P):
            dst[k] = dst[k] + w * (src[k] - dst[k])
    else:
        w1 = np.float32(1.0 - tau)
        for k in range(P):
            dst[k] = src[k] - (src[k] - dst[k]) * w1


# --- the update

@_jit
def _update(fn, flat, grad, ma, va, mc, vc, step_a, step_c, rows, r0, ws, meta, hp):
    B, D, A, Wr = meta[0], meta[1], meta[2], meta[3]
    c_r, c_s2, c_slot, c_nd = meta[4], meta[5], meta[6], meta[7]
    nA, nC, n_actor, P = meta[8], meta[9], meta[10], meta[11]
    gamma, tau, lr_a, lr_c, beta1, beta2, eps, wd_c, clip, act_code = (
        hp[0], hp[1], hp[2], hp[3], hp[4], hp[5], hp[6], hp[7], hp[8], hp[9])
    relu = act_code == 1.0
    act = 1 if relu else 2
    # z = 0, read from memory: a constant integer argument would make Numba compile the callee
    # once per value (seconds of first-use compile time, nothing at run time)
    z = meta[12]
    a0 = z + HEADER
    c0 = a0 + FIELDS * nA
    ho, ht, sh = z + _HO, z + _HT, z + _SH
    wp = _ptr(flat, z)  # online weights; targets at + 4 P bytes
    tp = _ptr(flat, P)
    rp = _ptr(rows, r0 * Wr)
    R = _block(rows, r0 * Wr, B, Wr)  # this update's batch rows

    # actor on s and actor target on s'
    _forward(fn, meta, a0, nA, rp, Wr, wp, flat, z, ws, ho, act, z, B)
    _forward(fn, meta, a0, nA, rp + 4 * c_s2, Wr, tp, flat, P, ws, ht, act, z, B)
    last_a = a0 + FIELDS * (nA - 1)
    pre_o, pre_t = meta[last_a + _HO], meta[last_a + _HT]
    pt = _block(ws, pre_t, B, A)
    for b in range(B):  # μ'(s') into the slot after s'
        for j in range(A):
            R[b, c_slot + j] = np.tanh(pt[b, j])

    # critic on (s, a) and critic target on (s', μ'(s')): the windows at columns 0 and s'
    _forward(fn, meta, c0, nC, rp, Wr, wp, flat, z, ws, ho, act, z, B)
    _forward(fn, meta, c0, nC, rp + 4 * c_s2, Wr, tp, flat, P, ws, ht, act, z, B)

    # critic loss: (B/2) d mean((q − y)²)/dq = q − y, y = r + γ (1 − done) Q'(s', μ'(s'))
    last_c = c0 + FIELDS * (nC - 1)
    q, q2, g = meta[last_c + _HO], meta[last_c + _HT], meta[last_c + _G]
    gam = np.float32(gamma)
    qv, q2v, gv = ws[q:q + B], ws[q2:q2 + B], ws[g:g + B]
    for b in range(B):
        gv[b] = qv[b] - (R[b, c_r] + gam * R[b, c_nd] * q2v[b])
    _backward(fn, meta, c0, nC, rp, Wr, wp, ws, grad, relu, B)
    step_c[0] += np.float32(1.0)
    step_a[0] += np.float32(1.0)
    half_b = np.float32(B / 2.0)
    if clip > 0.0:
        gc = grad[n_actor:P]
        for k in range(P - n_actor):
            gc[k] = gc[k] / half_b
        _clip(grad, n_actor, P, clip)
        _adam(flat, n_actor, grad, mc, vc, np.float64(step_c[0]), lr_c, beta1, beta2, eps, wd_c, 1.0)
    else:
        _adam(flat, n_actor, grad, mc, vc, np.float64(step_c[0]), lr_c, beta1, beta2, eps, wd_c, np.float64(half_b))

    # actor loss −mean Q(s, μ(s)) with the updated critic: μ(s) over a, the critic's hidden layers
    po = _block(ws, pre_o, B, A)
    for b in range(B):
        for j in range(A):
            R[b, D + j] = np.tanh(po[b, j])
    _forward(fn, meta, c0, nC - 1, rp, Wr, wp, flat, z, ws, sh, act, act, B)
    # dQ/d(last hidden) is the last weight row; through the hidden layers to the action columns
    row = c0 + FIELDS * (nC - 2)
    H = meta[row + _OUT]
    sg, sh, wl = meta[row + _SG], meta[row + _SH], meta[last_c + _W]
    sgv, wlv = _block(ws, sg, B, H), flat[wl:wl + H]
    for b in range(B):
        for j in range(H):
            sgv[b, j] = wlv[j]
    _act_grad(ws, sg, sh, B * H, relu)
    for i in range(nC - 2, 0, -1):
        row = c0 + FIELDS * i
        prev = row - FIELDS
        k_in, k_out = meta[row + _IN], meta[row + _OUT]
        _mm_nn(fn, B, k_in, k_out, _ptr(ws, meta[row + _SG]), k_out, wp + 4 * meta[row + _W], k_in,
               _ptr(ws, meta[prev + _SG]), k_in)
        _act_grad(ws, meta[prev + _SG], meta[prev + _SH], B * k_in, relu)
    H0 = meta[c0 + _OUT]
    gpre = meta[last_a + _G]
    _mm_nn(fn, B, A, H0, _ptr(ws, meta[c0 + _SG]), H0, wp + 4 * (meta[c0 + _W] + D), D + A, _ptr(ws, gpre), A)
    neg_inv_b, inv_b = np.float32(-1.0 / B), np.float32(1.0 / B)
    gp = _block(ws, gpre, B, A)
    for b in range(B):
        for j in range(A):
            u = R[b, D + j]
            gp[b, j] = gp[b, j] * (neg_inv_b + inv_b * u * u)  # × −(1 − u²)/B
    _backward(fn, meta, a0, nA, rp, Wr, wp, ws, grad, relu, B)
    if clip > 0.0:
        _clip(grad, z, n_actor, clip)
    _adam(flat, z, grad, ma, va, np.float64(step_a[0]), lr_a, beta1, beta2, eps, 0.0, 1.0)
    _lerp(flat, P, tau)


@_jit
def _forward(fn, meta, first, n, x0, ld0, wp, flat, shift, ws, slot, act, act_last, B):
    """Layers 0 .. n − 1 of the MLP whose meta rows start at ``first``, on x0 (B rows, row
    stride ld0): weights from address wp onwards (the online or the target row of flat), biases
    at flat[shift + offset]; layer i writes the block at ws[meta[row + slot]], activated with
    ``act`` (0: none, 1: ReLU, 2: tanh), the last of the n with ``act_last``."""
    for i in range(n):
        row = first + FIELDS * i
        k_in, k_out = meta[row + _IN], meta[row + _OUT]
        if i == 0:
            x, ldx = x0, ld0
        else:
            x, ldx = _ptr(ws, meta[row - FIELDS + slot]), k_in
        out = meta[row + slot]
        _mm_nt(fn, B, k_out, k_in, x, ldx, wp + 4 * meta[row + _W], k_in, _ptr(ws, out), k_out)
        _bias_act(ws, out, B, k_out, flat, shift + meta[row + _B], act if i < n - 1 else act_last)


@_jit
def _backward(fn, meta, first, n, x0, ld0, wp, ws, grad, relu, B):
    """Weight and bias gradients of the MLP whose layers start at meta row ``first`` into grad
    (at the layers' parameter offsets): ws[g] of the last layer holds dL/d(output) on entry;
    layer i's input is x0 (row stride ld0) for i = 0, else its online output ws[ho] of layer i − 1."""
    for i in range(n - 1, -1, -1):
        row = first + FIELDS * i
        k_in, k_out = meta[row + _IN], meta[row + _OUT]
        g = meta[row + _G]
        if i == 0:
            x, ldx = x0, ld0
        else:
            x, ldx = _ptr(ws, meta[row - FIELDS + _HO]), k_in
        _mm_tn(fn, k_out, k_in, B, _ptr(ws, g), k_out, x, ldx, _ptr(grad, meta[row + _W]), k_in)
        _col_sum(ws, g, B, k_out, grad, meta[row + _B])
        if i > 0:
            prev = row - FIELDS
            _mm_nn(fn, B, k_in, k_out, _ptr(ws, g), k_out, wp + 4 * meta[row + _W], k_in,
                   _ptr(ws, meta[prev + _G]), k_in)
            _act_grad(ws, meta[prev + _G], meta[prev + _HO], B * k_in, relu)


@_jit
def fused_updates(fn, flat, grad, ma, va, mc, vc, step_a, step_c, rows, count, ws, meta, hp):
    """``count`` DDPG updates, one after the other, update k on rows k·B .. (k + 1)·B − 1 of
    ``rows`` (the replay layout; their action and slot columns are overwritten), each followed by
    the soft target update. ``flat`` is ``Learner.flat`` as one row (online then targets),
    ``grad`` the gradient buffer, ``ma``/``va``, ``mc``/``vc`` the Adam moments of actor and
    critic, ``step_*`` their step counters, ``meta`` from ``layout``, ``hp`` the hyperparameters
    (γ, τ, actor lr, critic lr, β₁, β₂, ε, critic weight decay, grad clip, 1 for ReLU / 2 tanh)."""
    for k in range(count):
        _update(fn, flat, grad, ma, va, mc, vc, step_a, step_c, rows, k * meta[0], ws, meta, hp)
