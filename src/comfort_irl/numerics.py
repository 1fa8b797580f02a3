"""Pinned numerical code paths: the same seed gives the same bits on any x86-64-v3 (AVX2) CPU.

NumPy, OpenBLAS, MKL (inside torch), torch's own kernels and Numba each pick a code path for the
CPU they find: on an AVX-512 machine other instructions, other rounding, other trained policies.
``portable`` mode (the default) pins every one of them to its AVX2 path, which every x86-64-v3
CPU, Intel or AMD, runs the same way:

===================  ===========================================  ==========================
library              pin                                          read when
===================  ===========================================  ==========================
MKL (torch's BLAS)   ``MKL_CBWR=COMPATIBLE`` (conditional         first BLAS call
                     numerical reproducibility: the one branch
                     MKL runs alike on Intel and AMD; ``AVX2``
                     is ignored on AMD)
DDPG's update        NumPy's OpenBLAS (pinned as below) instead   first update
                     of MKL (``agents._numba_update``)
OpenBLAS (NumPy's)   ``OPENBLAS_CORETYPE=Haswell``                NumPy import
NumPy's own SIMD     ``NPY_DISABLE_CPU_FEATURES`` = the AVX-512   NumPy import
                     dispatch targets
torch (ATen)         ``ATEN_CPU_CAPABILITY=avx2``                 first kernel
oneDNN               ``ONEDNN_MAX_CPU_ISA=AVX2``                  first primitive
Numba (LLVM)         ``NUMBA_CPU_NAME=x86-64-v4`` and its feature  Numba import
                     list on a CPU with AVX-512 (F, BW, CD, DQ,
                     VL), ``x86-64-v3`` elsewhere; the simulator
                     compiled without FMA contraction or
                     reciprocal estimates (``sim.jit``)
===================  ===========================================  ==========================

Numba is the one library whose vector width portable mode does not fix: in portable mode the
simulator's compiled code does only correctly rounded IEEE operations (no FMA contraction, no
approximate reciprocal, no reassociation), so each lane of a 512-bit vector computes what a
256-bit one does, and the widest path the CPU has gives the same bits (measured: docs/decisions.md,
"Portable numerics at the CPU's vector width (issue 33)"). Before, every CPU ran the 256-bit path,
which cost the simulator half its speed on AVX-512 machines.

The same bits need the same library versions too: ``make setup`` installs the ones in
``constraints.txt`` (NumPy, with the OpenBLAS it bundles, Numba, llvmlite; torch is pinned in
``pyproject.toml``), and ``state()["versions"]`` records them beside a run's results.

Thread counts are pinned where they are set today (one torch/MKL thread per trainer; the
simulator's parallel kernels give the same bits for any thread count); portable mode adds
``OPENBLAS_NUM_THREADS=1``. ``native`` mode leaves every library to its own choice (faster on
some machines, not comparable across them).

The switch is the environment variable ``COMFORT_IRL_NUMERICS`` (``portable`` | ``native``),
read when ``comfort_irl`` is first imported, because the libraries read their variables when
they load; the pipeline's ``[numerics] mode`` records it in a run, and the command line
restarts itself in the mode a run's configuration asks for (``cli.options.numerics_for``). A variable the
user has set already is left as it is and reported (``state()["overridden"]``). Libraries
imported before ``comfort_irl`` (NumPy, say) keep what they chose; ``state()`` says so.
"""

from __future__ import annotations

import os
import platform
import sys
from typing import Any

__all__ = ["ENV_VAR", "MODES", "PINS", "apply", "applied_mode", "HOST_PINS", "numba_target", "pin_values", "environment", "requested_mode", "state", "machine", "versions", "cpu_model", "NumericsError"]

ENV_VAR = "COMFORT_IRL_NUMERICS"
MODES = ("portable", "native")

# x86-64-v3's features as LLVM names them: the code Numba emits for "haswell" and nothing more.
_NUMBA_V3_FEATURES = ("+64bit,+avx,+avx2,+bmi,+bmi2,+cmov,+cx16,+cx8,+f16c,+fma,+fxsr,+lzcnt,+mmx,+movbe,"
                      "+popcnt,+sahf,+sse,+sse2,+sse3,+sse4.1,+sse4.2,+ssse3,+xsave")

# x86-64-v4 (AVX-512 F, BW, CD, DQ, VL) on top; -prefer-256-bit lets LLVM use the full width (its
# default tuning stops at 256 bits), which changes how loops are split into vectors, not what a lane computes.
_NUMBA_V4_FEATURES = _NUMBA_V3_FEATURES + ",+avx512f,+avx512bw,+avx512cd,+avx512dq,+avx512vl,-prefer-256-bit"
_V4_NEEDS = ("+avx512f", "+avx512bw", "+avx512cd", "+avx512dq", "+avx512vl")


def numba_target() -> tuple[str, str]:
    """Numba's (CPU name, feature list) in portable mode: x86-64-v4 where this CPU (and its OS)
    runs AVX-512, else x86-64-v3. Read through LLVM's CPUID probe, not /proc/cpuinfo, so an
    emulated CPU (``qemu-x86_64 -cpu Haswell``) gets the path it can run."""
    try:
        import llvmlite.binding as llvm  # llvmlite reads no NUMBA_* variable

        llvm.initialize_native_target()
        host = set(llvm.get_host_cpu_features().flatten().split(","))
    except (ImportError, RuntimeError):
        host = set()
    return ("x86-64-v4", _NUMBA_V4_FEATURES) if all(f in host for f in _V4_NEEDS) else ("x86-64-v3", _NUMBA_V3_FEATURES)


