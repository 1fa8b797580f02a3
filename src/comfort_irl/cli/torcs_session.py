"""``--simulator torcs[:PORT]``: the pipeline starts its own TORCS for the length of a command.

The stages drive an SCR server (``scr://127.0.0.1:PORT``); here that server is a group of
single-car TORCS races (``torcs.race.TorcsServerGroup``, as ``comfort-irl torcs serve``) on the
run's course, exported first, with one car per training env plus the car the trainers'
evaluations drive (``agents.ddpg.evaluation_env_config``: PORT + num_envs), started before the
first stage and stopped when the command ends, failed or interrupted. Everything TORCS prints or
writes goes under RUN/torcs/. The stages' keys hold the ``scr://`` address, so a run started
with ``--simulator torcs`` resumes with the same option (same port), and one started against a
TORCS the user runs (``--simulator scr://127.0.0.1:PORT``) resumes with either.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator

__all__ = ["DEFAULT_PORT", "REPLY_TIMEOUT_MS", "torcs_port", "cars_needed", "torcs_simulator"]

DEFAULT_PORT = 3001
REPLY_TIMEOUT_MS = 5000.0  # a trainer's update between two steps must not let TORCS reuse old controls


def torcs_port(spec: str | None) -> int | None:
    """The base port of ``torcs`` (DEFAULT_PORT) or ``torcs:PORT``; None for any other simulator."""
    if spec is None or not (spec == "torcs" or spec.startswith("torcs:")):
        return None
    text = spec.partition(":")[2] or str(DEFAULT_PORT)
    if not text.isdigit() or not 1 <= int(text) <= 65535:
        raise ValueError(f"expected torcs or torcs:PORT with PORT in 1..65535, got {spec!r}")
    return int(text)


def cars_needed(cfg: Any) -> int:
    """Cars for every stage of ``cfg`` (a PipelineConfig): the widest trainer's envs + its
    evaluation car, or the generate stage's K·M cars of one class driving at once if more."""
    return max(cfg.experts.ddpg.num_envs + 1, cfg.shaped.ddpg.num_envs + 1, cfg.experts.k * cfg.generate.episodes_per_model)


@contextmanager
def torcs_simulator(cfg: Any, run_dir: str | Path, port: int, *, torcs_dir: str | Path | None = None,
                    log: Callable[[str], None] = print) -> Iterator[str]:
    """TORCS races serving ``cfg``'s course on 127.0.0.1:port.. while the block runs; yields the
    ``scr://`` address the stages drive. Raises TorcsError (a ValueError naming what is missing)
    when the local TORCS dir has no robot: ``comfort-irl torcs build`` makes one."""
    from ..torcs.install import MAX_CARS, TorcsError, load_install
    from ..torcs.race import TorcsServerGroup
    from ..torcs.trackxml import export_track

    cars = cars_needed(cfg)
    if cars > MAX_CARS:
        raise ValueError(f"--simulator torcs: the stages need {cars} cars (a trainer's num_envs + 1, or generate's "
                         f"experts.k x generate.episodes_per_model), the robot has {MAX_CARS}")
    if port + cars - 1 > 65535:
        raise ValueError(f"--simulator torcs:{port}: cars on ports {port}..{port + cars - 1}, past 65535")
    try:
        inst = load_install(torcs_dir)
    except (TorcsError, FileNotFoundError) as exc:
        raise TorcsError(f"--simulator torcs: {exc}") from None
    _, layout = export_track(cfg.env.track, inst.data)
    group = TorcsServerGroup(inst, Path(run_dir) / "torcs", layout.name, port=port, cars=cars,
                             reply_timeout_ms=REPLY_TIMEOUT_MS)
    group.start()
    log(f"[torcs] {cars} single-car races on {layout.name}, 127.0.0.1:{port}..{port + cars - 1}; "
        f"output under {Path(run_dir) / 'torcs'}")
    try:
        yield f"scr://127.0.0.1:{port}"
    finally:
        group.stop()
