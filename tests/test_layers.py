"""The package's layers only point down: every import of every module under src/comfort_irl
(top level and inside functions, relative and absolute) stays in its own layer or below.

    base      io, config, vector, numerics (and the package root, which only registers sim's envs)
    sim       tracks, vehicle, kernel, sensors, rewards and episode ends
    scr       the SCR protocol, beside sim: may import sim, sim never imports scr
    torcs     TORCS 1.3.7 with this project's SCR robot, beside scr: may import sim and scr
    rollout   course rollout, Trajectory, comfort test, normaliser, env choice (sim or scr)
    agents, data, irl   the learners; no imports between them except data -> agents (it loads Policy)
    analysis  tables, figures, the report
    pipeline  the stages and the CLI

Imports under ``if __name__ == "__main__":`` are a script's entry point, never run on import,
and are not counted (``python -m comfort_irl.scr.server`` reaches the CLI that way).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "comfort_irl"
BASE = {"io", "config", "vector", "numerics"}  # numerics: the code-path pins, applied before any layer loads

# unit -> the units it may import besides itself and the base layer
ALLOWED: dict[str, set[str]] = {
    "base": set(),
    "root": {"sim"},  # comfort_irl/__init__.py registers the Gymnasium ids
    "sim": set(),
    "scr": {"sim"},
    "torcs": {"sim", "scr"},  # TORCS 1.3.7 with our SCR robot, beside scr
    "rollout": {"sim", "scr"},
    "agents": {"rollout", "sim"},
    "irl": {"rollout", "sim"},
    "data": {"rollout", "sim", "agents"},  # data/generate.py loads the experts' Policy; agents never import data
    "analysis": {"agents", "data", "irl", "rollout", "sim"},
    "pipeline": {"analysis", "agents", "data", "irl", "rollout", "sim", "scr", "torcs"},
}


def unit_of(parts: tuple[str, ...]) -> str:
    """The layer unit of a module path inside comfort_irl (("sim", "env") -> "sim")."""
    if not parts or parts == ("__init__",):
        return "root"
    head = parts[0]
    if head in BASE:
        return "base"
    return head


def _is_main_guard(node: ast.AST) -> bool:
    return (isinstance(node, ast.If) and isinstance(node.test, ast.Compare)
            and isinstance(node.test.left, ast.Name) and node.test.left.id == "__name__"
            and any(isinstance(c, ast.Constant) and c.value == "__main__" for c in node.test.comparators))


def imported_modules(tree: ast.Module, module: tuple[str, ...], is_package: bool) -> list[tuple[int, tuple[str, ...]]]:
    """(line, module path inside comfort_irl) of every comfort_irl import anywhere in ``tree``."""
    out: list[tuple[int, tuple[str, ...]]] = []
    package = module if is_package else module[:-1]
    skip: set[int] = set()
    for node in ast.walk(tree):
        if _is_main_guard(node):
            skip.update(id(n) for n in ast.walk(node))
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                name = alias.name.split(".")
                if name[0] == "comfort_irl":
                    out.append((node.lineno, tuple(name[1:])))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)] if node.level > 1 else package
                if node.level - 1 > len(package):
                    raise AssertionError(f"relative import beyond the package at line {node.lineno}")
                target = base + tuple(node.module.split(".")) if node.module else base
            elif node.module and node.module.split(".")[0] == "comfort_irl":
                target = tuple(node.module.split(".")[1:])
            else:
                continue
            if target:
                out.append((node.lineno, target))
            else:  # from comfort_irl import x / from .. import x: each name is a unit of its own
                out.extend((node.lineno, (alias.name,)) for alias in node.names)
    return out


def violations(files: list[Path] | None = None) -> list[str]:
    bad = []
    for path in files or sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).with_suffix("")
        parts = tuple(rel.parts)
        is_package = parts[-1] == "__init__"
        module = parts[:-1] if is_package else parts
        own = unit_of(module if module else ("__init__",))
        tree = ast.parse(path.read_text(), filename=str(path))
        for line, target in imported_modules(tree, module, is_package):
            other = unit_of(target)
            if other in ("base", own) or other in ALLOWED[own]:
                continue
            bad.append(f"{path.relative_to(SRC.parent)}:{line}: {own} imports comfort_irl.{'.'.join(target)} ({other})")
    return bad


def test_every_module_imports_only_its_layer_or_below():
    units = {unit_of(tuple(p.relative_to(SRC).with_suffix("").parts)) for p in SRC.rglob("*.py")}
    assert units <= set(ALLOWED), f"modules in no layer: {sorted(units - set(ALLOWED))}; add them to ALLOWED"
    assert violations() == []


@pytest.mark.parametrize("code, culprit", [
    ("from ..scr.client_env import SCRClientEnv\n", "sim imports comfort_irl.scr.client_env"),
    ("def f():\n    from comfort_irl.analysis import stats\n", "sim imports comfort_irl.analysis"),
    ("import comfort_irl.pipeline.cli\n", "sim imports comfort_irl.pipeline.cli"),
    ("from ... import rollout\n", None),  # beyond the package: refused outright
])
def test_an_upward_import_is_caught(tmp_path, code, culprit):
    """The check bites: the same code placed in sim/ is reported (or refused) with its line."""
    fake = SRC / "sim" / "_layer_probe.py"
    tree = ast.parse(code)
    module = ("sim", "_layer_probe")
    if culprit is None:
        with pytest.raises(AssertionError, match="beyond the package"):
            imported_modules(tree, module, False)
        return
    bad = []
    for line, target in imported_modules(tree, module, False):
        other = unit_of(target)
        if other not in ("base", "sim") and other not in ALLOWED["sim"]:
            bad.append(f"{fake}:{line}: sim imports comfort_irl.{'.'.join(target)} ({other})")
    assert len(bad) == 1 and culprit in bad[0]


def test_main_guard_imports_are_entry_points_only():
    code = 'if __name__ == "__main__":\n    from comfort_irl.pipeline.cli import main\n'
    assert imported_modules(ast.parse(code), ("scr", "server"), False) == []
