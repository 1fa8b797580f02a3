"""``comfort-irl config --profile P``: the resolved configuration of a profile with its overrides
(JSON), or ``--describe``, every field with its default and help text."""

from __future__ import annotations

import argparse
import json

from .options import Command, add_config_args, resolve


def _arguments(p: argparse.ArgumentParser) -> None:
    add_config_args(p, needs_profile=True)
    p.add_argument("--describe", action="store_true", help="list every field with its default and help text")


def _run(args: argparse.Namespace) -> int:
    from ..config import describe, to_dict
    from ..pipeline.config import PipelineConfig

    if args.describe:
        print("\n".join(describe(PipelineConfig)))
    else:
        print(json.dumps(to_dict(resolve(args, None)), indent=2))
    return 0


COMMANDS = (Command("config", "print the resolved configuration of a profile (JSON) or the field reference", _arguments, _run),)
