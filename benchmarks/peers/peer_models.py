"""The peers' trained networks as safetensors + JSON, and their forward passes in plain torch.

The peers (imitation 1.0.1, Stable-Baselines3 2.2.1) train in their own pinned environment
(gymnasium 0.29); this project's comfort test and DDPG run under gymnasium 1.x. What crosses
between the two is written here: weights as safetensors, the architecture as JSON, no pickles.
This module needs only numpy, torch and safetensors, so both environments import it, and
``benchmarks/peers/test_peers.py`` checks that the forward passes below give what the peers'
own modules give on the same inputs.

Every network reads the run's RAW state (K frames of the 31 sensors) and applies the fixed
``ObsNormalizer.torcs(frames=K)`` map the peers' envs were wrapped with (its offset and scale
are stored in the JSON, so their length says K).

* policy (``kind: "policy"``): SB3 ``ActorCriticPolicy``'s deterministic action: the policy
  MLP (``activation``), ``action_net``, then SB3's clip to [-1, 1]; times ``action_scale`` gives
  the env's steering.
* reward (``kind: "reward"``): an imitation ``BasicRewardNet`` MLP (``RunningNorm`` input
  layer, ReLU) over the concatenated inputs it was built with (state, next state; no actions),
  and for AIRL the potential MLP h: r = g(s) + γ (1 − done) h(s′) − h(s) (imitation's
  ``BasicShapedRewardNet``, the form of eq. 24). ``output: "gail"`` maps the discriminator's
  logit L to −log σ(−L) (imitation's GAIL training reward).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

FORMAT = "comfort-irl/peer-model-v1"


def _atomic_write(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def save(stem: str | Path, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
    """``stem.safetensors`` (the weights) and ``stem.json`` (``meta`` with the format tag)."""
    stem = Path(stem)
    flat = {k: v.detach().to(torch.float32).contiguous().cpu() for k, v in tensors.items()}
    _atomic_write(stem.with_suffix(".safetensors"), lambda p: save_file(flat, p))
    text = json.dumps({"format": FORMAT, **meta}, indent=1)
    _atomic_write(stem.with_suffix(".json"), lambda p: Path(p).write_text(text))


def load(stem: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    stem = Path(stem)
    meta = json.loads(stem.with_suffix(".json").read_text())
    if meta.get("format") != FORMAT:
        raise ValueError(f"{stem}.json: format {meta.get('format')!r}, expected {FORMAT!r}")
    return load_file(str(stem.with_suffix(".safetensors"))), meta


def _mlp(tensors: dict[str, torch.Tensor], layers: list[dict[str, Any]], x: torch.Tensor) -> torch.Tensor:
    """Apply ``layers``: {"norm": prefix, "eps"} | {"linear": prefix, "act": "relu"|"tanh"|None}."""
    for layer in layers:
        if "norm" in layer:
            p = layer["norm"]
            x = (x - tensors[f"{p}.running_mean"]) / torch.sqrt(tensors[f"{p}.running_var"] + layer["eps"])
        else:
            p = layer["linear"]
            x = x @ tensors[f"{p}.weight"].T + tensors[f"{p}.bias"]
            act = layer.get("act")
            if act == "relu":
                x = torch.relu(x)
            elif act == "tanh":
                x = torch.tanh(x)
            elif act is not None:
                raise ValueError(f"unknown activation {act!r}")
    return x


class PeerModel:
    """A loaded peer network; ``policy(obs)`` or ``reward(s, s′, terminated, success)`` on RAW obs."""

    def __init__(self, stem: str | Path):
        self.stem = Path(stem)
        self.tensors, self.meta = load(self.stem)
        self.offset = torch.tensor(self.meta["obs_offset"], dtype=torch.float32)
        self.scale = torch.tensor(self.meta["obs_scale"], dtype=torch.float32)
        self.name = self.meta.get("name", self.stem.name)

    def _obs(self, obs: np.ndarray) -> torch.Tensor:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        if x.ndim == 1:
            x = x[None]
        if x.shape[-1] != self.offset.shape[0]:
            raise ValueError(f"{self.stem}: observations of {x.shape[-1]} features, the model reads {self.offset.shape[0]}")
        return (x - self.offset) / self.scale

    @torch.no_grad()
    def policy(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic steering in the env's units, shape (N, 1)."""
        if self.meta["kind"] != "policy":
            raise ValueError(f"{self.stem}: a {self.meta['kind']} model has no policy")
        a = _mlp(self.tensors, self.meta["layers"], self._obs(obs)).clamp(-1.0, 1.0)
        return (a * float(self.meta["action_scale"])).numpy().astype(np.float64)

    __call__ = policy

    def _features(self, s: torch.Tensor, s_next: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        parts = {"state": s, "next_state": s_next, "done": done[:, None]}
        return torch.cat([parts[k] for k in self.meta["inputs"]], dim=1)

    @torch.no_grad()
    def reward(self, s, s_next, terminated, success=None) -> np.ndarray:
        """The learned reward of transitions (s, s′) ending (``terminated``) or not, shape (N,)."""
        if self.meta["kind"] != "reward":
            raise ValueError(f"{self.stem}: a {self.meta['kind']} model has no reward")
        x, xn = self._obs(s), self._obs(s_next)
        done = torch.as_tensor(np.asarray(terminated, dtype=np.float32).reshape(-1))
        r = _mlp(self.tensors, self.meta["layers"], self._features(x, xn, done))[:, 0]
        if self.meta.get("potential_layers"):
            h = self.meta["potential_layers"]
            gamma = float(self.meta["discount"])
            r = r + gamma * (1.0 - done) * _mlp(self.tensors, h, xn)[:, 0] - _mlp(self.tensors, h, x)[:, 0]
        if self.meta.get("output") == "gail":
            r = -torch.nn.functional.logsigmoid(-r)
        return r.numpy().astype(np.float64)

    def describe(self) -> dict[str, Any]:
        return {"model": str(self.stem), "method": self.meta.get("method"), "output": self.meta.get("output")}
