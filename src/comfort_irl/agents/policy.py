"""A trained DDPG actor with its observation normaliser: call it, save it, load it.

Saved as ``STEM.safetensors`` (actor weights) and ``STEM.json`` (format, architecture,
normaliser, and whatever the trainer recorded: config, seed, reward, metrics).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from ..io import ArtifactError, load_model, save_model
from ..rollout.normalization import ObsNormalizer
from .networks import Actor

__all__ = ["Policy", "POLICY_FORMAT"]

POLICY_FORMAT = "comfort_irl.ddpg_policy/1"


class Policy:
    """A deterministic DDPG actor with its observation normaliser.

    ``policy(obs)`` maps raw observations (N, D) (or one (D,)) to actions (N, A) in [-1, 1].
    ``meta`` holds what the JSON sidecar records: config, seed, reward used, metrics, ...
    """

    def __init__(self, actor: Actor, normalizer: ObsNormalizer, meta: Mapping[str, Any] | None = None):
        self.actor = actor.eval()
        self.normalizer = normalizer
        self.meta: dict[str, Any] = dict(meta or {})

    @property
    def obs_dim(self) -> int:
        return self.normalizer.dim

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        single = obs.ndim == 1
        x = torch.from_numpy(self.normalizer(obs.reshape(1, -1) if single else obs))
        with torch.no_grad():
            a = self.actor(x).numpy()
        return a[0] if single else a

    def save(self, stem: str | Path, extra_meta: Mapping[str, Any] | None = None) -> tuple[Path, Path]:
        """Write STEM.safetensors (actor weights) and STEM.json (everything else), atomically."""
        meta = dict(self.meta)
        meta.update(extra_meta or {})
        meta["format"] = POLICY_FORMAT
        meta["normalizer"] = self.normalizer.to_dict()
        meta["architecture"] = _architecture(self.actor, self.normalizer.dim)
        return save_model(stem, {f"actor.{k}": v for k, v in self.actor.state_dict().items()}, meta)

    @classmethod
    def load(cls, stem: str | Path) -> "Policy":
        """Load a policy saved by ``save``; errors name the file and the problem."""
        stem = Path(stem)
        arrays, meta = load_model(stem)
        sidecar = stem.with_suffix(".json")
        if meta.get("format") != POLICY_FORMAT:
            raise ArtifactError(f"{sidecar}: format {meta.get('format')!r}, expected {POLICY_FORMAT!r}")
        try:
            arch = meta["architecture"]
            normalizer = ObsNormalizer.from_dict(meta["normalizer"])
            actor = Actor(int(arch["obs_dim"]), int(arch["act_dim"]), tuple(arch["hidden_sizes"]), arch["activation"],
                          action_scale=float(arch.get("action_scale", 1.0)), mirror=_mirror_field(arch.get("mirror")))
        except (KeyError, TypeError, ValueError) as exc:
            raise ArtifactError(f"{sidecar}: bad or missing architecture/normalizer field ({exc})") from exc
        state = {k[len("actor."):]: torch.from_numpy(v) for k, v in arrays.items() if k.startswith("actor.")}
        try:
            actor.load_state_dict(state)
        except RuntimeError as exc:
            raise ArtifactError(f"{stem.with_suffix('.safetensors')}: weights do not match the architecture "
                                f"in {sidecar}: {exc}") from exc
        return cls(actor, normalizer, meta)


def _mirror_field(rec: Any) -> tuple | None:
    if rec is None:
        return None
    if not isinstance(rec, dict):
        raise ValueError(f"architecture.mirror must be null or an object, got {rec!r}")
    return rec["obs_perm"], rec["obs_sign"], rec["act_sign"]


def _architecture(actor: Actor, obs_dim: int) -> dict[str, Any]:
    linears = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
    acts = [type(m).__name__.lower() for m in actor.net if not isinstance(m, torch.nn.Linear)]
    return {
        "obs_dim": int(obs_dim),
        "act_dim": int(linears[-1].out_features),
        "hidden_sizes": [int(m.out_features) for m in linears[:-1]],
        "activation": acts[0] if acts else "relu",
        "output": "action_scale * tanh",
        "action_scale": float(actor.action_scale),
        "mirror": None if actor.mirror is None else dict(zip(("obs_perm", "obs_sign", "act_sign"),
                                                             (list(m) for m in actor.mirror))),
    }
