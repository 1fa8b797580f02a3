"""The kernel's data layout and units, shared by the physics, the sensors and ``Simulator``.

``Simulator.state`` is float64 of shape (NS, N), one row per quantity below and one column per
car (structure of arrays); the per-step controls are (NC, N). Cars are processed in blocks of
``BLOCK``; batches of ``PARALLEL_MIN_CARS`` or more run their blocks on Numba's threads.
"""

from __future__ import annotations

import math

DEFAULT_CONTROL_DT = 0.02  # s, stock TORCS driver step (50 Hz)
DEFAULT_PHYSICS_DT = 0.002  # s, TORCS simulation step (500 Hz); see the accuracy test
KMH = 3.6
RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
BLOCK = 256  # cars per block: a block's state rows stay in L1/L2 over the substeps
PARALLEL_MIN_CARS = 2 * BLOCK  # smaller batches run on the calling thread

# State rows of Simulator.state (float64, shape (NS, N)).
(X, Y, PSI, CPSI, SPSI, VX, VY, R, Z, VZ, W0, W1, W2, W3, DELTA, AX, SHIFT_T, AY_SUM, RPM,
 S, D, HT, S0, TIME, LATACC, PROXY, VY0) = range(27)
NS = 27
# Per-step control rows (float64, shape (NC, N)), filled by Simulator.step.
C_DELTA, C_THR, C_BRK, C_G, C_EFF, C_IR = range(6)
NC = 6
