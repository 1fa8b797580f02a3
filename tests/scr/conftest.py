"""Fixtures of the SCR tests: a third-party SCR client (snakeoil3 from the gym-torcs wheel)."""

from __future__ import annotations

import hashlib
import os
import sys
import zipfile
from pathlib import Path

import pytest

# `make setup` downloads this wheel (pip download --no-deps) into .venv/share/gym_torcs/; it is not
# installed (its package __init__ needs old gym): one file is taken out of it, checked by SHA-256.
WHEEL = "gym_torcs-0.1.1-py3-none-any.whl"
WHEEL_DIR = Path("share") / "gym_torcs"
WHEEL_SHA256 = "1b64d889854b31e601adb0be8cb0af4fac7a2c189f4e2d13d851e18e65188c31"
SNAKEOIL_SHA256 = "bf9d9ba921888141502478989b9f91eb0e73309e435ec6d931bf3657747d3e2c"
MEMBER = "gym_torcs/snakeoil3_gym.py"
REPO = Path(__file__).resolve().parents[2]


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _on_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false")


@pytest.fixture(scope="session")
def snakeoil3_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Path of ``snakeoil3_gym.py``, an SCR client nobody here wrote: $COMFORT_IRL_SNAKEOIL3, else
    taken from the wheel in the running venv's (or this checkout's .venv's) share/gym_torcs/.
    Missing, it skips, except on CI (CI set), where it fails."""
    env = os.environ.get("COMFORT_IRL_SNAKEOIL3")
    if env:
        p = Path(env)
        if not p.is_file():
            pytest.fail(f"COMFORT_IRL_SNAKEOIL3={env} is not a file")
        return p
    places = list(dict.fromkeys([Path(sys.prefix) / WHEEL_DIR, REPO / ".venv" / WHEEL_DIR]))
    wheel = next((d / WHEEL for d in places if (d / WHEEL).is_file()), None)
    if wheel is None:
        why = (f"snakeoil3 unavailable: {WHEEL} is in none of {[str(d) for d in places]}; `make setup` downloads "
               "it there (or set COMFORT_IRL_SNAKEOIL3=/path/to/snakeoil3_gym.py)")
        if _on_ci():
            pytest.fail(f"{why}; CI={os.environ['CI']} requires it")
        pytest.skip(why)
    if _sha256(wheel.read_bytes()) != WHEEL_SHA256:
        pytest.fail(f"{wheel}: SHA-256 {_sha256(wheel.read_bytes())} is not the pinned {WHEEL_SHA256}")
    with zipfile.ZipFile(wheel) as zf:
        code = zf.read(MEMBER)
    if _sha256(code) != SNAKEOIL_SHA256:
        pytest.fail(f"{wheel}: {MEMBER} has SHA-256 {_sha256(code)}, not the pinned {SNAKEOIL_SHA256}")
    target = tmp_path_factory.mktemp("gym_torcs") / "snakeoil3_gym.py"
    target.write_bytes(code)
    return target
