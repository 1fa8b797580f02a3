"""Exploration noise over a batch of cars: Ornstein–Uhlenbeck, Gaussian and coloured (pink)."""

from __future__ import annotations

import numpy as np

__all__ = ["ExplorationNoise", "NOISE_KINDS", "coloured_sequence"]

NOISE_KINDS = ("ou", "gaussian", "pink")


def coloured_sequence(rng: np.random.Generator, length: int, beta: float, shape: tuple[int, ...] = ()) -> np.ndarray:
    """Gaussian noise of power spectral density ∝ 1/f^beta (beta = 1: pink; 0: white), shape
    (*shape, length), each sequence scaled to unit standard deviation: white Gaussian spectra
    shaped by f^(−beta/2) in the frequency domain (the lowest frequency's gain at f = 1/length)."""
    f = np.fft.rfftfreq(length)
    f[0] = f[1] if length > 1 else 1.0  # the mean: as the lowest frequency, not infinite
    gain = f ** (-beta / 2.0)
    spec = (rng.standard_normal((*shape, f.size)) + 1j * rng.standard_normal((*shape, f.size))) * gain
    x = np.fft.irfft(spec, n=length, axis=-1)
    std = x.std(axis=-1, keepdims=True)
    return x / np.where(std > 0, std, 1.0)


class ExplorationNoise:
    """Per-car exploration noise of shape (N, A).

    kind "ou": x ← x + θ(μ − x)·dt + σ·√dt·ε (Lillicrap et al. use θ = 0.15, σ = 0.2), reset to μ
    at each car's episode start; kind "gaussian": σ·ε, independent per step; kind "pink": σ times a
    coloured sequence (``coloured_sequence``, exponent ``beta``, ``horizon`` steps) drawn per car at
    its first step after a reset (Eberhard et al., ICLR 2023: pink noise explores like OU's long
    excursions and white noise's fine steps at once). σ is scaled by ``scale`` (for a decay
    schedule). ε comes from the given NumPy generator; a pink sequence is drawn from it lazily, so
    what a checkpoint holds (the generator, ``state`` after a reset) resumes it exactly.
    """

    def __init__(self, kind: str, num_envs: int, act_dim: int, sigma: float, theta: float = 0.15,
                 dt: float = 1.0, mu: float = 0.0, beta: float = 1.0, horizon: int = 2500):
        if kind not in NOISE_KINDS:
            raise ValueError(f"noise kind must be one of {list(NOISE_KINDS)}, got {kind!r}")
        self.kind, self.sigma, self.theta, self.dt, self.mu = kind, float(sigma), float(theta), float(dt), float(mu)
        self.beta, self.horizon = float(beta), int(horizon)
        self.state = np.full((num_envs, act_dim), self.mu)
        if kind == "pink":
            self._seq = np.zeros((num_envs, act_dim, self.horizon))
            self._t = np.full(num_envs, self.horizon, dtype=np.int64)  # >= horizon: draw a sequence first

    def sample(self, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
        if self.kind == "pink":
            for i in np.flatnonzero(self._t >= self.horizon):  # in car order: the draws do not depend on timing
                self._seq[i] = coloured_sequence(rng, self.horizon, self.beta, (self.state.shape[1],))
                self._t[i] = 0
            self.state[:] = scale * self.sigma * self._seq[np.arange(self.state.shape[0]), :, self._t]
            self._t += 1
            return self.state.copy()
        eps = rng.standard_normal(self.state.shape)
        if self.kind == "gaussian":
            return scale * self.sigma * eps
        self.state += self.theta * (self.mu - self.state) * self.dt + scale * self.sigma * np.sqrt(self.dt) * eps
        return self.state.copy()

    def reset(self, mask: np.ndarray | None = None) -> None:
        idx = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        self.state[idx] = self.mu
        if self.kind == "pink":
            self._t[idx] = self.horizon
