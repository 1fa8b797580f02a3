"""The kernel still works when Numba cannot write its cache (a read-only checkout, a CI sandbox)."""

import os
import subprocess
import sys

import pytest


@pytest.mark.slow
def test_unwritable_numba_cache_dir_falls_back_to_no_cache(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(blocker / "cache")}  # mkdir under a file fails
    code = (
        "import gymnasium as gym, numpy as np, comfort_irl\n"
        "from comfort_irl.sim import jit\n"
        "assert jit.CACHE is False\n"
        "e = gym.make('comfort_irl/ZCourse-v0'); e.reset(seed=0)\n"
        "obs, r, *_ = e.step(np.zeros(1, np.float32)); assert obs.shape == (31,)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
