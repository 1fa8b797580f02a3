"""Numba set-up shared by every compiled function of the simulator (import it before compiling).

``@jit`` is ``njit(cache=CACHE, fastmath=FASTMATH, error_model="numpy")``; ``jit_inline`` the
same, inlined into its callers; ``jit_par`` the same with ``parallel=True``. Inside a block of
cars the innermost loops run over cars so LLVM vectorises them, which takes
``error_model="numpy"`` (no division checks), unsigned loop indices (no negative-index
wraparound), polynomial atan/sin (float32 for the magic formula) and raised alias-check limits.
No reassociation or approximate reciprocal is allowed, so a car gets bit-identical numbers alone
or in any batch; in portable mode no FMA contraction either, so any vector width gives the same
bits (``FASTMATH`` below). If the
Numba cache directory is not writable the kernel compiles without caching (``CACHE`` False).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import llvmlite.binding as llvm
import numba

from ..io import numba_cache_ok
from ..numerics import apply as apply_numerics

__all__ = ["CACHE", "FASTMATH", "jit", "jit_inline", "jit_par"]


def _invalidate_stale_cache() -> None:
    """Drop Numba's cache of this package when any ``sim/*.py`` source changed.

    Numba keys a cached function on the timestamp of the file it is defined in only; the env's
    fused step (env.py) inlines the physics (physics.py), sensors and episode rule, so editing
    one of those alone would keep the old code running from the cache. A hash of all sim sources, stored beside the cache,
    catches that: when it differs, this package's ``*.nbi``/``*.nbc`` files are removed.
    """
    here = Path(__file__).parent
    digest = hashlib.sha256()
    for src in sorted(here.glob("*.py")):
        digest.update(src.name.encode() + b"\0" + src.read_bytes())
    want = digest.hexdigest()
    env_dir = os.environ.get("NUMBA_CACHE_DIR")
    roots = [Path(env_dir)] if env_dir else [here / "__pycache__"]
    stamp = roots[0] / "comfort_irl_sim_sources.sha256"
    try:
        if stamp.exists() and stamp.read_text().strip() == want:
            return
        for root in roots:
            for f in [*root.rglob("*.nbi"), *root.rglob("*.nbc")]:
                if env_dir is None or "comfort_irl" in str(f):
                    f.unlink(missing_ok=True)
        tmp = stamp.with_name(f".{stamp.name}.{os.getpid()}.tmp")
        tmp.write_text(want + "\n")
        os.replace(tmp, stamp)
    except OSError:
        pass  # an unwritable cache is handled by numba_cache_ok (no caching)




CACHE = numba_cache_ok(__file__)
if CACHE:
    _invalidate_stale_cache()
# The parallel drivers are short calls (a few ms) made thousands of times: Numba's "workqueue"
# layer starts them cheaply, its OpenMP layer measured far slower here. An explicit NUMBA_THREADING_LAYER still wins.
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"


def _prefer_wide_vectors() -> None:
    """On AVX-512 hosts let LLVM use 512-bit vectors (its default tuning stops at 256 bits):
    measured 20 % less time per physics substep here. Only the vector width changes, never the
    arithmetic. Applies to code compiled after this import; an explicit NUMBA_CPU_FEATURES wins."""
    if os.environ.get("NUMBA_CPU_FEATURES") or numba.config.CPU_FEATURES:
        return
    try:
        llvm.initialize_native_target()
        features = llvm.get_host_cpu_features().flatten()
    except RuntimeError:
        return
    if "+avx512f" in features.split(","):
        numba.config.CPU_FEATURES = features + ",-prefer-256-bit"


_prefer_wide_vectors()
# The physics loop reads and writes ~25 state rows per car; LLVM's default limits on runtime
# alias checks (8 pointer pairs) would leave it scalar. Raising them only changes how loops are
# vectorised (measured: see benchmarks/sim_throughput.py), not what they compute.
for _opt in ("-runtime-memory-check-threshold=4096", "-memory-check-merge-threshold=4096",
             "-vectorize-memory-check-threshold=4096"):
    llvm.set_option("", _opt)
# No reassociation and no approximate reciprocal (``arcp`` had LLVM divide in a vector body by
# rcpps and a Newton step, in the scalar remainder exactly: a sliding car got other bits alone than
# in a batch, and rcpps rounds differently on Intel, AMD and AVX-512): the scalar remainder and the
# vector body of a loop then round alike, so a car gives the same numbers alone (single env) and in a
# batch (vector env). Portable mode gives up FMA contraction and approximate functions too: LLVM
# fuses a*b+c differently for 256- and 512-bit vectors, so only exact IEEE operations let every CPU
# run its widest vectors (numerics.numba_target) and still get the same bits.
FASTMATH = {"nnan", "ninf", "nsz"} if apply_numerics() == "portable" else {"nnan", "ninf", "nsz", "contract", "afn"}
jit = numba.njit(cache=CACHE, fastmath=FASTMATH, error_model="numpy")
jit_inline = numba.njit(cache=CACHE, fastmath=FASTMATH, error_model="numpy", inline="always")
jit_par = numba.njit(cache=CACHE, fastmath=FASTMATH, error_model="numpy", parallel=True)
