"""Every relative link and image in the README and the pages of docs/ points at a file of the
repository, and a link to a heading (``page.md#anchor``) at a heading that page has: a moved or
renamed page or section fails here before a reader meets a dead link."""

from __future__ import annotations

import re
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Files the docs already show but that are added later. Remove an entry when its file lands.
NOT_YET_IN_THE_REPOSITORY: set[str] = set()  # a path a page may name before its file lands (none now)

LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def pages() -> list[Path]:
    return [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))


def _prose(text: str) -> str:
    """The text without fenced code blocks and inline code spans, where brackets are not links."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: its text (code and emphasis marks dropped) in lower case,
    punctuation dropped, spaces as hyphens. (The headings here use no _emphasis_: an underscore
    is kept, as in `a_y`.)"""
    text = re.sub(r"[`*]", "", heading.strip()).lower()
    kept = "".join(ch for ch in text if ch in " -_" or unicodedata.category(ch)[0] in "LMN")
    return kept.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    found: set[str] = set()
    seen: dict[str, int] = {}
    text = re.sub(r"^```.*?^```", "", page.read_text(encoding="utf-8"), flags=re.S | re.M)
    for m in re.finditer(r"^#{1,6} (.+?)\s*#*\s*$", text, flags=re.M):
        base = slug(m.group(1))
        n = seen.get(base, 0)
        seen[base] = n + 1
        found.add(base if n == 0 else f"{base}-{n}")
    return found


def links() -> list[tuple[str, str]]:
    out = []
    for page in pages():
        for target in LINK.findall(_prose(page.read_text(encoding="utf-8"))):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target, flags=re.I):  # http:, https:, mailto:
                continue
            out.append((str(page.relative_to(ROOT)), target))
    return out


def test_the_pages_have_links():
    found = links()
    assert len(found) >= 30
    assert ("README.md", "docs/figures/course_map_paper.png") in found


@pytest.mark.parametrize("page,target", links(), ids=lambda v: v)
def test_each_link_points_at_a_file_and_heading_of_the_repository(page, target):
    path, _, anchor = target.partition("#")
    where = (ROOT / page).parent / path if path else ROOT / page
    resolved = where.resolve()
    assert resolved.is_relative_to(ROOT), f"{page}: {target!r} leaves the repository"
    relative = resolved.relative_to(ROOT).as_posix()
    if relative in NOT_YET_IN_THE_REPOSITORY:
        return
    assert resolved.exists(), f"{page}: {target!r} points at {relative}, which does not exist"
    if anchor and resolved.suffix == ".md":
        assert anchor in anchors(resolved), f"{page}: {target!r}: {relative} has no heading with anchor #{anchor}"


def test_the_slugs_are_githubs():
    assert slug("Robust or tuned? The bound and the stop (`comfort-irl robustness`)") == \
        "robust-or-tuned-the-bound-and-the-stop-comfort-irl-robustness"
    assert slug("The baseline-noise sweep (`benchmarks/grids/baseline_noise.toml`)") == \
        "the-baseline-noise-sweep-benchmarksgridsbaseline_noisetoml"
    assert slug("Choosing the history profile on tuning seeds (900–909)") == \
        "choosing-the-history-profile-on-tuning-seeds-900909"
    assert slug("Beside max |a_y|: the comfort measures") == "beside-max-a_y-the-comfort-measures"
