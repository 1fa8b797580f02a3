"""comfort-irl: comfortable driving learned with LogReg-IRL on a TORCS-like straight-driving task.

Importing the package first pins the numerical libraries' code paths (``numerics``: the same
seed gives the same bits on any x86-64-v3 CPU; ``COMFORT_IRL_NUMERICS=native`` opts out), then
registers the Gymnasium environments (``comfort_irl/ZCourse-v0``).
"""

__version__ = "0.1.0"

import sys as _sys

from . import numerics as _numerics

try:
    _numerics.apply()  # before anything below imports NumPy, torch or Numba
except _numerics.NumericsError as _exc:
    if _sys.argv and _sys.argv[0].endswith("comfort-irl"):  # the command line: its one error line
        print(f"comfort-irl: error: {_exc}", file=_sys.stderr)
        raise SystemExit(2) from None
    raise

from . import sim as _sim  # noqa: E402,F401  (registers the Gymnasium ids)
