"""``comfort-irl repair --run RUN``: restore a damaged manifest.json or config.json of a run from
its backup, keeping the finished stages (``pipeline.repair``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .options import Command, writes


def _existing_dir(text: str) -> str:
    if not Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"expected a run directory, got {text!r}, which is not a directory")
    return text


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", type=_existing_dir, required=True, help="run directory")


def _run(args: argparse.Namespace) -> int:
    from ..pipeline.repair import run_repair

    print(json.dumps(run_repair(args.run), indent=2))
    return 0


COMMANDS = (Command("repair", "restore a damaged manifest.json or config.json of a run from its backup, keeping the "
                              "finished stages", _arguments, _run, writes("run")),)
