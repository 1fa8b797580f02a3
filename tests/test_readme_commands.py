"""Every ``comfort-irl`` command the README and the pages of docs/ show (docs/decisions.md aside:
it records the commands that made past measurements, as they were) is a command of the one table
(``cli.COMMANDS``) and parses as written, its placeholders (RUN, [optional parts], a|b choices)
filled in: a renamed command or flag fails here before a user meets it."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from comfort_irl.cli import COMMANDS, build_parser, command_of

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
# the lab notebook keeps the commands of past measurements as they were run
NOT_CHECKED = {"decisions.md"}


def pages() -> list[Path]:
    """The README and every page of docs/ whose commands a user is meant to run."""
    return [README] + sorted(p for p in (ROOT / "docs").glob("*.md") if p.name not in NOT_CHECKED)


def _text() -> str:
    return "\n".join(p.read_text(encoding="utf-8") for p in pages())


def readme_commands() -> list[str]:
    """The pages' command lines: indented code lines starting with comfort-irl."""
    found = re.findall(r"^ {4}(comfort-irl [^\n#]*)", _text(), flags=re.M)
    return list(dict.fromkeys(c.strip() for c in found if c.strip()))


def readme_mentions() -> list[str]:
    """Inline code spans naming a command, often without its required options."""
    found = re.findall(r"`(comfort-irl [^`]*)`", _text())
    return list(dict.fromkeys(" ".join(c.split()) for c in found))


def _argv(command: str, run: Path) -> list[str]:
    c = re.sub(r"\[[^\]]*\]", "", command)  # optional parts
    c = c.replace("...", "").replace("|", " ").strip()
    words = shlex.split(c)[1:]
    fill = {"RUN": str(run), "TRUN": str(run), "RUN_T": str(run), "T": "zcourse", "N": "2", "GRID.toml": "g.toml",
            "A,B": "zcourse,arc", "DIR": str(run), "HOST:PORT": "127.0.0.1:6379", "PATH": str(run)}
    out, skip = [], False
    for i, w in enumerate(words):
        if skip:
            skip = False
            continue
        if w in ("quick", "paper") and out and out[-1] == "--profile" and i + 1 < len(words) and words[i + 1] in ("quick", "paper", "history"):
            out.append(w)  # "--profile quick|paper": the first choice
            skip = True
            continue
        w = fill.get(w, w)
        if out and out[-1] in ("--run", "--out") and w.startswith("runs/"):
            w = str(run)
        if w.endswith(".toml") and out and out[-1] == "--tracks" or re.fullmatch(r"[\w/]*generated_seed\d+\.toml", w):
            w = "zcourse"
        out.append(w.rstrip(","))
    return [w for w in out if w]


def test_the_readme_shows_commands():
    names = {p.name for p in pages()}
    assert {"README.md", "pipeline.md", "configuration.md", "torcs.md", "cluster.md", "extending.md", "results.md"} <= names
    assert len(readme_commands()) >= 10 and len(readme_mentions()) >= 22
    # the front door itself shows the profiles' commands
    text = README.read_text(encoding="utf-8")
    assert "    comfort-irl reproduce --profile paper --out runs/paper" in text


def _options(parser, words):
    """The option strings of the (sub)command ``words`` names."""
    import argparse

    for w in words:
        sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
        if sub is None or w not in sub.choices:
            break
        parser = sub.choices[w]
    return {o for a in parser._actions for o in a.option_strings}


@pytest.mark.parametrize("mention", readme_mentions())
def test_each_readme_mention_names_a_command_and_its_flags(mention):
    words = shlex.split(re.sub(r"\[[^\]]*\]", "", mention).replace("|", " "))[1:]
    assert command_of(words[0]).name in COMMANDS, mention
    known = _options(build_parser(), [w for w in words if not w.startswith("-")][:2])
    flags = [w.split("=")[0] for w in words if w.startswith("--")]
    assert set(flags) <= known, f"{mention!r}: unknown {sorted(set(flags) - known)}"


@pytest.mark.parametrize("command", readme_commands())
def test_each_readme_command_parses(command, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text("{}")
    argv = _argv(command, run)
    name = argv[0]
    assert command_of(name).name in COMMANDS, command
    try:
        build_parser().parse_args(argv)
    except SystemExit as exc:
        pytest.fail(f"README command {command!r} (as {argv}) does not parse: exit {exc.code}")
