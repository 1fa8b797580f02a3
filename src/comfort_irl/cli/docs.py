"""``comfort-irl docs [--run RUN ...] [--check]``: the README's and docs/'s results tables, written
from runs (``analysis.docs_summary``). With ``--run`` each run's numbers replace its profile's in
the committed ``docs/results/summary.json`` and its course map and trajectories figures are copied
to ``docs/figures/``; then every generated block of README.md and docs/*.md is rewritten from the
summary. ``--check`` writes nothing and fails on a block that differs or a run's number written
by hand outside one. The tables of docs/performance.md come from ``docs/results/performance.json``
(``benchmarks/performance.py --write``), checked the same way."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from .options import Command

SUMMARY = Path("docs/results/summary.json")
PERFORMANCE = Path("docs/results/performance.json")  # benchmarks/performance.py --write: docs/performance.md's tables
FIGURES = ("course_map", "trajectories_band")  # RUN/figures/NAME.png -> docs/figures/NAME_PROFILE.png (analyse draws both)


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", action="append", default=[], metavar="RUN",
                   help="a finished run whose numbers replace its profile's in the summary (repeatable)")
    p.add_argument("--root", default=".", help="the repository: README.md and docs/ (default: the current directory)")
    p.add_argument("--check", action="store_true", help="write nothing; exit 1 when a page differs from the summary")


def pages(root: Path) -> list[Path]:
    """README.md and every docs/ page but the lab notebook (docs/decisions*.md)."""
    return [root / "README.md", *sorted(p for p in (root / "docs").glob("*.md") if not p.name.startswith("decisions"))]


def all_blocks(root: Path, summary: dict | None = None) -> dict[str, str]:
    """Every generated block's Markdown: the results tables from ``summary`` (default: the committed
    one) and docs/performance.md's from the committed performance summary."""
    from ..analysis.docs_summary import load_summary, render_blocks
    from ..analysis.performance_page import load_performance, render_performance

    summary = load_summary(root / SUMMARY) if summary is None else summary
    return {**render_blocks(summary), **render_performance(load_performance(root / PERFORMANCE))}


def _run(args: argparse.Namespace) -> int:
    from ..analysis.docs_summary import (apply_blocks, check_blocks, load_summary, merge_summary,
                                         stray_numbers, summarise_run)
    from ..io import atomic_write_bytes, atomic_write_text, read_json, write_json

    root = Path(os.path.abspath(args.root))
    if not (root / "README.md").is_file() or not (root / "docs").is_dir():
        raise FileNotFoundError(f"--root {args.root}: README.md and docs/ expected there (run from the repository's top)")
    if args.check and args.run:
        raise ValueError("--check writes nothing: give it without --run")
    summary_path = root / SUMMARY
    copied = []
    if args.run:
        entries = []
        for r in args.run:
            run = Path(os.path.abspath(r))  # as the user names it (a link into the checkout stays inside)
            name = run.relative_to(root).as_posix() if run.is_relative_to(root) else str(run)
            entries.append(summarise_run(run, name=name))
        # a summary of an older schema is replaced: the runs given are all it then holds
        summary = merge_summary(read_json(summary_path) if summary_path.exists() else None, entries)
        write_json(summary_path, summary)
        for r, e in zip(args.run, entries):
            for fig in FIGURES:
                src = Path(r) / "figures" / f"{fig}.png"
                if src.exists():
                    dst = root / "docs" / "figures" / f"{fig}_{e['profile']}.png"
                    atomic_write_bytes(dst, src.read_bytes())
                    copied.append(dst.relative_to(root).as_posix())
    else:
        summary = load_summary(summary_path)
    blocks = all_blocks(root, summary)
    problems, written = [], []
    for page in pages(root):
        text = page.read_text(encoding="utf-8")
        rel = page.relative_to(root).as_posix()
        if args.check:
            problems += check_blocks(text, blocks, rel)
        else:
            new = apply_blocks(text, blocks, rel)
            if new != text:
                atomic_write_text(page, new)
                written.append(rel)
            text = new
        problems += stray_numbers(text, rel)
    for line in problems:
        print(line, file=sys.stderr)
    print(json.dumps({"summary": SUMMARY.as_posix(), "runs": {r: e["profile"] for r, e in summary["runs"].items()},
                      "pages_written": written, "figures_copied": copied, "problems": len(problems)}, indent=2))
    return 1 if problems else 0


COMMANDS = (Command("docs", "write the README's and docs/'s results tables from runs (docs/results/summary.json); "
                            "--check fails where a page differs", _arguments, _run),)
