"""The files of a run directory, named once: every stage, experiment and command asks here.

    RUN/config.json, manifest.json           the run's configuration and finished stages
    RUN/experts/  datasets/                  stages 1 and 2
    RUN/irl/reward_model.{json,safetensors}  stage 3's reward model (history.json beside it)
    RUN/shaped/   controls/                  stage 4 and the controls: one TAG.json per cell,
                                             policy_TAG.*, checkpoint_TAG*, summary.json
    RUN/controls/permuted/reward_model.*     the permutation control's reward model
    RUN/transfer/ robustness/ sweep/ peers/ torcs/   the experiments over the run
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from .io import ArtifactError

__all__ = ["RunLayout", "SHAPED_DIR", "CONTROLS_DIR", "TRANSFER_DIR", "ROBUSTNESS_DIR", "SWEEP_DIR", "REWARD_MODEL",
           "PERMUTED_MODEL", "MODEL_REWARDS"]

SHAPED_DIR = "shaped"
CONTROLS_DIR = "controls"
TRANSFER_DIR = "transfer"
ROBUSTNESS_DIR = "robustness"
SWEEP_DIR = "sweep"
REWARD_MODEL = "irl/reward_model"  # a stem: .json (architecture, normaliser) + .safetensors (weights)
PERMUTED_MODEL = "controls/permuted/reward_model"
MODEL_REWARDS = {"learned": REWARD_MODEL, "permuted": PERMUTED_MODEL}  # the rewards read from a model file


@dataclasses.dataclass(frozen=True)
class RunLayout:
    """Paths of one run directory ``root``."""

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    @property
    def reward_model(self) -> Path:
        return self.root / REWARD_MODEL

    @property
    def permuted_model(self) -> Path:
        return self.root / PERMUTED_MODEL

    def model_of(self, reward: str) -> Path | None:
        """The model stem a reward condition reads (None for the env's and constant rewards)."""
        stem = MODEL_REWARDS.get(reward)
        return None if stem is None else self.root / stem

    def require_reward_model(self) -> Path:
        """The reward model's stem; ``ArtifactError`` naming the command that makes it when missing."""
        if not self.reward_model.with_suffix(".json").exists():
            raise ArtifactError(f"{self.reward_model}.json: no reward model; run `comfort-irl irl --run {self.root}` first")
        return self.reward_model

    def folder(self, name: str) -> Path:
        """A stage's or experiment's folder (``SHAPED_DIR``, ``CONTROLS_DIR``, ...)."""
        return self.root / name

    @staticmethod
    def cell(folder: Path, tag: str) -> Path:
        """A train-and-judge cell's record (key, metrics, trajectory)."""
        return Path(folder) / f"{tag}.json"

    @staticmethod
    def policy(folder: Path, tag: str) -> Path:
        """A cell's reported policy (a stem: .json + .safetensors)."""
        return Path(folder) / f"policy_{tag}"

    @staticmethod
    def checkpoint(folder: Path, tag: str) -> Path:
        """A cell's training checkpoint (a stem), to resume a killed run."""
        return Path(folder) / f"checkpoint_{tag}"
