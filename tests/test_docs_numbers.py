"""The README's and docs/'s results tables are the ones ``comfort-irl docs`` writes from the
committed ``docs/results/summary.json`` (the runs' numbers), and no page quotes a run's number by
hand outside them. A number changed in the README's table is caught, naming the file and line."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from comfort_irl.analysis.docs_summary import BLOCKS, MARKER, check_blocks, stray_numbers
from comfort_irl.analysis.performance_page import PERF_BLOCKS
from comfort_irl.cli.docs import all_blocks, pages

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def blocks() -> dict[str, str]:
    return all_blocks(ROOT)


@pytest.mark.parametrize("page", [p.relative_to(ROOT).as_posix() for p in pages(ROOT)])
def test_every_page_agrees_with_the_summary(page: str, blocks):
    text = (ROOT / page).read_text(encoding="utf-8")
    assert check_blocks(text, blocks, page) == []
    assert stray_numbers(text, page) == []


def test_every_block_is_on_a_page_once_and_the_readme_has_its_table():
    names = [m.group(1) for p in pages(ROOT) for m in MARKER.finditer(p.read_text(encoding="utf-8"))]
    assert sorted(names) == sorted([*BLOCKS, *PERF_BLOCKS])
    assert "<!-- generated: readme-results -->" in (ROOT / "README.md").read_text(encoding="utf-8")


def test_a_number_planted_in_the_readme_table_is_caught(blocks):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = next(m for m in MARKER.finditer(text) if m.group(1) == "readme-results")
    count = re.search(r"\| \*\*(\d+)/", block.group(2))  # the learned reward's first count of comfortable seeds
    assert count, "the README's table shows the learned reward's count in bold"
    i = count.start(1)
    planted = text[: block.start(2) + i] + str((int(count.group(1)[0]) + 1) % 10) + text[block.start(2) + i + 1:]
    (problem,) = check_blocks(planted, blocks, "README.md")
    line = text[: block.start(2) + i].count("\n") + 1
    assert problem.startswith(f"README.md:{line}: block 'readme-results' differs from docs/results/summary.json")
