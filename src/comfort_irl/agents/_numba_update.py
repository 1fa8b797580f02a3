"""DDPG's update (``learner.Learner``'s fast path) as one Numba call.

The whole update — forward passes, backward passes, both Adam steps, the soft target update —
is one compiled function over the memory the torch modules use (NumPy views of
``Learner.flat``, the Adam states, the sampled replay rows), for ReLU and tanh MLPs, with the
CAPS smoothness terms and the mirror actor. Per-operation overhead is what dominates small
MLPs in torch; here matrix products go straight to a BLAS ``sgemm`` through its Fortran interface
(natively the one torch links, MKL in the x86-64 wheels, which ``torch.mm`` calls too; see below),
and bias, activations, their derivatives, Adam and the lerp are loops that LLVM vectorises.
Thread count: torch's BLAS follows ``torch.set_num_threads``; NumPy's OpenBLAS, in portable
numerics, runs one thread (``OPENBLAS_NUM_THREADS=1``).

The actor's passes run on one stacked batch: the CAPS partners s' and s + σε below s, and with
the mirror each state as two rows, f(s) and f(M s), from a first layer applied as [W₀; W₀ M]
(see ``layout``). The spatial term's ε comes in from the caller (torch's global generator, so
seeding and checkpoints work as for the autograd reference).

When torch exposes no ``sgemm_`` (another build), ``available()`` is False and the learner
takes the autograd reference. ``tests/agents/test_learner.py`` checks this path against
autograd, and two seeded runs for bit-identical weights.

Arithmetic: float32 throughout, in torch's order where it is cheap to keep (Adam as
``torch._fused_adam_``'s CPU kernel, the lerp as ``torch.lerp``'s); sums over the batch are
accumulated in another order than torch's, and hidden tanh layers (and the actor's output
tanh on a stacked batch) use a rational approximation (within 7 ulp; libm's tanhf is a scalar
call), so weights agree with autograd to float32 rounding, not bit for bit. The same seed gives
the same bits run after run (one BLAS thread; every buffer is allocated by torch, so alignment,
and with it the BLAS's code path, is the same each time; no reassociation, so LLVM's vector
width does not change a result either).

Which BLAS: in ``native`` numerics, torch's (MKL's code path for this CPU); in ``portable``
numerics (``comfort_irl.numerics``), NumPy's bundled OpenBLAS, pinned to its Haswell kernels
(``OPENBLAS_CORETYPE``) and one thread, because MKL's reproducible branches do not cross CPU
vendors: ``MKL_CBWR=AVX2`` is ignored on AMD, and ``COMPATIBLE`` (its SSE2 path, the one branch
that is the same on Intel and AMD) makes this update about 1.5 times slower, while OpenBLAS's
Haswell kernel is the same code on every AVX2 CPU (docs/decisions.md, "Portable numerics").
Integers are passed as 64-bit cells: an ILP64 BLAS (NumPy's) reads them whole, an LP64 one
(MKL in torch) reads their low 32 bits, which on little-endian x86-64 are the same number.
``_check_sgemm`` runs one small product through the chosen routine before first use.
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

__all__ = ["available", "blas", "enabled", "sgemm_address", "layout", "fused_updates", "HEADER", "FIELDS"]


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
    i = lambda v: ctypes.byref(ctypes.c_int64(v))  # noqa: E731 - 64-bit cells: LP64 and ILP64 alike
    f = lambda v: ctypes.byref(ctypes.c_float(v))  # noqa: E731
    fn(ctypes.c_char_p(b"T"), ctypes.c_char_p(b"N"), i(3), i(2), i(5), f(1.0), a.ctypes.data, i(5),
       b.ctypes.data, i(7), f(0.0), c.ctypes.data, i(4))
    want = a.reshape(3, 5) @ np.stack([b[0:5], b[7:12]], axis=1)  # Aᵀ: row j of it is column j of A
    got = np.stack([c[0:3], c[4:7]], axis=1)
    return bool(np.allclose(got, want, rtol=1e-5, atol=1e-5)) and c[3] == 7.0 and c[7] == 7.0


def _torch_sgemm() -> int:
    """torch's own ``sgemm_`` (MKL in the x86-64 wheels)."""
    import torch

    lib = ctypes.CDLL(str(Path(torch.__file__).parent / "lib" / "libtorch_cpu.so"))
    return ctypes.cast(lib.sgemm_, ctypes.c_void_p).value or 0


