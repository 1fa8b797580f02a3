"""The typed state a DDPG run keeps (``Counters``, saved in its checkpoints) and the events it
passes to its callback (``TrainingEvent``)."""

from __future__ import annotations

import dataclasses
from typing import Any, Literal, Mapping

__all__ = ["Counters", "EventKind", "TrainingEvent"]

EventKind = Literal["episode", "eval", "checkpoint"]


@dataclasses.dataclass
class Counters:
    """Where a run stands. The field order is the order of the checkpoint's ``counters`` record."""

    env_steps: int = 0
    vector_steps: int = 0
    updates: int = 0
    segment: int = 0
    update_credit: float = 0.0  # fractional gradient updates owed (updates_per_step accumulates)
    next_eval: int = 0  # env steps at which the next evaluation is due
    elapsed_s: float = 0.0  # training wall time before this process, as of the last checkpoint
    num_envs: int = 0  # recorded, not restored: the checkpoint's num_envs must match the run's

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def restore(self, saved: Mapping[str, Any]) -> None:
        """Take the counters of a checkpoint's record (raises KeyError, TypeError or ValueError on a bad one)."""
        for name in ("env_steps", "vector_steps", "updates", "segment", "next_eval"):
            setattr(self, name, int(saved[name]))
        self.update_credit = float(saved["update_credit"])
        self.elapsed_s = float(saved["elapsed_s"])