# variable -> (value, the library module whose import reads it, or None: read later, at first use)
PINS: dict[str, tuple[str, str | None]] = {
    "MKL_CBWR": ("COMPATIBLE", None),
    "OPENBLAS_CORETYPE": ("Haswell", "numpy"),
    "OPENBLAS_NUM_THREADS": ("1", "numpy"),
    "NPY_DISABLE_CPU_FEATURES": ("X86_V4 AVX512_ICL AVX512_SPR", "numpy"),
    "ATEN_CPU_CAPABILITY": ("avx2", None),
    "ONEDNN_MAX_CPU_ISA": ("AVX2", None),
    "NUMBA_CPU_NAME": ("x86-64-v3", "numba"),  # or x86-64-v4: numba_target(), per host
    "NUMBA_CPU_FEATURES": (_NUMBA_V3_FEATURES, "numba"),
}
# Pins whose value is this host's (numba_target): not passed to a worker on another node, which picks its own.
HOST_PINS = ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES")


def pin_values() -> dict[str, str]:
    """Each pin's value on this host (the Numba pair from ``numba_target``)."""
    name, features = numba_target()
    return {**{var: value for var, (value, _) in PINS.items()}, "NUMBA_CPU_NAME": name, "NUMBA_CPU_FEATURES": features}

_applied: dict[str, Any] = {}


class NumericsError(ValueError):
    """A numerics mode that is not one of MODES, or one this process can no longer switch to."""


def _mode_from(value: str | None, source: str) -> str:
    mode = (value or "portable").strip().lower()
    if mode not in MODES:
        raise NumericsError(f"{source} = {value!r}: expected one of {' | '.join(MODES)}")
    return mode


def apply(mode: str | None = None) -> str:
    """Pin (portable) or leave (native) the libraries' code paths; the first call wins, later
    calls return the mode it applied. ``mode`` None: ``$COMFORT_IRL_NUMERICS``, default portable."""
    if _applied:
        return _applied["mode"]
    requested = os.environ.get(ENV_VAR)
    mode = _mode_from(mode if mode is not None else requested, ENV_VAR)
    late, overridden = [], {}
    if mode == "portable":
        values = pin_values()
        for var, (_, reader) in PINS.items():
            value = values[var]
            if var in os.environ and os.environ[var] != value:
                overridden[var] = os.environ[var]
                continue
            os.environ[var] = value
            if reader is not None and reader in sys.modules:
                late.append(f"{var} ({reader} was imported before comfort_irl)")
    os.environ[ENV_VAR] = mode  # worker processes (spawned, Ray) start in the same mode
    _applied.update(mode=mode, late=late, overridden=overridden, requested=requested)
    return mode


def environment() -> dict[str, str]:
    """The variables a worker process on another node needs to start in this process's mode
    (local workers inherit them; Ray passes them as the task's ``runtime_env``)."""
    mode = apply()
    pins = {var: os.environ[var] for var in PINS if var in os.environ and var not in HOST_PINS} if mode == "portable" else {}
    return {ENV_VAR: mode, **pins}


def applied_mode() -> str | None:
    """The mode this process applied (None before ``apply``)."""
    return _applied.get("mode")


def requested_mode() -> str | None:
    """``$COMFORT_IRL_NUMERICS`` as it was before ``apply`` (None: unset); a run's default."""
    value = _applied.get("requested")
    return _mode_from(value, ENV_VAR) if value else None


def cpu_model() -> str:
    """The CPU's model name with its vendor, family and model numbers (``/proc/cpuinfo``; a
    virtual machine's name alone, e.g. "AMD EPYC", does not tell Zen 3 from Zen 5)."""
    info: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if not line.strip():
                    break  # the first processor's block is enough
                key, _, value = line.partition(":")
                info[key.strip()] = value.strip()
    except OSError:
        pass
    name = info.get("model name") or platform.processor() or platform.machine() or "unknown"
    ids = ", ".join(f"{k} {info[k]}" for k in ("vendor_id", "cpu family", "model") if k in info)
    return f"{name} ({ids})" if ids else name


def _isa() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            flags = next((ln.split(":", 1)[1].split() for ln in fh if ln.startswith("flags")), [])
    except OSError:
        return "unknown"
    return "avx512" if "avx512f" in flags else "avx2" if "avx2" in flags else "pre-avx2"


def versions() -> dict[str, str | None]:
    """The versions of the numerical libraries (None: not installed); part of what a digest needs."""
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {}
    for pkg in ("numpy", "torch", "numba", "llvmlite"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


def machine() -> dict[str, Any]:
    """What a stage's numbers depend on beyond seed and configuration: the CPU, the mode, whether
    the pins held, the libraries' versions (each stage records it in the run's manifest)."""
    st = state()
    return {k: st[k] for k in ("cpu_model", "mode", "portable", "versions")}


def state() -> dict[str, Any]:
    """What this process runs with: mode, whether every pin took effect, the CPU; for results."""
    mode = _applied.get("mode") or apply()
    pinned = mode == "portable" and not _applied["late"] and not _applied["overridden"]
    return {"mode": mode, "pinned": pinned, "cpu_model": cpu_model(), "cpu_isa": _isa(),
            "machine": platform.machine(), "late": list(_applied["late"]), "overridden": dict(_applied["overridden"]),
            "versions": versions(), "portable": pinned and platform.machine() in ("x86_64", "AMD64") and _isa() in ("avx2", "avx512")}