# NumPy's bundled OpenBLAS names its Fortran sgemm by its build: scipy-openblas64 (NumPy 2),
# openblas64_ (NumPy 1.2x), plain LP64 builds.
_OPENBLAS_SGEMM = ("scipy_sgemm_64_", "sgemm_64_", "scipy_sgemm_", "sgemm_")


def _numpy_sgemm() -> int:
    """The Fortran ``sgemm`` of the OpenBLAS that NumPy's wheel bundles (0 when none is found)."""
    libs = sorted((Path(np.__file__).parent.parent / "numpy.libs").glob("lib*openblas*.so*"))
    for path in libs:
        lib = ctypes.CDLL(str(path))
        for name in _OPENBLAS_SGEMM:
            if hasattr(lib, name):
                return ctypes.cast(getattr(lib, name), ctypes.c_void_p).value or 0
    return 0


def blas() -> str:
    """Which BLAS this process's update calls: ``openblas`` (portable numerics) or ``torch``."""
    from .. import numerics

    return "openblas" if numerics.apply() == "portable" else "torch"


def sgemm_address() -> int:
    """Address of the ``sgemm`` the update calls (``blas()``; 0 when there is none, or it fails
    the check); looked up once."""
    global _SGEMM
    if _SGEMM is None:
        _SGEMM = 0
        try:
            addr = _numpy_sgemm() if blas() == "openblas" else _torch_sgemm()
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
    take the autograd reference: the same update, for comparisons and as an escape hatch)."""
    return os.environ.get("COMFORT_IRL_COMPILED_UPDATE", "1") != "0" and available()


# --- the BLAS call

@intrinsic
def _sgemm(typingctx, fn, transa, transb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc):
    """Fortran ``sgemm_`` at address ``fn`` (column-major C ← α op(A) op(B) + β C): scalars are
    stored on the stack and passed by pointer, matrices are addresses (intp)."""
    sig = types.void(types.intp, types.intp, types.intp, types.intp, types.intp, types.intp, types.float32,
                     types.intp, types.intp, types.intp, types.intp, types.float32, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        i8, i64, f32 = ir.IntType(8), ir.IntType(64), ir.FloatType()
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

        def int_(v):  # a 64-bit cell (see the module's note on LP64 and ILP64)
            return cell(i64, builder.sext(v, i64) if v.type.width < 64 else v)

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

HEADER = 32
FIELDS = 10  # per layer: in, out, W offset, b offset (in flat), then workspace offsets ho, ht, g, sh, sg, (unused)
_IN, _OUT, _W, _B, _HO, _HT, _G, _SH, _SG = range(9)
# header: 0 B, 1 D, 2 A, 3 row width, 4-7 columns r, s', slot, 1 - done, 8 nA, 9 nC, 10 actor
# parameters, 11 all parameters, 12 zero, then the actor's batch: 13 mirror (1 or 2 MLP rows per
# state), 14 parts, 15 temporal, 16 spatial, 17 online actor rows, 18 target actor rows, and the
# workspace offsets (-1: none) of 19 X, 20 and 21 the online and target mirrored first layers, 22 U,
# 23 dQ/du; 24 where the mirror's permutation is in meta
_MIRROR, _PARTS, _TEMPORAL, _SPATIAL, _BA, _BT, _X, _WW, _WWT, _U, _GQ, _PERM = range(13, 25)


def layout(B: int, D: int, A: int, cols: dict[str, int], actor_sizes: list[int], critic_sizes: list[int],
           perm: list[int] | None = None, temporal: bool = False, spatial: bool = False) -> tuple[np.ndarray, int]:
    """The integer table ``fused_updates`` reads and the workspace length it needs.

    ``actor_sizes``/``critic_sizes``: layer widths including input and output, (D, ..., A) and
    (D + A, ..., 1). Parameters are laid out as in ``Learner.flat``: actor then critic, each
    layer's (out, in) weight row-major, then its bias. ``perm``: the mirror actor's observation
    permutation (None: no mirror); ``temporal``/``spatial``: the CAPS terms are on.

    The online actor runs once on a stacked batch X of ``parts`` B-row parts: s, then s'
    (temporal term), then s + σε (spatial term); without CAPS terms it reads s from the batch
    rows, and the target actor always reads s' there. With the mirror, the MLP's first layer is
    applied as one product with [W₀; W₀ M] (M s never materialised), so every state becomes two
    consecutive rows, f on s and on M s, through all layers.

    Workspace blocks (a layer's width times its rows, each on a 64-byte boundary) are shared where
    their lives do not overlap, so that the working set stays in L2 beside the sampled rows: the
    online actor's outputs (HO) live to the actor's backward pass, each in its own block; the
    online critic's live to the critic's backward pass, then its blocks take the critic's hidden
    outputs on (s, μ(s)) (SH); gradients with respect to layer outputs (G, and SG for the actor
    loss) alternate between two blocks, layer by layer, except the last hidden layer's, written
    over that layer's outputs where the next layer has one output, and the actor's output
    gradient, which has its own block (it is computed from SG of layer 0); target outputs (HT)
    alternate between two stretches of the first gradient block behind the critic's gradients."""
    nA, nC = len(actor_sizes) - 1, len(critic_sizes) - 1
    mirror = 2 if perm is not None else 1
    parts = 1 + int(temporal) + int(spatial)
    Ba, Bt = parts * B * mirror, B * mirror
    meta = np.zeros(HEADER + FIELDS * (nA + nC) + D, np.int64)
    meta[:12] = [B, D, A, cols["width"], cols["r"], cols["s2"], cols["slot"], cols["nd"], nA, nC, 0, 0]
    meta[12] = 0  # the kernel's zero (see _update)
    meta[_MIRROR:_BT + 1] = [mirror, parts, int(temporal), int(spatial), Ba, Bt]
    meta[_PERM] = HEADER + FIELDS * (nA + nC)
    if perm is not None:
        meta[meta[_PERM]:] = perm
    ws = 0

    def block(n: int) -> int:
        nonlocal ws
        off = ws
        ws += -(-n // 16) * 16
        return off

    widest = max(max(actor_sizes[1:]), max(critic_sizes[1:]))
    # the gradient of the last hidden layer takes that layer's outputs' block where the next
    # layer has one output (``_outer_mask_col_sum``); the others alternate between two blocks
    in_place = {"a": actor_sizes[-1] == 1, "c": critic_sizes[-1] == 1}
    need = [B * widest, B * widest]
    for i in range(nA - 1):
        if not (in_place["a"] and i == nA - 2):
            need[i % 2] = max(need[i % 2], Ba * widest)
    # the target passes' outputs live in grads[0] behind the critic's gradients (dead before
    # either is needed: the critic loss reads Q' before the critic's backward pass)
    need[0] = max(need[0], (B + 2 * Bt) * widest)
    grads = (block(need[0]), block(need[1]))
    target = (grads[0] + B * widest, grads[0] + (B + Bt) * widest)
    p = 0
    for net, sizes, base in (("a", actor_sizes, HEADER), ("c", critic_sizes, HEADER + FIELDS * nA)):
        n = len(sizes) - 1
        for i in range(n):
            k_in, k_out = sizes[i], sizes[i + 1]
            row = meta[base + FIELDS * i: base + FIELDS * (i + 1)]
            row[_IN], row[_OUT], row[_W], row[_B] = k_in, k_out, p, p + k_out * k_in
            p += k_out * k_in + k_out
            row[_HO], row[_HT], row[_G] = block((Ba if net == "a" else B) * k_out), target[i % 2], grads[i % 2]
            if in_place[net] and i == n - 2:
                row[_G] = row[_HO]
            if net == "a" and i == n - 1:
                row[_G] = block(Ba * k_out)
            if net == "c":
                row[_SH], row[_SG] = row[_HO], grads[i % 2]
        if net == "a":
            meta[10] = p  # parameters of the actor
    meta[11] = p
    stacked = Ba > B
    meta[_X] = block(parts * B * D) if parts > 1 else -1
    # [W₀; W₀ M] of the online and the target actor (the target's block later takes W₀'s gradient parts)
    meta[_WW] = block(2 * actor_sizes[1] * D) if perm is not None else -1
    meta[_WWT] = block(2 * actor_sizes[1] * D) if perm is not None else -1
    meta[_U] = block(parts * B * A) if stacked else -1
    meta[_GQ] = block(B * A) if stacked else -1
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
    absolute, |value| <= 1. Used for the hidden layers of tanh networks and the actor's output on
    a stacked batch (elsewhere the output tanh is libm's)."""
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
def _mask_col_sum(ws, go, ho, rows_n, n, grad, boff, relu):
    """The (rows_n, n) block at ws[go] ×= act'(z), from the activation's output h at ws[ho]
    (as ``_act_grad``), and grad[boff:boff + n] ← its column sums (as ``_col_sum``), in one pass."""
    g = _block(ws, go, rows_n, n)
    h = _block(ws, ho, rows_n, n)
    out = grad[boff:boff + n]
    for j in range(n):
        out[j] = _ZERO
    if relu:
        for i in range(rows_n):
            for j in range(n):
                gk = g[i, j]
                v = _ZERO if h[i, j] <= _ZERO else gk
                g[i, j] = v
                out[j] += v
    else:
        for i in range(rows_n):
            for j in range(n):
                v = g[i, j] * (_ONE - h[i, j] * h[i, j])
                g[i, j] = v
                out[j] += v


@_jit
def _outer_mask_col_sum(ws, gi, ho, rows_n, n, w, grad, boff, relu):
    """For a layer with one output: the gradient of its input g wᵀ ⊙ act'(z) (g the rows_n
    gradients at ws[gi], w its weight row: a product with K = 1, exact, as the BLAS gives it)
    over the activation outputs h at ws[ho] (in place: h is read once, where it is replaced),
    and grad[boff:boff + n] ← its column sums (as ``_col_sum``)."""
    gv = ws[gi:gi + rows_n]
    h = _block(ws, ho, rows_n, n)
    out = grad[boff:boff + n]
    for j in range(n):
        out[j] = _ZERO
    if relu:
        for i in range(rows_n):
            gi_ = gv[i]
            for j in range(n):
                v = _ZERO if h[i, j] <= _ZERO else gi_ * w[j]
                h[i, j] = v
                out[j] += v
    else:
        for i in range(rows_n):
            gi_ = gv[i]
            for j in range(n):
                hk = h[i, j]
                v = (gi_ * w[j]) * (_ONE - hk * hk)
                h[i, j] = v
                out[j] += v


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
    if grad_scale != 1.0 and weight_decay == 0.0:  # the division in the same pass
        for k in range(n):
            gk = g[k] / gs
            g[k] = gk
            mk = m[k] * b1 + gk * c1
            vk = v[k] * b2 + gk * gk * c2
            m[k] = mk
            v[k] = vk
            p[k] = p[k] - step_size * mk / (np.sqrt(vk) / bc2_sqrt + e)
        return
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
def _stack_inputs(meta, R, vec, noise, n0, ws):
    """The online actor's stacked input X (the parts s, s', s + σε) from the batch rows R, where
    the layout has one; ε is the (B, D) block of ``noise`` at n0."""
    if meta[_X] < 0:
        return
    B, D, c_s2 = meta[0], meta[1], meta[5]
    sigma = vec[:D]
    X = _block(ws, meta[_X], meta[_PARTS] * B, D)
    for b in range(B):
        for j in range(D):
            X[b, j] = R[b, j]
    q = 1
    if meta[_TEMPORAL]:
        for b in range(B):
            for j in range(D):
                X[q * B + b, j] = R[b, c_s2 + j]
        q += 1
    if meta[_SPATIAL]:
        eps = _block(noise, n0, B, D)
        for b in range(B):
            for j in range(D):
                X[q * B + b, j] = R[b, j] + sigma[j] * eps[b, j]


@_jit
def _mirror_first_layer(meta, flat, shift, vec, ws, off):
    """[W₀; W₀ M] into ws[off] from the actor's first-layer weights at flat[shift:]: the second
    half applied to s is W₀ applied to M s = sign · s[perm], (W₀ M)[o, j] = W₀[o, perm[j]] · sign[j]
    (sign[perm[j]] = sign[j]: M is an involution)."""
    D = meta[1]
    a0 = HEADER
    k = meta[a0 + _OUT]
    W = _block(flat, shift + meta[a0 + _W], k, D)
    WW = _block(ws, off, 2 * k, D)
    perm = meta[meta[_PERM]:meta[_PERM] + D]
    osign = vec[D:2 * D]
    for o in range(k):
        for j in range(D):
            WW[o, j] = W[o, j]
        for j in range(D):
            WW[k + o, j] = W[o, perm[j]] * osign[j]


@_jit
def _combine(out, r, j, mirror, hs):
    """The actor's pre-tanh output of state r from its MLP's output rows: f(s), or with the
    mirror ½ f(s) + ½ act_sign · f(M s) (rows 2r and 2r + 1; rounded as ``Learner.act``)."""
    if mirror == 2:
        return np.float32(0.5) * out[2 * r, j] + hs[j] * out[2 * r + 1, j]
    return out[r, j]


@_jit
def _actor_units(meta, R, vec, ws, out):
    """u = tanh(pre) of every part from the actor MLP's output rows ``out`` into U, part 0's
    (μ(s)) also over the batch's action columns."""
    B, D, A = meta[0], meta[1], meta[2]
    if meta[_U] < 0:
        for b in range(B):
            for j in range(A):
                R[b, D + j] = np.tanh(out[b, j])
        return
    n = meta[_PARTS] * B
    hs = vec[2 * D:2 * D + A]
    U = _block(ws, meta[_U], n, A)
    for r in range(n):
        for j in range(A):
            U[r, j] = _tanh_rational(_combine(out, r, j, meta[_MIRROR], hs))
    for b in range(B):
        for j in range(A):
            R[b, D + j] = U[b, j]


@_jit
def _actor_output_grad(meta, R, vec, ws, G, lam_t, lam_s):
    """dL/d(actor MLP output) for every row of the actor's batch into G, from dQ/du of the
    critic (G's first B rows, or the GQ block where the batch is stacked). L = −mean Q(s, u)
    + Σ λ mean ‖u − u′‖² over the CAPS partners u′ (d/du = 2λ(u − u′)/B, the opposite for u′),
    each through its tanh; with the mirror, ½ and ½ act_sign of a state's gradient go to its
    two rows."""
    B, D, A = meta[0], meta[1], meta[2]
    neg_inv_b, inv_b = np.float32(-1.0 / B), np.float32(1.0 / B)
    if meta[_U] < 0:
        for b in range(B):
            for j in range(A):
                u = R[b, D + j]
                G[b, j] = G[b, j] * (neg_inv_b + inv_b * u * u)  # × −(1 − u²)/B
        return
    parts, mirror = meta[_PARTS], meta[_MIRROR]
    U = _block(ws, meta[_U], parts * B, A)
    GQ = _block(ws, meta[_GQ], B, A)
    hs = vec[2 * D:2 * D + A]
    half = np.float32(0.5)
    lam = (np.float32(2.0 * lam_t / B), np.float32(2.0 * lam_s / B))
    first = 0 if meta[_TEMPORAL] else 1  # which λ part 1 has
    for b in range(B):
        for j in range(A):
            u = U[b, j]
            d = _ZERO
            for q in range(1, parts):
                r = q * B + b
                u_o = U[r, j]
                dq = lam[first + q - 1] * (u - u_o)
                g = -dq * (_ONE - u_o * u_o)
                d += dq
                if mirror == 2:
                    G[2 * r, j] = half * g
                    G[2 * r + 1, j] = hs[j] * g
                else:
                    G[r, j] = g
            g = GQ[b, j] * (neg_inv_b + inv_b * u * u) + d * (_ONE - u * u)
            if mirror == 2:
                G[2 * b, j] = half * g
                G[2 * b + 1, j] = hs[j] * g
            else:
                G[b, j] = g


@_jit
def _update(fn, flat, grad, ma, va, mc, vc, step_a, step_c, rows, r0, ws, meta, hp, vec, noise):
    B, D, A, Wr = meta[0], meta[1], meta[2], meta[3]
    c_r, c_s2, c_slot, c_nd = meta[4], meta[5], meta[6], meta[7]
    nA, nC, n_actor, P = meta[8], meta[9], meta[10], meta[11]
    mirror, Ba, Bt = meta[_MIRROR], meta[_BA], meta[_BT]
    gamma, tau, lr_a, lr_c, beta1, beta2, eps, wd_c, clip, act_code, lam_t, lam_s = (
        hp[0], hp[1], hp[2], hp[3], hp[4], hp[5], hp[6], hp[7], hp[8], hp[9], hp[10], hp[11])
    relu = act_code == 1.0
    act = 1 if relu else 2
    # z = 0, read from memory: a constant integer argument would make Numba compile the callee
    # once per value (seconds of first-use compile time, nothing at run time)
    z = meta[12]
    one = z + 1
    a0 = z + HEADER
    c0 = a0 + FIELDS * nA
    ho, ht, sh = z + _HO, z + _HT, z + _SH
    wp = _ptr(flat, z)  # online weights; targets at + 4 P bytes
    tp = _ptr(flat, P)
    rp = _ptr(rows, r0 * Wr)
    R = _block(rows, r0 * Wr, B, Wr)  # this update's batch rows

    # actor on s (and the CAPS partners) and actor target on s'; with the mirror, the first
    # layers as [W₀; W₀ M] (so every state gives two rows)
    _stack_inputs(meta, R, vec, noise, r0 * D, ws)
    xa, lda = (_ptr(ws, meta[_X]), D) if meta[_X] >= 0 else (rp, Wr)
    wa0, wt0 = wp + 4 * meta[a0 + _W], tp + 4 * meta[a0 + _W]
    if mirror == 2:
        _mirror_first_layer(meta, flat, z, vec, ws, meta[_WW])
        _mirror_first_layer(meta, flat, P, vec, ws, meta[_WWT])
        wa0, wt0 = _ptr(ws, meta[_WW]), _ptr(ws, meta[_WWT])
    _forward(fn, meta, a0, nA, xa, lda, wp, wa0, mirror, flat, z, ws, ho, act, z, Ba)
    _forward(fn, meta, a0, nA, rp + 4 * c_s2, Wr, tp, wt0, mirror, flat, P, ws, ht, act, z, Bt)
    last_a = a0 + FIELDS * (nA - 1)
    pre_o, pre_t = meta[last_a + _HO], meta[last_a + _HT]
    pt = _block(ws, pre_t, Bt, A)
    hs = vec[2 * D:2 * D + A]
    for b in range(B):  # μ'(s') into the slot after s'
        for j in range(A):
            if mirror == 2:
                R[b, c_slot + j] = _tanh_rational(_combine(pt, b, j, mirror, hs))
            else:
                R[b, c_slot + j] = np.tanh(pt[b, j])

    # critic on (s, a) and critic target on (s', μ'(s')): the windows at columns 0 and s'
    c00 = c0 + _W
    _forward(fn, meta, c0, nC, rp, Wr, wp, wp + 4 * meta[c00], one, flat, z, ws, ho, act, z, B)
    _forward(fn, meta, c0, nC, rp + 4 * c_s2, Wr, tp, tp + 4 * meta[c00], one, flat, P, ws, ht, act, z, B)

    # critic loss: (B/2) d mean((q − y)²)/dq = q − y, y = r + γ (1 − done) Q'(s', μ'(s'))
    last_c = c0 + FIELDS * (nC - 1)
    q, q2, g = meta[last_c + _HO], meta[last_c + _HT], meta[last_c + _G]
    gam = np.float32(gamma)
    qv, q2v, gv = ws[q:q + B], ws[q2:q2 + B], ws[g:g + B]
    for b in range(B):
        gv[b] = qv[b] - (R[b, c_r] + gam * R[b, c_nd] * q2v[b])
    _backward(fn, meta, c0, nC, rp, Wr, flat, ws, grad, relu, B, one, vec)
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

    # actor loss −mean Q(s, μ(s)) (+ the CAPS terms) with the updated critic: μ(s) over a, the
    # critic's hidden layers on (s, μ(s))
    _actor_units(meta, R, vec, ws, _block(ws, pre_o, Ba, A))
    _forward(fn, meta, c0, nC - 1, rp, Wr, wp, wp + 4 * meta[c00], one, flat, z, ws, sh, act, act, B)
    # dQ/d(last hidden) is the last weight row; through the hidden layers to the action columns
    row = c0 + FIELDS * (nC - 2)
    H = meta[row + _OUT]
    sg, sh, wl = meta[row + _SG], meta[row + _SH], meta[last_c + _W]
    sgv, shv, wlv = _block(ws, sg, B, H), _block(ws, sh, B, H), flat[wl:wl + H]
    if relu:  # the last weight row, times act'(z) (as ``_act_grad``), in one pass
        for b in range(B):
            for j in range(H):
                wj = wlv[j]
                sgv[b, j] = _ZERO if shv[b, j] <= _ZERO else wj
    else:
        for b in range(B):
            for j in range(H):
                hk = shv[b, j]
                sgv[b, j] = wlv[j] * (_ONE - hk * hk)
    for i in range(nC - 2, 0, -1):
        row = c0 + FIELDS * i
        prev = row - FIELDS
        k_in, k_out = meta[row + _IN], meta[row + _OUT]
        _mm_nn(fn, B, k_in, k_out, _ptr(ws, meta[row + _SG]), k_out, wp + 4 * meta[row + _W], k_in,
               _ptr(ws, meta[prev + _SG]), k_in)
        _act_grad(ws, meta[prev + _SG], meta[prev + _SH], B * k_in, relu)
    H0 = meta[c0 + _OUT]
    gpre = meta[last_a + _G]
    gq = meta[_GQ] if meta[_GQ] >= 0 else gpre
    _mm_nn(fn, B, A, H0, _ptr(ws, meta[c0 + _SG]), H0, wp + 4 * (meta[c00] + D), D + A, _ptr(ws, gq), A)
    _actor_output_grad(meta, R, vec, ws, _block(ws, gpre, Ba, A), lam_t, lam_s)
    _backward(fn, meta, a0, nA, xa, lda, flat, ws, grad, relu, Ba, mirror, vec)
    if clip > 0.0:
        _clip(grad, z, n_actor, clip)
    _adam(flat, z, grad, ma, va, np.float64(step_a[0]), lr_a, beta1, beta2, eps, 0.0, 1.0)
    _lerp(flat, P, tau)


@_jit
def _forward(fn, meta, first, n, x0, ld0, wp, w0, m0, flat, shift, ws, slot, act, act_last, B):
    """Layers 0 .. n − 1 of the MLP whose meta rows start at ``first``, on x0 (B / m0 rows, row
    stride ld0): layer 0's weights at address w0, m0 of its weight matrices stacked (m0 = 2:
    [W₀; W₀ M], each input row giving two consecutive rows of B), the others' from address wp
    onwards (the online or the target row of flat), biases at flat[shift + offset]; layer i
    writes the block at ws[meta[row + slot]], activated with ``act`` (0: none, 1: ReLU, 2:
    tanh), the last of the n with ``act_last``."""
    for i in range(n):
        row = first + FIELDS * i
        k_in, k_out = meta[row + _IN], meta[row + _OUT]
        out = meta[row + slot]
        if i == 0:
            _mm_nt(fn, B // m0, m0 * k_out, k_in, x0, ld0, w0, k_in, _ptr(ws, out), m0 * k_out)
        else:
            _mm_nt(fn, B, k_out, k_in, _ptr(ws, meta[row - FIELDS + slot]), k_in, wp + 4 * meta[row + _W], k_in,
                   _ptr(ws, out), k_out)
        _bias_act(ws, out, B, k_out, flat, shift + meta[row + _B], act if i < n - 1 else act_last)


@_jit
def _backward(fn, meta, first, n, x0, ld0, flat, ws, grad, relu, B, m0, vec):
    """Weight and bias gradients of the online MLP whose layers start at meta row ``first`` into
    grad (at the layers' parameter offsets): ws[g] of the last layer holds dL/d(output) on
    entry; layer i's input is x0 (B / m0 rows, row stride ld0) for i = 0, else its output ws[ho]
    of layer i − 1. m0 = 2: layer 0 ran as [W₀; W₀ M] (``_forward``), whose gradient is folded
    back onto W₀ through a block of the workspace."""
    wp = _ptr(flat, meta[12])
    last = first + FIELDS * (n - 1)
    _col_sum(ws, meta[last + _G], B, meta[last + _OUT], grad, meta[last + _B])
    for i in range(n - 1, 0, -1):
        row = first + FIELDS * i
        prev = row - FIELDS
        k_in, k_out = meta[row + _IN], meta[row + _OUT]
        g, gp, hp = meta[row + _G], meta[prev + _G], meta[prev + _HO]
        _mm_tn(fn, k_out, k_in, B, _ptr(ws, g), k_out, _ptr(ws, hp), k_in, _ptr(grad, meta[row + _W]), k_in)
        if gp == hp:  # the layout's choice where this layer has one output
            w = flat[meta[row + _W]:meta[row + _W] + k_in]
            _outer_mask_col_sum(ws, g, hp, B, k_in, w, grad, meta[prev + _B], relu)
        else:
            _mm_nn(fn, B, k_in, k_out, _ptr(ws, g), k_out, wp + 4 * meta[row + _W], k_in, _ptr(ws, gp), k_in)
            _mask_col_sum(ws, gp, hp, B, k_in, grad, meta[prev + _B], relu)
    k_in, k_out, g = meta[first + _IN], meta[first + _OUT], meta[first + _G]
    if m0 == 1:
        _mm_tn(fn, k_out, k_in, B, _ptr(ws, g), k_out, x0, ld0, _ptr(grad, meta[first + _W]), k_in)
        return
    # the gradient of [W₀; W₀ M], transposed (k_in, 2 k_out: the faster product at these shapes),
    # then W₀'s: dW₀[o, i] = Tᵀ[i, o] + Tᵀ[perm[i], k + o] · sign[i]
    t = meta[_WWT]
    _mm_tn(fn, k_in, 2 * k_out, B // 2, x0, ld0, _ptr(ws, g), 2 * k_out, _ptr(ws, t), 2 * k_out)
    Tt = _block(ws, t, k_in, 2 * k_out)
    dW = _block(grad, meta[first + _W], k_out, k_in)
    perm = meta[meta[_PERM]:meta[_PERM] + k_in]
    osign = vec[k_in:2 * k_in]
    for o in range(k_out):
        for i in range(k_in):
            dW[o, i] = Tt[i, o] + Tt[perm[i], k_out + o] * osign[i]


@_jit
def fused_updates(fn, flat, grad, ma, va, mc, vc, step_a, step_c, rows, count, ws, meta, hp, vec, noise):
    """``count`` DDPG updates, one after the other, update k on rows k·B .. (k + 1)·B − 1 of
    ``rows`` (the replay layout; their action and slot columns are overwritten), each followed by
    the soft target update. ``flat`` is ``Learner.flat`` as one row (online then targets),
    ``grad`` the gradient buffer, ``ma``/``va``, ``mc``/``vc`` the Adam moments of actor and
    critic, ``step_*`` their step counters, ``meta`` from ``layout``, ``hp`` the hyperparameters
    (γ, τ, actor lr, critic lr, β₁, β₂, ε, critic weight decay, grad clip, 1 for ReLU / 2 tanh,
    λ_T, λ_S), ``vec`` the spatial σ per feature, the mirror's observation signs (D each) and
    ½ its action signs (A), ``noise`` the spatial term's N(0, 1) draws, B rows of D per update."""
    for k in range(count):
        _update(fn, flat, grad, ma, va, mc, vc, step_a, step_c, rows, k * meta[0], ws, meta, hp, vec, noise)
