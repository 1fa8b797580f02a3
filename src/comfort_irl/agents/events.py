"""The typed state a DDPG run keeps (``Counters``, saved in its checkpoints) and the events it
passes to its callback (``TrainingEvent``)."""

from __future__ import annotations

import dataclasses
from types import MappingProxyType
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


@dataclasses.dataclass(frozen=True)
class TrainingEvent:
    """What ``train_ddpg`` passes to its callback (whose True answer stops training), as SB3's
    BaseCallback hooks: kind "episode" (a car's episode ended: its curve row), "eval" (an
    evaluation: its curve row with the evaluator's metrics and the losses) or "checkpoint" (a
    segment boundary: the counters). ``values``: that row without ``env_steps``, read-only."""

    kind: EventKind
    env_steps: int
    values: Mapping[str, Any]

    @classmethod
    def of(cls, kind: EventKind, row: Mapping[str, Any]) -> "TrainingEvent":
        """The event of a curve row or counters record; a copy, so a callback cannot change the history."""
        values = dict(row)
        return cls(kind, values.pop("env_steps"), MappingProxyType(values))

    def as_row(self) -> dict[str, Any]:
        """The flat dict callbacks got before the event was typed: ``event`` = kind, ``env_steps``, then the row."""
        return {"event": self.kind, "env_steps": self.env_steps, **self.values}
