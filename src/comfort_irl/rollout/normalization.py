"""Observation normalisation, one function shared by every stage that reads the 31 sensors.

``ObsNormalizer`` is an affine map ``(obs - offset) / scale``. ``ObsNormalizer.torcs()`` gives
fixed, data-independent scales in the spirit of gym_torcs (so a policy and a reward model
trained in different runs read the same inputs); ``ObsNormalizer.fit(states)`` gives a
per-feature standardisation from data. Either way it is saved with the model that uses it
(``to_dict``/``from_dict``) and checked when the model is loaded.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..sim.observation import OBS_DIM, SENSOR_INDEX, SENSOR_NAMES

__all__ = ["ObsNormalizer", "normalize"]


def _torcs_offset_scale() -> tuple[np.ndarray, np.ndarray]:
    offset = np.zeros(OBS_DIM)
    scale = np.ones(OBS_DIM)
    fixed = {
        "angle": (0.0, 0.1),  # rad; the Z course needs at most ~0.14 rad
        "gear": (3.0, 3.0),
        "rpm": (5000.0, 5000.0),
        "speedX": (80.0, 40.0),  # km/h around the default target speed
        "speedY": (0.0, 2.0),
        "speedZ": (0.0, 0.5),
        "trackPos": (0.0, 0.5),
        "z": (0.25, 0.05),  # m, CG height of car1-trb1 +- heave
    }
    for name, (o, s) in fixed.items():
        offset[SENSOR_INDEX[name]] = o
        scale[SENSOR_INDEX[name]] = s
    for i in range(1, 20):
        offset[SENSOR_INDEX[f"track{i}"]] = 100.0
        scale[SENSOR_INDEX[f"track{i}"]] = 100.0
    for i in range(1, 5):
        offset[SENSOR_INDEX[f"wheelSpinVel{i}"]] = 70.0
        scale[SENSOR_INDEX[f"wheelSpinVel{i}"]] = 35.0
    return offset, scale


@dataclasses.dataclass(frozen=True)
class ObsNormalizer:
    """``(obs - offset) / scale`` feature by feature.

    offset, scale: arrays of shape (D,), scale > 0. kind: "torcs" (fixed) or "fit" (from data)
    or "identity"; recorded so a mismatch can be reported by name.
    """

    offset: np.ndarray
    scale: np.ndarray
    kind: str = "torcs"

    def __post_init__(self) -> None:
        off = np.asarray(self.offset, dtype=np.float64)
        sc = np.asarray(self.scale, dtype=np.float64)
        if off.ndim != 1 or off.shape != sc.shape:
            raise ValueError(f"ObsNormalizer: offset {off.shape} and scale {sc.shape} must be equal 1-D shapes")
        if not (np.all(np.isfinite(off)) and np.all(np.isfinite(sc)) and np.all(sc > 0)):
            raise ValueError("ObsNormalizer: offset must be finite and scale finite and > 0")
        object.__setattr__(self, "offset", off)
        object.__setattr__(self, "scale", sc)

    @property
    def dim(self) -> int:
        return int(self.offset.shape[0])

    @classmethod
    def torcs(cls, extra: int = 0, frames: int = 1, encoding: str = "stack") -> "ObsNormalizer":
        """The fixed TORCS scales of the 31 sensors, for each of ``frames`` frames (``sim.frames``:
        a "delta" block, a frame difference, keeps its sensor's scale and no offset); ``extra``
        features appended after them (e.g. the last steering command, already in [-1, 1]) pass
        unscaled."""
        from ..sim.frames import check_frames

        check_frames(frames, encoding)
        off, sc = _torcs_offset_scale()
        older = np.zeros_like(off) if encoding == "delta" else off
        return cls(np.r_[np.tile(older, frames - 1), off, np.zeros(extra)], np.r_[np.tile(sc, frames), np.ones(extra)], "torcs")

    @classmethod
    def identity(cls, dim: int) -> "ObsNormalizer":
        return cls(np.zeros(dim), np.ones(dim), "identity")

    @classmethod
    def fit(cls, states: np.ndarray, rel_tol: float = 1e-6) -> "ObsNormalizer":
        """Per-feature standardisation on ``states`` (N, D), kind "fit" (the IRL stage's "fit").

        A feature that is (near) constant in the data (std ≤ rel_tol·max(1, |mean|), e.g. a gear
        that never changes) gets scale max(1, |mean|) instead of its tiny std: standardising it
        would turn any unseen value in the RL stage into an input of order 1e6.
        """
        states = np.asarray(states, dtype=np.float64)
        if states.ndim != 2 or states.shape[0] < 2:
            raise ValueError(f"ObsNormalizer.fit: expected (N >= 2, D) states, got {states.shape}")
        mean = states.mean(0)
        std = states.std(0)
        floor = rel_tol * np.maximum(1.0, np.abs(mean))
        return cls(mean, np.where(std > floor, std, np.maximum(1.0, np.abs(mean))), "fit")

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        if obs.shape[-1] != self.dim:
            raise ValueError(f"ObsNormalizer: observation has {obs.shape[-1]} features, normaliser expects {self.dim}")
        return ((obs - self.offset) / self.scale).astype(np.float32)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "offset": self.offset.tolist(), "scale": self.scale.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "ObsNormalizer":
        try:
            return cls(np.asarray(d["offset"]), np.asarray(d["scale"]), str(d.get("kind", "fit")))
        except KeyError as exc:
            raise ValueError(f"ObsNormalizer.from_dict: missing field {exc}") from exc

    def differences(self, other: "ObsNormalizer", names: tuple[str, ...] = SENSOR_NAMES) -> list[str]:
        """Human-readable list of what differs between two normalisers (empty if equal)."""
        if self.dim != other.dim:
            return [f"dimension {self.dim} vs {other.dim}"]
        out = []
        for i in range(self.dim):
            if not (np.isclose(self.offset[i], other.offset[i]) and np.isclose(self.scale[i], other.scale[i])):
                name = names[i] if self.dim == len(names) else f"feature {i}"
                out.append(f"{name}: offset {self.offset[i]:g} vs {other.offset[i]:g}, scale {self.scale[i]:g} vs {other.scale[i]:g}")
        return out

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ObsNormalizer) and not self.differences(other)

    __hash__ = None  # type: ignore[assignment]


def normalize(obs: np.ndarray, normalizer: ObsNormalizer | None = None) -> np.ndarray:
    """Normalise 31-sensor observations with ``normalizer`` (default: the fixed TORCS scales)."""
    return (normalizer or ObsNormalizer.torcs())(obs)
