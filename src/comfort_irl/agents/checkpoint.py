"""Checkpoints of a DDPG run: written atomically at every segment boundary, checked and restored
on resume (a checkpoint of another run or a corrupt one raises ``CheckpointError`` naming the
file and field)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..config import to_dict
from ..io import ArtifactError, load_model, save_model
from .events import Counters
from .history import TrainingHistory
from .learner import Learner
from .noise import ExplorationNoise
from .replay import ReplayBuffer

__all__ = ["CheckpointError", "CHECKPOINT_FORMAT", "RUN_LENGTH_KEYS", "learning_part", "save_checkpoint",
           "load_checkpoint"]

CHECKPOINT_FORMAT = "comfort_irl.ddpg_checkpoint/1"

RUN_LENGTH_KEYS = frozenset({"total_env_steps", "time_budget_s", "eval_interval", "stop_on_pass"})
"""Config keys that may differ between a checkpoint and the run resuming it (they say how long
to go on and how often to look, not how to learn)."""


class CheckpointError(ArtifactError):
    """A checkpoint is corrupt or belongs to another run; the message names file and field."""


def learning_part(cfg: Any) -> dict[str, Any]:
    """The config fields that must match between a checkpoint and the run resuming it."""
    return {k: v for k, v in to_dict(cfg).items() if k not in RUN_LENGTH_KEYS}


def save_checkpoint(stem: Path, base_meta, learner: Learner, buffer: ReplayBuffer, gen: torch.Generator,
                    rng: np.random.Generator, noise: ExplorationNoise, history: TrainingHistory,
                    counters: Counters) -> None:
    """Write everything a resumed run needs (networks, optimisers, buffer, RNG states, counters, history)."""
    tensors: dict[str, Any] = dict(learner.tensors())
    tensors["buffer.data"] = buffer.state_arrays()["data"]
    tensors["rng.torch_sample"] = gen.get_state()
    tensors["rng.torch_global"] = torch.get_rng_state()  # the spatial smoothness term draws from it
    tensors["noise.state"] = noise.state
    meta = {
        "format": CHECKPOINT_FORMAT, **base_meta, "counters": counters.as_dict(),
        "buffer": {"ptr": buffer.ptr, "size": buffer.size, "capacity": buffer.capacity, "width": buffer.width},
        "rng_numpy": rng.bit_generator.state,
        "history": {"episodes": history.episodes, "evals": history.evals},
    }
    save_model(stem, tensors, meta)


def load_checkpoint(stem: Path, base_meta, learner: Learner, buffer: ReplayBuffer, gen: torch.Generator,
                    rng: np.random.Generator, noise: ExplorationNoise, history: TrainingHistory,
                    counters: Counters, now_cfg: dict[str, Any]) -> None:
    """Restore a run from ``stem`` in place; ``now_cfg``: this run's ``learning_part`` of its config."""
    sidecar = stem.with_suffix(".json")
    weights = str(stem.with_suffix(".safetensors"))
    try:
        arrays, meta = load_model(stem)
    except ArtifactError as exc:
        raise CheckpointError(f"checkpoint {exc}") from exc
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{sidecar}: format {meta.get('format')!r}, expected {CHECKPOINT_FORMAT!r}")
    for key in ("seed", "obs_dim", "act_dim", "num_envs", "reward"):
        if meta.get(key) != base_meta[key]:
            raise CheckpointError(f"{sidecar}: checkpoint was written with {key} = {meta.get(key)!r}, "
                                  f"this run has {base_meta[key]!r}")
    saved_cfg = {k: v for k, v in (meta.get("config") or {}).items() if k not in RUN_LENGTH_KEYS}
    if saved_cfg != now_cfg:
        diffs = sorted(k for k in set(saved_cfg) | set(now_cfg) if saved_cfg.get(k) != now_cfg.get(k))
        detail = ", ".join(f"{k}: {saved_cfg.get(k)!r} vs {now_cfg.get(k)!r}" for k in diffs)
        raise CheckpointError(f"{sidecar}: checkpoint config differs from this run's ({detail})")
    required = ("buffer.data", "rng.torch_sample", "noise.state")
    missing = [k for k in required if k not in arrays]
    if missing:
        raise CheckpointError(f"{weights}: missing tensor(s) {missing}")
    try:
        learner.load_tensors(arrays, weights)
    except ValueError as exc:
        raise CheckpointError(str(exc)) from exc
    try:
        b = meta["buffer"]
        buffer.load_state(arrays["buffer.data"], int(b["ptr"]), int(b["size"]))
        gen.set_state(torch.from_numpy(np.array(arrays["rng.torch_sample"], dtype=np.uint8)))
        if "rng.torch_global" in arrays:
            torch.set_rng_state(torch.from_numpy(np.array(arrays["rng.torch_global"], dtype=np.uint8)))
        rng.bit_generator.state = meta["rng_numpy"]
        if arrays["noise.state"].shape != noise.state.shape:
            raise ValueError(f"noise state shape {arrays['noise.state'].shape}, expected {noise.state.shape}")
        noise.state[:] = arrays["noise.state"]
        counters.restore(meta["counters"])
        history.episodes = list(meta["history"]["episodes"])
        history.evals = list(meta["history"]["evals"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{sidecar}: bad checkpoint field ({type(exc).__name__}: {exc})") from exc
