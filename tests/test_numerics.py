"""Portable numerics: each library's pin takes effect in a fresh process, native leaves them, a
variable the user set is kept and reported, and a run asks for its own mode."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from comfort_irl import numerics
from comfort_irl.pipeline.config import load_pipeline_config, save_run_config
from comfort_irl.jobs.manifest import stage_key
from comfort_irl.pipeline.stages import pipeline_stages

PROBE = """
import json, os, sys
FIRST = os.environ.pop("PROBE_IMPORT_FIRST", "")
if FIRST:
    __import__(FIRST)
import comfort_irl, comfort_irl.numerics as n
import numba, numpy, torch
from numpy._core import _multiarray_umath as m
print(json.dumps({"state": n.state(), "numba_cpu": numba.config.CPU_NAME, "numba_features": numba.config.CPU_FEATURES,
                  "torch": torch.backends.cpu.get_cpu_capability(), "numpy_v4": bool(m.__cpu_features__.get("X86_V4")),
                  "env": {k: os.environ.get(k) for k in n.PINS}}))
"""


def _probe(**env: str) -> dict:
    clean = {k: v for k, v in os.environ.items() if k not in numerics.PINS and k != numerics.ENV_VAR}
    out = subprocess.run([sys.executable, "-c", PROBE], env={**clean, **env}, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_portable_is_the_default_and_pins_every_library():
    got = _probe()
    assert got["state"]["mode"] == "portable" and got["state"]["pinned"] and not got["state"]["late"]
    assert got["env"] == numerics.pin_values()
    name, features = numerics.numba_target()  # the widest of x86-64-v3 / v4 this CPU runs
    assert got["numba_cpu"] == name and got["numba_features"] == features and "+avx2" in features
    assert ("+avx512f" in features) == (name == "x86-64-v4")
    assert got["torch"] == "AVX2" and got["numpy_v4"] is False  # whatever this CPU offers beyond AVX2


def test_native_leaves_each_library_its_own_choice():
    got = _probe(COMFORT_IRL_NUMERICS="native")
    assert got["state"]["mode"] == "native" and not got["state"]["pinned"] and not got["state"]["portable"]
    assert all(v is None for v in got["env"].values()) and got["numba_cpu"] is None


def test_a_variable_the_user_set_is_kept_and_reported():
    got = _probe(MKL_CBWR="AVX2")
    assert got["env"]["MKL_CBWR"] == "AVX2" and got["state"]["overridden"] == {"MKL_CBWR": "AVX2"}
    assert not got["state"]["pinned"]


def test_numpy_imported_first_is_reported_as_not_pinned():
    got = _probe(PROBE_IMPORT_FIRST="numpy")
    assert not got["state"]["pinned"] and any("NPY_DISABLE_CPU_FEATURES" in x for x in got["state"]["late"])


def test_a_bad_mode_is_one_error_line_from_the_command():
    exe = os.path.join(os.path.dirname(sys.executable), "comfort-irl")
    out = subprocess.run([exe, "config"], env={**os.environ, "COMFORT_IRL_NUMERICS": "fast"}, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2
    assert out.stderr.strip() == "comfort-irl: error: COMFORT_IRL_NUMERICS = 'fast': expected one of portable | native"


def test_every_stage_key_covers_the_mode():
    portable = load_pipeline_config("quick")
    native = load_pipeline_config("quick", overrides=["numerics.mode=native"])
    a, b = ({s.name: stage_key(s.config, []) for s in pipeline_stages(c, progress=False)} for c in (portable, native))
    assert set(a) == set(b) and all(a[k] != b[k] for k in a)


def test_a_run_in_the_other_mode_restarts_the_command_in_it(tmp_path):
    """The command re-executes itself with the run's mode (it then gets as far as the stage check);
    called in-process, where it cannot, it refuses with one line naming the variable."""
    from comfort_irl.cli import main

    run = tmp_path / "run"
    run.mkdir()
    other = "native" if numerics.applied_mode() == "portable" else "portable"
    save_run_config(run, load_pipeline_config("quick", overrides=[f"numerics.mode={other}"]))
    exe = os.path.join(os.path.dirname(sys.executable), "comfort-irl")
    out = subprocess.run([exe, "analyse", "--run", str(run)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "numerics" not in out.stderr and "train-experts" in out.stderr, out.stderr
    assert json.loads((run / "config.json").read_text())["numerics"]["mode"] == other


@pytest.mark.parametrize("command", [["analyse"], ["sweep", "--grid", "g.toml"], ["transfer", "--track", "arc"]])
def test_in_process_a_run_in_the_other_mode_is_refused(tmp_path, capsys, command):
    """Every command that trains or judges in a run's directory (the stages, sweep, transfer)
    runs in the run's numerics; in-process, where it cannot restart, it refuses with one line."""
    from comfort_irl.cli import main

    run = tmp_path / "run"
    run.mkdir()
    other = "native" if numerics.applied_mode() == "portable" else "portable"
    save_run_config(run, load_pipeline_config("quick", overrides=[f"numerics.mode={other}"]))
    assert main([command[0], "--run", str(run), *command[1:]]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"COMFORT_IRL_NUMERICS={other}" in err, err


def test_the_variable_is_a_new_runs_default_below_set(monkeypatch):
    monkeypatch.setitem(numerics._applied, "requested", "native")
    assert load_pipeline_config("quick").numerics.mode == "native"
    assert load_pipeline_config("quick", overrides=["numerics.mode=portable"]).numerics.mode == "portable"
    with pytest.raises(ValueError, match="numerics.mode"):
        load_pipeline_config("quick", overrides=["numerics.mode=fast"])


def test_workers_elsewhere_get_the_mode_and_its_pins():
    env = numerics.environment()
    assert env[numerics.ENV_VAR] == numerics.applied_mode()
    if numerics.applied_mode() == "portable":
        # every pin but Numba's target, which a node picks for its own CPU (numba_target)
        assert {k: env[k] for k in env if k != numerics.ENV_VAR} == {k: os.environ[k] for k in numerics.PINS
                                                                     if k not in numerics.HOST_PINS}


WIDTH_PROBE = """
import dataclasses, hashlib, json
import numpy as np
import comfort_irl, numba
from comfort_irl.agents.ddpg import train_ddpg
from comfort_irl.pipeline.experts import ExpertSearchConfig
from comfort_irl.sim.env import ZCourseVectorEnv
h = lambda *a: hashlib.sha256(b"".join(np.ascontiguousarray(x).tobytes() for x in a)).hexdigest()
sims = {}
for dynamics in ("nominal", "torcs"):  # the dataclass default and the profiles' set-up (10 or 11 substeps)
    venv = ZCourseVectorEnv(num_envs=67, dynamics=dynamics)  # a vector body and a remainder at either width
    obs, _ = venv.reset(seed=0)
    rng, out = np.random.default_rng(0), [obs]
    for _ in range(300):  # steering large enough that cars slide (the magic formula's far branch)
        out.extend(venv.step(rng.uniform(-0.5, 0.5, (67, 1)).astype(np.float32))[:2])
    sims[dynamics] = h(*out)
e = ExpertSearchConfig()
policy, _ = train_ddpg(e.env, dataclasses.replace(e.ddpg, total_env_steps=1500, eval_interval=0), seed=0, progress=False)
print(json.dumps({"cpu": numba.config.CPU_NAME, "sim": sims["nominal"], "sim_torcs": sims["torcs"], "actor": h(*[p.detach().numpy() for p in policy.actor.parameters()])}))
"""


# x86-64-v2: 128-bit SSE vectors and no FMA, a narrower path every x86-64 CPU of this decade runs
_V2 = {"NUMBA_CPU_NAME": "x86-64-v2", "NUMBA_CPU_FEATURES": "+64bit,+cmov,+cx16,+cx8,+fxsr,+mmx,+popcnt,+sahf,+sse,+sse2,"
       "+sse3,+sse4.1,+sse4.2,+ssse3,-avx,-avx2,-fma,-avx512f"}


def test_portable_bits_do_not_depend_on_the_vector_width():
    """Portable mode compiles for the CPU's widest vectors: the simulator (sliding cars in a batch,
    in both set-ups of env.dynamics) and DDPG's compiled update give the same bits from that code as from narrower code, forced here
    by setting Numba's two pins: x86-64-v2 (128-bit) always, x86-64-v3 (256-bit) where the CPU runs
    AVX-512 (x86-64-v4)."""
    clean = {k: v for k, v in os.environ.items() if k not in numerics.PINS and k != numerics.ENV_VAR}
    widths = [{}, _V2]
    if numerics.numba_target()[0] == "x86-64-v4":
        widths.append({"NUMBA_CPU_NAME": "x86-64-v3", "NUMBA_CPU_FEATURES": numerics.PINS["NUMBA_CPU_FEATURES"][0]})
    got = []
    # native mode first, with the last width's pins: Numba's cache key holds no fastmath flags, and
    # a cache shared by the modes once handed native's FMA-contracted code to portable mode
    for mode, extra in [("native", widths[-1]), *(("portable", w) for w in widths)]:
        out = subprocess.run([sys.executable, "-c", WIDTH_PROBE], env={**clean, numerics.ENV_VAR: mode, **extra},
                             capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        if mode == "portable":
            got.append(json.loads(out.stdout.strip().splitlines()[-1]))
    assert [g["cpu"] for g in got] == [numerics.numba_target()[0], *(w["NUMBA_CPU_NAME"] for w in widths[1:])]
    assert len({(g["sim"], g["sim_torcs"], g["actor"]) for g in got}) == 1
    assert got[0]["sim"] != got[0]["sim_torcs"]


DDPG_PROBE = """
import dataclasses, hashlib, json
import comfort_irl.numerics as n
import torch
from comfort_irl.agents import _numba_update
from comfort_irl.agents.ddpg import train_ddpg
from comfort_irl.pipeline.experts import ExpertSearchConfig
torch.set_num_threads(1)
e = ExpertSearchConfig()
policy, _ = train_ddpg(e.env, dataclasses.replace(e.ddpg, total_env_steps=1500, eval_interval=0), seed=0, progress=False)
h = hashlib.sha256(b"".join(p.detach().numpy().tobytes() for p in policy.actor.parameters())).hexdigest()
g = torch.Generator().manual_seed(0)
a, b = torch.randn(256, 64, generator=g), torch.randn(64, 64, generator=g)
print(json.dumps({"blas": _numba_update.blas(), "compiled": _numba_update.enabled(), "actor": h,
                  "mm": hashlib.sha256((a @ b).numpy().tobytes()).hexdigest()}))
"""


def test_portable_ddpg_does_not_depend_on_mkls_branch():
    """Portable DDPG multiplies with NumPy's OpenBLAS (pinned to Haswell), not MKL, whose
    reproducible branches differ between Intel and AMD: the same seed gives the same actor
    whichever branch MKL is told to take, while torch's own product (MKL) does change with it."""
    clean = {k: v for k, v in os.environ.items() if k not in numerics.PINS and k != numerics.ENV_VAR}
    got = {}
    for cbwr in ("COMPATIBLE", "AVX2"):
        out = subprocess.run([sys.executable, "-c", DDPG_PROBE], env={**clean, "MKL_CBWR": cbwr},
                             capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        got[cbwr] = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["AVX2"]["blas"] == "openblas" and got["AVX2"]["compiled"]
    assert got["COMPATIBLE"]["mm"] != got["AVX2"]["mm"]  # MKL's two branches round differently here ...
    assert got["COMPATIBLE"]["actor"] == got["AVX2"]["actor"]  # ... and DDPG does not see it


def test_native_ddpg_uses_torchs_blas():
    out = subprocess.run([sys.executable, "-c", "from comfort_irl.agents import _numba_update as u; print(u.blas())"],
                         env={**os.environ, numerics.ENV_VAR: "native"}, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "torch", out.stderr


def test_each_numerics_mode_caches_its_compiled_code_apart():
    import numba

    from comfort_irl.sim import jit

    assert jit.cache_dir("native") != jit.cache_dir("portable")
    assert jit.cache_dir("native").parent == jit.cache_dir("portable").parent
    if jit.CACHE:
        assert numba.config.CACHE_DIR == str(jit.cache_dir(numerics.applied_mode()))
