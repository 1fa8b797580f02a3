"""Shared test set-up: comfort_irl is imported first, so its numerics pins (comfort_irl.numerics)
are in place before any test module imports NumPy, torch or Numba."""

import comfort_irl  # noqa: F401
