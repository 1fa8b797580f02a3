"""Which code made a run's numbers: the package version and, in a git checkout, the commit and
whether the package's sources differed from it. Each stage records it in the run's manifest
beside the machine, so that a table made from the run can name the commit behind it."""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path
from typing import Any

__all__ = ["code_version", "describe", "version_at"]


def _git(root: Path, *args: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def version_at(pkg: Path, version: str) -> dict[str, Any]:
    """``{"version", "commit", "dirty"}`` of the sources in folder ``pkg``: commit and dirty are
    None outside a git checkout (an installed wheel); dirty is True when tracked files under
    ``pkg`` differ from the commit."""
    pkg = Path(pkg).resolve()
    top = _git(pkg, "rev-parse", "--show-toplevel")
    commit = dirty = None
    if top and pkg.is_relative_to(Path(top).resolve()):
        commit = _git(pkg, "rev-parse", "HEAD") or None
        status = _git(pkg, "status", "--porcelain", "--untracked-files=no", "--", ".")
        dirty = None if status is None or commit is None else bool(status)
    return {"version": version, "commit": commit, "dirty": dirty}


@functools.lru_cache(maxsize=1)
def code_version() -> dict[str, Any]:
    """This package's ``version_at``, asked once per process."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("comfort-irl")  # the installed distribution's (base modules never import the package root)
    except PackageNotFoundError:
        v = "unknown"
    return version_at(Path(__file__).parent, v)


def describe(code: dict[str, Any] | None) -> str:
    """One phrase for a header: "commit 793d9d2" (with "plus local changes" when dirty), the
    version of an installed package, or "commit not recorded" for a run made before it was."""
    if not code:
        return "commit not recorded"
    if code.get("commit"):
        return f"commit {code['commit'][:7]}" + (" plus local changes" if code.get("dirty") else "")
    return f"comfort-irl {code.get('version', '?')} (installed, no commit)"
