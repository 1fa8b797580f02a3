"""The commit a run records: read from git for a checkout, flagged when the package's tracked
files differ from it, absent for an installed copy; and the manifest records it per stage."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from comfort_irl.provenance import code_version, describe, version_at


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True, text=True).stdout.strip()


@pytest.fixture()
def repo(tmp_path: Path) -> Path:
    r = tmp_path / "repo"
    (r / "pkg").mkdir(parents=True)
    (r / "pkg" / "a.py").write_text("x = 1\n")
    (r / "other.txt").write_text("outside the package\n")
    _git(r, "init", "-q")
    _git(r, "-c", "user.name=t", "-c", "user.email=t@t", "add", ".")
    _git(r, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "first")
    return r


def test_a_clean_checkout_gives_its_commit(repo: Path):
    v = version_at(repo / "pkg", "9.9")
    assert v == {"version": "9.9", "commit": _git(repo, "rev-parse", "HEAD"), "dirty": False}
    assert describe(v) == f"commit {v['commit'][:7]}"


def test_a_changed_package_file_is_dirty_but_a_file_outside_it_is_not(repo: Path):
    (repo / "other.txt").write_text("changed\n")
    assert version_at(repo / "pkg", "9.9")["dirty"] is False
    (repo / "pkg" / "a.py").write_text("x = 2\n")
    v = version_at(repo / "pkg", "9.9")
    assert v["dirty"] is True and describe(v).endswith("plus local changes")


def test_outside_git_there_is_no_commit(tmp_path: Path):
    (tmp_path / "pkg").mkdir()
    v = version_at(tmp_path / "pkg", "0.1.0")
    assert v == {"version": "0.1.0", "commit": None, "dirty": None}
    assert describe(v) == "comfort-irl 0.1.0 (installed, no commit)"
    assert describe(None) == "commit not recorded"


def test_this_checkout_and_the_manifest_record_the_same_commit(tmp_path: Path):
    from comfort_irl.jobs.manifest import Manifest

    m = Manifest.open(tmp_path)
    m.mark_started("irl", "k", {"a": 1})
    assert Manifest.open(tmp_path).entry("irl")["code"] == code_version()
    here = Path(__file__).resolve().parents[1]
    try:
        head = _git(here, "rev-parse", "HEAD")
    except (OSError, subprocess.CalledProcessError):
        head = None  # the tests run from an unpacked sdist: no commit to compare
    assert code_version()["commit"] == head
