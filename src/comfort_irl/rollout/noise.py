"""The steering noise the course rollout adds to a policy's steering, step by step.

A noise has a width w, a law (uniform U(−w, w), the paper's §IV-B, or gaussian N(0, w²)) and a
process with a correlation time T:

- ``white`` (the paper's): a fresh draw of the law every control step;
- ``hold``: one draw of the law held for T (``round(T / dt)`` control steps, at least 1), then a
  fresh one; T under 1.5 control steps is therefore the white noise, draw for draw;
- ``ou``: an Ornstein–Uhlenbeck process of time constant T, discretised exactly,
  n_{t+1} = ρ n_t + sqrt(1 − ρ²) σ ξ_t with ρ = exp(−dt / T), ξ_t ~ N(0, 1), and stationary from
  its first step (n_0 ~ N(0, σ²)); σ = w for gaussian and w/√3 (the uniform law's standard
  deviation) for uniform, so its spread is the white law's. Its values are Gaussian: a uniform
  OU noise is not bounded by w.

Why: white noise of ±0.2 swings the lateral acceleration by about ±1 g at 50 Hz, which no driver
does and which LogReg-IRL's classifier tells from the experts by jitter alone; a held or OU noise
is a slow wander a driver could produce.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["NOISE_PROCESSES", "steering_noise", "check_noise_process", "hold_steps", "SteeringNoise"]

NOISE_PROCESSES = ("white", "hold", "ou")


def steering_noise(
    rng: np.random.Generator, shape: tuple[int, ...], width: float, distribution: str = "uniform"
) -> np.ndarray:
    """Noise added to the steering: U(-width, width) ("uniform", the paper's) or
    N(0, width²) ("gaussian"). ``width`` 0 gives zeros without drawing."""
    if width < 0 or not math.isfinite(width):
        raise ValueError(f"steer_noise must be a finite number >= 0, got {width!r}")
    if width == 0:
        return np.zeros(shape, dtype=np.float64)
    if distribution == "uniform":
        return rng.uniform(-width, width, size=shape)
    if distribution == "gaussian":
        return rng.normal(0.0, width, size=shape)
    raise ValueError(f"noise_distribution must be 'uniform' or 'gaussian', got {distribution!r}")


def check_noise_process(process: str, time_s: float) -> None:
    """ValueError naming the argument unless ``process`` is one of ``NOISE_PROCESSES`` and
    ``time_s`` (T [s]) a finite number > 0."""
    if process not in NOISE_PROCESSES:
        raise ValueError(f"noise_process must be 'white', 'hold' or 'ou', got {process!r}")
    if isinstance(time_s, bool) or not isinstance(time_s, (int, float)) or not (math.isfinite(time_s) and time_s > 0):
        raise ValueError(f"noise_time_s must be a finite number of seconds > 0, got {time_s!r}")


def hold_steps(time_s: float, dt: float) -> int:
    """Control steps one ``hold`` draw lasts: ``round(T / dt)`` (Python's round, half to even:
    0.25 s at 20 ms is 12 steps), at least 1."""
    return max(1, round(time_s / dt))


class SteeringNoise:
    """The (n, 1) steering noise of ``n`` cars over one episode: each call gives the next
    control step's. All draws come from ``rng``, in call order, so a seeded generator gives
    the same noise; a new object starts a new episode (hold: a fresh draw at its first step;
    ou: a stationary start). ``dt`` is the control step [s], needed by hold and ou; ``time_s``
    (T [s]) is ignored by white."""

    def __init__(self, rng: np.random.Generator, n: int, width: float, distribution: str = "uniform",
                 process: str = "white", time_s: float = 0.5, dt: float | None = None) -> None:
        steering_noise(np.random.default_rng(0), (0,), width, distribution)  # checks width and law
        check_noise_process(process, time_s)
        if process != "white" and not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"noise_process {process!r} needs the env's control step [s] (its config's "
                             f"control_dt), got {dt!r}")
        self.rng, self.n, self.width, self.distribution = rng, int(n), float(width), distribution
        self.process, self.time_s, self.dt = process, float(time_s), dt
        self.hold = hold_steps(self.time_s, dt) if process == "hold" else 1
        self.rho = math.exp(-dt / self.time_s) if process == "ou" else 0.0
        self.sigma = self.width if distribution == "gaussian" else self.width / math.sqrt(3.0)
        self._step = 0
        self._value = np.zeros((self.n, 1), dtype=np.float64)

    def __call__(self) -> np.ndarray:
        k, self._step = self._step, self._step + 1
        if self.process == "white" or self.width == 0:
            return steering_noise(self.rng, (self.n, 1), self.width, self.distribution)
        if self.process == "hold":
            if k % self.hold == 0:
                self._value = steering_noise(self.rng, (self.n, 1), self.width, self.distribution)
            return self._value.copy()
        xi = self.rng.standard_normal((self.n, 1))
        if k == 0:
            self._value = self.sigma * xi
        else:
            self._value = self.rho * self._value + math.sqrt(1.0 - self.rho ** 2) * self.sigma * xi
        return self._value.copy()
