"""Actor and critic MLPs of DDPG (Lillicrap et al. 2015), small and CPU-friendly."""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

__all__ = ["mlp", "Actor", "Critic", "check_mirror"]

_ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "selu": nn.SELU}


def mlp(sizes: tuple[int, ...], activation: str = "relu") -> nn.Sequential:
    """Linear layers over ``sizes`` with ``activation`` between them (none after the last)."""
    if activation not in _ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {activation!r}")
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(_ACTIVATIONS[activation]())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """μ(s): normalised observation (B, D) → action in [-action_scale, action_scale]^A via
    action_scale · tanh (action_scale <= 1 bounds the policy inside the env's [-1, 1]).

    ``mirror = (obs_perm, obs_sign, act_sign)`` makes the actor equivariant under a mirror of
    the task (for the Z course: left-right, ``sim.observation.mirror_map``): with
    M s = obs_sign · s[obs_perm] and the pre-activation f(s) of the MLP, the actor's
    pre-activation is ½ (f(s) + act_sign · f(M s)), so μ(M s) = act_sign · μ(s) exactly, and
    on a state that is its own mirror (the car centred and aligned between symmetric walls)
    every action with act_sign −1 is exactly 0. M must be an involution (M M s = s); the
    normaliser in front of the actor must commute with it (the fixed TORCS scales do).
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], activation: str = "relu",
                 final_init: float = 3e-3, action_scale: float = 1.0,
                 mirror: tuple[Sequence[int], Sequence[float], Sequence[float]] | None = None):
        super().__init__()
        if not 0 < action_scale <= 1:
            raise ValueError(f"Actor: action_scale must be in (0, 1], got {action_scale}")
        self.action_scale = float(action_scale)
        self.net = mlp((obs_dim, *hidden, act_dim), activation)
        last = self.net[-1]
        # Lillicrap et al. §7: small final-layer weights so initial actions and Q are near 0.
        nn.init.uniform_(last.weight, -final_init, final_init)
        nn.init.uniform_(last.bias, -final_init, final_init)
        self.mirror = None if mirror is None else check_mirror(mirror, obs_dim, act_dim)
        if self.mirror is not None:
            perm, osign, asign = self.mirror
            # not in state_dict: the weights file stays that of a plain MLP; the sidecar records them
            self.register_buffer("mirror_perm", torch.tensor(perm, dtype=torch.int64), persistent=False)
            self.register_buffer("mirror_obs_sign", torch.tensor(osign, dtype=torch.float32), persistent=False)
            self.register_buffer("mirror_act_sign", torch.tensor(asign, dtype=torch.float32), persistent=False)

    def _mlp(self, x: torch.Tensor) -> torch.Tensor:
        """``self.net(x)``, for ReLU and tanh MLPs as direct calls of the same kernels (the module
        calls cost more than the arithmetic on the one row of a course run; autograd sees the
        same operations)."""
        ops = self.__dict__.get("_ops")
        if ops is None:
            ops = self.__dict__["_ops"] = _direct_ops(self.net)
        if not ops:
            return self.net(x)
        for weight, bias, act in ops:
            x = torch._C._nn.linear(x, weight, bias)
            if act is not None:
                x = act(x)
        return x

    def pre(self, obs: torch.Tensor) -> torch.Tensor:
        """The pre-tanh output: f(s), or ½ (f(s) + act_sign · f(M s)) with a mirror."""
        out = self._mlp(obs)
        if self.mirror is None:
            return out
        return 0.5 * (out + self.mirror_act_sign * self._mlp(self.mirror_obs(obs)))

    def mirror_obs(self, obs: torch.Tensor) -> torch.Tensor:
        """M s = obs_sign · s[obs_perm] (a new tensor); needs a mirror."""
        return obs.index_select(-1, self.mirror_perm) * self.mirror_obs_sign

    def unit(self, obs: torch.Tensor) -> torch.Tensor:
        """tanh output in [-1, 1]: the action in units of ``action_scale`` (what DDPG learns on)."""
        return torch.tanh(self.pre(obs))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if self.action_scale == 1.0:
            return torch.tanh(self.pre(obs))
        return self.action_scale * torch.tanh(self.pre(obs))


def _direct_ops(net: nn.Sequential) -> tuple:
    """(weight, bias, activation function or None) per Linear of an ``mlp`` with ReLU or tanh
    (what their modules' forward calls); () for another layout (then the module is called)."""
    ops: list[list] = []
    for m in net:
        if isinstance(m, nn.Linear):
            ops.append([m.weight, m.bias, None])
        elif type(m) in (nn.ReLU, nn.Tanh) and ops and ops[-1][2] is None and not getattr(m, "inplace", False):
            ops[-1][2] = torch.relu if isinstance(m, nn.ReLU) else torch.tanh
        else:
            return ()
    return tuple(tuple(o) for o in ops)


def check_mirror(mirror, obs_dim: int, act_dim: int) -> tuple[tuple[int, ...], tuple[float, ...], tuple[float, ...]]:
    """Validate ``(obs_perm, obs_sign, act_sign)``: a signed permutation of the observation that
    is an involution, and ±1 per action; ValueError says which part is wrong."""
    try:
        perm, osign, asign = (tuple(x) for x in mirror)
        perm = tuple(int(i) for i in perm)
        osign = tuple(float(v) for v in osign)
        asign = tuple(float(v) for v in asign)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"Actor mirror: expected (obs_perm, obs_sign, act_sign) sequences, got {mirror!r}") from exc
    if sorted(perm) != list(range(obs_dim)):
        raise ValueError(f"Actor mirror: obs_perm must be a permutation of 0..{obs_dim - 1}, got {list(perm)}")
    if len(osign) != obs_dim or any(v not in (-1.0, 1.0) for v in osign):
        raise ValueError(f"Actor mirror: obs_sign needs {obs_dim} entries of ±1, got {list(osign)}")
    if len(asign) != act_dim or any(v not in (-1.0, 1.0) for v in asign):
        raise ValueError(f"Actor mirror: act_sign needs {act_dim} entries of ±1, got {list(asign)}")
    bad = [i for i in range(obs_dim) if perm[perm[i]] != i or osign[i] * osign[perm[i]] != 1.0]
    if bad:
        raise ValueError(f"Actor mirror: not an involution (mirroring twice must give the observation back) at features {bad}")
    return perm, osign, asign


class Critic(nn.Module):
    """Q(s, a): concatenated (normalised observation, action) → scalar (B, 1)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], activation: str = "relu",
                 final_init: float = 3e-3):
        super().__init__()
        self.net = mlp((obs_dim + act_dim, *hidden, 1), activation)
        last = self.net[-1]
        nn.init.uniform_(last.weight, -final_init, final_init)
        nn.init.uniform_(last.bias, -final_init, final_init)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, act], dim=-1))
