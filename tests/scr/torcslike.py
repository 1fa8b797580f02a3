"""A car that reports like TORCS 1.3.7 with our robot, behind the SCR server's car interface.

The built-in kernel stepped at TORCS's 0.002 s with 10 and 11 substeps per control step in
turn (TORCS calls robots when at least 0.02 s passed, which in float arithmetic gives 0.020
and 0.022 s), starting ``grid_m`` behind the start line; ``distRaced`` is the arc length from
the line (negative on the grid), ``distFromStart`` that modulo a loop of ``loop_m``, and the race
does not end at the course end (``finished`` stays False), as on an exported TORCS track.
"""

from __future__ import annotations

import numpy as np

from comfort_irl.sim.kernel import Simulator
from comfort_irl.sim.layout import S
from comfort_irl.sim.track import load_track
from comfort_irl.sim.vehicle import VehicleParams

TORCS_DT = 0.002
SUBSTEPS = (10, 11)


class TorcsLikeCar:
    def __init__(self, angles_deg, track: str = "zcourse", *, grid_m: float = 1.0, loop_m: float = 3304.97,
                 start_kmh: float = 80.0):
        self.angles_deg = tuple(angles_deg)
        self.grid_m, self.loop_m, self.start_kmh = grid_m, loop_m, start_kmh
        self.sim = Simulator(load_track(track), VehicleParams(), 1, TORCS_DT, TORCS_DT, self.angles_deg)
        self.reset(np.random.default_rng(0))

    def reset(self, rng):
        self.sim.reset(None, s_m=-self.grid_m, speed_kmh=self.start_kmh)
        self.k = 0
        self.time_s = 0.0
        self.history = []

    def step(self, steer, accel, brake, gear):
        n = SUBSTEPS[self.k % 2]
        self.k += 1
        lat = 0.0
        for _ in range(n):
            self.sim.step(steer, accel, brake, gear)
            lat += float(self.sim.lat_acc_g[0])
        self.time_s += n * TORCS_DT
        self.mean_lat_acc_g = lat / n  # the physical a_y over this control step [g]
        self.history.append((self.dist_raced, self.mean_lat_acc_g))

    def observation(self):
        return self.sim.observe()[0]

    @property
    def gear(self):
        return int(self.sim.gear[0])

    @property
    def dist_raced(self):
        return float(self.sim.state[S][0])

    @property
    def dist_from_start(self):
        return float(self.sim.state[S][0]) % self.loop_m

    @property
    def finished(self):
        return False
