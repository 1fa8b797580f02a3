"""A hand-made expert: the built-in lane keeper, linearised and written as a DDPG actor.

steer = (angle − pos_gain·e/v) / lock with e = trackPos·half width; in the shared TORCS
normalisation (angle/0.1, trackPos/0.5) that is a linear map z of two inputs, carried through
a ReLU layer as relu(z) − relu(−z) = z, and tanh(z) ≈ z for the small steering this course needs.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch

from comfort_irl.agents.policy import Policy
from comfort_irl.agents.networks import Actor
from comfort_irl.rollout import ObsNormalizer
from comfort_irl.sim.observation import IDX_ANGLE, IDX_TRACK_POS, OBS_DIM


def lane_keeper_policy(speed_kmh: float = 80.0, pos_gain: float = 0.5, half_width_m: float = 6.0, frames: int = 1,
                       frame_encoding: str = "stack") -> Policy:
    """The lane keeper as an actor; on a K-frame state (``EnvConfig.frames``) it reads the present frame."""
    norm = ObsNormalizer.torcs(frames=frames, encoding=frame_encoding)
    lock = math.radians(21.0)
    v = speed_kmh / 3.6
    w = torch.zeros(frames * OBS_DIM)
    now = (frames - 1) * OBS_DIM  # the present frame is the last block
    w[now + IDX_ANGLE] = norm.scale[now + IDX_ANGLE] / lock
    w[now + IDX_TRACK_POS] = -pos_gain * half_width_m * norm.scale[now + IDX_TRACK_POS] / (v * lock)
    actor = Actor(frames * OBS_DIM, 1, (2,), "relu")
    with torch.no_grad():
        actor.net[0].weight.copy_(torch.stack([w, -w]))
        actor.net[0].bias.zero_()
        actor.net[2].weight.copy_(torch.tensor([[1.0, -1.0]]))
        actor.net[2].bias.zero_()
    return Policy(actor, norm, {"seed": 0, "reward": "hand-made lane keeper (tests)"})


def write_handmade_experts(run: Path, n: int = 2, frames: int = 1, frame_encoding: str = "stack") -> list[Path]:
    """``RUN/experts/expert_XX`` files and a summary, as the expert search would leave them."""
    from comfort_irl.io import write_json

    stems = []
    for i in range(n):
        stem = run / "experts" / f"expert_{i:02d}"
        lane_keeper_policy(pos_gain=0.5 + 0.1 * i, frames=frames, frame_encoding=frame_encoding).save(stem, extra_meta={"expert_index": i, "seed": i})
        stems.append(stem)
    return stems


def with_handmade_experts(stages: list, frames: int = 1, frame_encoding: str = "stack") -> list:
    """``pipeline_stages(cfg)`` with its first stage (the expert search) replaced by two hand-made
    experts and the summary the search would write (for the run's K-frame state)."""
    from comfort_irl.io import write_json

    def experts(run: Path):
        stems = write_handmade_experts(run, 2, frames=frames, frame_encoding=frame_encoding)
        accepted = [{"index": i, "seed": i, "path": str(s), "max_abs_lat_acc_g": 0.106, "max_abs_lat_acc_proxy_g": 0.016,
                     "distance_m": 600.4, "time_s": 27.2} for i, s in enumerate(stems)]
        write_json(run / "experts" / "summary.json", {"k_target": 2, "count": 2, "attempts": 2, "accepted": accepted,
                                                      "cap_hit": False})
        return [f"experts/expert_{i:02d}.safetensors" for i in range(2)] + ["experts/summary.json"], {"count": 2}

    first = stages[0]
    return [type(first)(first.name, first.config, experts, ()), *stages[1:]]

