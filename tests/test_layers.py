"""The package's layers only point down: every import of every module under src/comfort_irl
(top level and inside functions, relative and absolute) stays in its own layer or below.

    base      io, config, vector, numerics, layout (the run directory's file names), provenance (the commit),
              progress (a bar on a terminal, plain lines in a log), and the package root (it registers sim's envs)
    sim       tracks, vehicle, kernel, sensors, rewards and episode ends
    scr       the SCR protocol, beside sim: may import sim, sim never imports scr
    torcs     TORCS 1.3.7 with this project's SCR robot, beside scr: may import sim and scr
    rollout   course rollout, Trajectory, comfort test, normaliser, env choice (sim or scr)
    agents, data, irl   the learners; no imports between them except data -> agents (it loads Policy)
    analysis  tables, figures, the report
    jobs      job running: the typed train-and-judge cell and its runner, executors (local, Ray),
              the run's file layout, the stage manifest, the run lock
    pipeline  the paper's stages (experts, datasets, IRL, shaped, controls, analyse) and their config
    experiments  studies over a finished run: transfer, sweep, robustness, TORCS compare
    cli       the command line: one module per command (group), one table

Within a package, modules import each other without cycles (``module_cycles``), top-level and
inside functions alike: a function-level import is a real dependency, only a later one.

Imports under ``if __name__ == "__main__":`` are a script's entry point, never run on import,
and are not counted (``python -m comfort_irl.scr.server`` reaches the CLI that way).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "comfort_irl"
BASE = {"io", "config", "vector", "numerics", "layout", "provenance", "progress"}  # numerics: the code-path pins, applied before any layer loads; layout: the run's file names; progress: every stage's bar or log lines; provenance: the commit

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
    "jobs": {"agents", "rollout", "sim"},  # a cell's types (DDPGConfig, EnvConfig) and its measures
    "pipeline": {"jobs", "analysis", "agents", "data", "irl", "rollout", "sim", "scr", "torcs"},
    "experiments": {"pipeline", "jobs", "analysis", "agents", "data", "irl", "rollout", "sim", "scr", "torcs"},
    "cli": {"experiments", "pipeline", "jobs", "analysis", "agents", "data", "irl", "rollout", "sim", "scr", "torcs"},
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


def _module_of(target: tuple[str, ...]) -> tuple[str, ...]:
    """``target`` as a module file's path: ("pipeline", "shaped", "judge") -> ("pipeline", "shaped")
    when ``from .shaped import judge`` named a function; a package stays itself."""
    for n in range(len(target), 0, -1):
        head = target[:n]
        if (SRC.joinpath(*head).with_suffix(".py")).is_file() or (SRC.joinpath(*head) / "__init__.py").is_file():
            return head
    return target


def import_graph(files: list[Path] | None = None) -> dict[tuple[str, ...], set[tuple[str, ...]]]:
    """module -> the modules of its own package it imports (anywhere in the file)."""
    graph: dict[tuple[str, ...], set[tuple[str, ...]]] = {}
    for path in files or sorted(SRC.rglob("*.py")):
        parts = tuple(path.relative_to(SRC).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        module = parts[:-1] if is_package else parts
        tree = ast.parse(path.read_text(), filename=str(path))
        pkg = module if is_package else module[:-1]
        deps = {_module_of(t) for _, t in imported_modules(tree, module, is_package)}
        graph[module] = {d for d in deps if d != module and d[:-1] == pkg and len(d) == len(module)}
    return graph


def module_cycles(graph: dict[tuple[str, ...], set[tuple[str, ...]]]) -> list[list[str]]:
    """Every import cycle among modules of one package, each once, as dotted names in order."""
    cycles, seen = [], set()
    state: dict[tuple[str, ...], int] = {}  # 1: on the path, 2: done

    def visit(node, path):
        state[node] = 1
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                cyc = path[path.index(dep):] + [dep]
                key = frozenset(cyc)
                if key not in seen:
                    seen.add(key)
                    cycles.append([".".join(m) for m in cyc])
            elif dep not in state:
                visit(dep, path + [dep])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return cycles


def test_no_import_cycle_between_modules_of_a_package():
    assert module_cycles(import_graph()) == []


def test_a_planted_cycle_is_caught():
    """The cycle check bites: a -> b -> c -> a among three modules of one package is reported
    once, and the same edges across two packages (a layer question, not a cycle) are not."""
    g = {("p", "a"): {("p", "b")}, ("p", "b"): {("p", "c")}, ("p", "c"): {("p", "a")}, ("p", "d"): {("p", "a")}}
    assert module_cycles(g) == [["p.a", "p.b", "p.c", "p.a"]]
    assert module_cycles({("p", "a"): {("p", "b")}, ("p", "b"): set()}) == []
    tree = ast.parse("from .report import PAPER\n")
    graph = {("analysis", "torcs_section"): {_module_of(t) for _, t in imported_modules(tree, ("analysis", "torcs_section"), False)},
             ("analysis", "report"): {("analysis", "torcs_section")}}
    assert module_cycles(graph) == [["analysis.report", "analysis.torcs_section", "analysis.report"]]


def test_every_module_imports_only_its_layer_or_below():
    units = {unit_of(tuple(p.relative_to(SRC).with_suffix("").parts)) for p in SRC.rglob("*.py")}
    assert units <= set(ALLOWED), f"modules in no layer: {sorted(units - set(ALLOWED))}; add them to ALLOWED"
    assert violations() == []


@pytest.mark.parametrize("code, culprit", [
    ("from ..scr.client_env import SCRClientEnv\n", "sim imports comfort_irl.scr.client_env"),
    ("def f():\n    from comfort_irl.analysis import stats\n", "sim imports comfort_irl.analysis"),
    ("import comfort_irl.cli\n", "sim imports comfort_irl.cli"),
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
    code = 'if __name__ == "__main__":\n    from comfort_irl.cli import main\n'
    assert imported_modules(ast.parse(code), ("scr", "server"), False) == []
