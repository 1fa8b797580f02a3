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

__all__ = ["CACHE", "FASTMATH", "cache_dir", "jit", "jit_inline", "jit_par"]


def cache_dir(mode: str) -> Path:
    """Where this numerics mode's compiled code is cached: a directory per mode, under
    NUMBA_CACHE_DIR if set, else beside the sources. Numba keys a cached function on its
    signature, source and CPU (name and features), not on its fastmath flags, so the two modes
    share an entry wherever they compile for the same CPU name (native mode with Numba's pins
    forced to x86-64-v3, as the speed guard does), and one mode then ran the other's code: the
    portable bits test failed on FMA-contracted native code taken from the cache."""
    env_dir = os.environ.get("NUMBA_CACHE_DIR")
    base = Path(env_dir) if env_dir else Path(__file__).parent / "__pycache__"
    return base / f"comfort_irl-sim-{mode}"


def _invalidate_stale_cache(root: Path) -> None:
    """Drop this mode's cache when any ``sim/*.py`` source changed.

    Numba keys a cached function on the timestamp of the file it is defined in only; the env's
    fused step (env.py) inlines the physics (physics.py), sensors and episode rule, so editing
    one of those alone would keep the old code running from the cache. A hash of all sim sources, stored beside the cache,
    catches that: when it differs, every ``*.nbi``/``*.nbc`` file under ``root`` is removed.
    """
    here = Path(__file__).parent
    digest = hashlib.sha256()
    for src in sorted(here.glob("*.py")):
        digest.update(src.name.encode() + b"\0" + src.read_bytes())
    want = digest.hexdigest()
    stamp = root / "comfort_irl_sim_sources.sha256"
    try:
        if stamp.exists() and stamp.read_text().strip() == want:
            return
        root.mkdir(parents=True, exist_ok=True)
        for f in [*root.rglob("*.nbi"), *root.rglob("*.nbc")]:
            f.unlink(missing_ok=True)
        tmp = stamp.with_name(f".{stamp.name}.{os.getpid()}.tmp")
        tmp.write_text(want + "\n")
        os.replace(tmp, stamp)
    except OSError:
        pass  # an unwritable cache is handled by numba_cache_ok (no caching)


_MODE = apply_numerics()
CACHE = numba_cache_ok(__file__)
if CACHE:
    # every cache=True function decorated after this import (the simulator's, the controller's,
    # DDPG's compiled update) is cached in this mode's own directory
    numba.config.CACHE_DIR = str(cache_dir(_MODE))
    _invalidate_stale_cache(cache_dir(_MODE))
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
FASTMATH = {"nnan", "ninf", "nsz"} if _MODE == "portable" else {"nnan", "ninf", "nsz", "contract", "afn"}
jit = numba.njit(cache=CACHE, fastmath=FASTMATH, error_model="numpy")
jit_inline = numba.njit(cache=CACHE, fastmath=FASTMATH, error_model="numpy", inline="always")
jit_par = numba.njit(cache=CACHE, fastmath=FASTMATH, error_model="numpy", parallel=True)
