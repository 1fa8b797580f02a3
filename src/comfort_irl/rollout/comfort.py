"""The comfort test and the comfort measures of a course run (paper §IV-A).

``comfort_test`` is the paper's acceptance rule for an expert: the car reached the end of the
course and max |a_y| over the run stayed below the threshold (``ComfortConfig``: the paper's 0.3 g
by default). It is a pure function of a ``Trajectory``, and its result carries the comfort
measures of ``measures.py``. ``max_abs_after`` is the same maximum without the hand-over
transient of a flying start (``START_TRANSIENT_S``).

``ComfortConfig`` is the pipeline's ``[comfort]`` section, the one comfort criterion every stage
is handed; it lives here, in the lowest layer that judges comfort, so that every default of a
threshold refers to it. ``ComfortCopies`` rebuilds the keys of runs made when the stage
configurations held copies of it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal, Mapping

import numpy as np

from ..config import ConfigError, field
from .measures import comfort_measures
from .schema import Trajectory

__all__ = ["ComfortConfig", "ComfortCopies", "ComfortResult", "comfort_test", "max_abs_after", "START_TRANSIENT_S",
           "Measure"]

G = 9.80665  # m/s^2 per g

Measure = Literal["physical", "proxy"]


@dataclasses.dataclass(frozen=True)
class ComfortConfig:
    """The comfort criterion, one setting for every stage: the expert search's acceptance, the
    datasets' premise, the shaped policies' and the controls' judgement, figures and report.
    The stages take it as an argument; none holds a copy."""

    threshold_g: float = field(0.3, "comfort threshold on max |a_y| over a course run [g] (paper: 0.3)")
    measure: Measure = field(
        "physical", "lateral acceleration the threshold applies to: physical a_y or the Δ speedY/Δt proxy")

    def __post_init__(self) -> None:
        if not (isinstance(self.threshold_g, (int, float)) and math.isfinite(self.threshold_g) and self.threshold_g > 0):
            raise ConfigError(f"comfort.threshold_g = {self.threshold_g!r}: expected a positive number of g")
        if self.measure not in ("physical", "proxy"):
            raise ConfigError(f"comfort.measure = {self.measure!r}: expected 'physical' or 'proxy'")


@dataclasses.dataclass(frozen=True)
class ComfortCopies:
    """Where a stage configuration held its copy of [comfort] before the criterion was passed
    down: the copy's field names (old name -> ``ComfortConfig`` field) and the field they stood
    before. ``insert`` puts the criterion back there: the keys of runs made when each stage held
    a copy of [comfort] (stage keys, the expert search's stamp, records and summaries), so that
    those runs hash, resume and read as before, without retraining."""

    names: Mapping[str, str]
    before: str

    def values(self, comfort: ComfortConfig) -> dict[str, Any]:
        """{old field name: its value under ``comfort``}."""
        return {old: getattr(comfort, new) for old, new in self.names.items()}

    def insert(self, data: Mapping[str, Any], comfort: ComfortConfig) -> dict[str, Any]:
        """``data`` (the stage configuration's ``to_dict``) with ``comfort`` under the old names, in
        their old place (JSON written from it keeps its key order too)."""
        copies, out = self.values(comfort), {}
        for key, value in data.items():
            if key == self.before:
                out.update(copies)
            out[key] = value
        out.update({k: v for k, v in copies.items() if k not in out})  # ``before`` absent: at the end
        return out


@dataclasses.dataclass(frozen=True)
class ComfortResult:
    """Outcome of the comfort test on one trajectory.

    passed: success and max |a_y| (the chosen measure) < threshold_g.
    success: the car reached the end of the course.
    max_abs_lat_acc_g / max_abs_lat_acc_proxy_g: max |a_y| over the run [g], physical
      a_y = v_dot_y + v_x psi_dot and the proxy Δ speedY / Δt.
    distance_m: distRaced at the end [m]; time_s: episode time [s] (None if the control step
      is not recorded in the trajectory's meta); reason: one sentence why it passed or failed.
    measures: the comfort measures beside max |a_y| (``measures.comfort_measures``: RMS, jerk,
      ISO 2631-1 W_d RMS and comfort band, time above 0.1 g and the threshold, steering rate).
    """

    passed: bool
    success: bool
    max_abs_lat_acc_g: float
    max_abs_lat_acc_proxy_g: float
    distance_m: float
    time_s: float | None
    num_steps: int
    threshold_g: float
    measure: str
    reason: str
    measures: dict[str, Any] = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def comfort_test(traj: Trajectory, threshold_g: float = ComfortConfig.threshold_g,
                 measure: Measure = ComfortConfig.measure) -> ComfortResult:
    """Accept ``traj`` if it reached the end of the course with max |a_y| < ``threshold_g``.

    ``measure`` picks the lateral acceleration the threshold applies to: "physical" (the
    car-frame a_y, default) or "proxy" (Δ speedY / Δt, what a TORCS client sees). Both maxima are
    reported either way. A non-finite acceleration fails the test.
    """
    if measure not in ("physical", "proxy"):
        raise ValueError(f"comfort_test: measure must be 'physical' or 'proxy', got {measure!r}")
    if not (threshold_g > 0 and math.isfinite(threshold_g)):
        raise ValueError(f"comfort_test: threshold_g must be a positive number, got {threshold_g!r}")
    phys = np.abs(np.asarray(traj.lat_acc_g, dtype=np.float64))
    proxy = np.abs(np.asarray(traj.lat_acc_proxy_g, dtype=np.float64))
    max_phys = float(np.max(phys)) if np.all(np.isfinite(phys)) else float("nan")
    max_proxy = float(np.max(proxy)) if np.all(np.isfinite(proxy)) else float("nan")
    value = max_phys if measure == "physical" else max_proxy
    dt = traj.meta.get("control_dt_s")
    time_s = float(traj.num_steps * float(dt)) if dt is not None else None
    distance = float(traj.distance_m)
    success = bool(traj.success)
    if not success:
        how = "terminated" if bool(traj.terminated[-1]) else ("truncated" if bool(traj.truncated[-1]) else "stopped")
        reason = f"did not reach the end: {how} at {distance:.1f} m after {traj.num_steps} steps"
        passed = False
    elif not math.isfinite(value):
        reason = f"non-finite {measure} lateral acceleration"
        passed = False
    elif value >= threshold_g:
        reason = f"max |a_y| ({measure}) {value:.3f} g >= threshold {threshold_g:.3f} g"
        passed = False
    else:
        reason = f"reached the end ({distance:.1f} m) with max |a_y| ({measure}) {value:.3f} g < {threshold_g:.3f} g"
        passed = True
    return ComfortResult(
        passed=passed,
        success=success,
        max_abs_lat_acc_g=max_phys,
        max_abs_lat_acc_proxy_g=max_proxy,
        distance_m=distance,
        time_s=time_s,
        num_steps=traj.num_steps,
        threshold_g=float(threshold_g),
        measure=measure,
        reason=reason,
        measures=comfort_measures(traj, threshold_g),
    )


START_TRANSIENT_S = 1.0
"""The hand-over transient of a flying start [s]: the car starts with steering 0 and the policy's
first action is a step from it (the proxy is about 4.7 g per unit of steering change in one
20 ms step at 80 km/h). ``max_abs_after`` leaves it out for a diagnostic beside the full max."""


def max_abs_after(values: np.ndarray, control_dt_s: float, start_s: float = START_TRANSIENT_S) -> float:
    """max |values[k]| over the steps k that end after ``start_s``, i.e. (k + 1)·dt > start_s
    (values[k] is the value after step k); NaN when no step is left."""
    if not (control_dt_s > 0 and math.isfinite(control_dt_s)):
        raise ValueError(f"max_abs_after: control_dt_s must be a positive number, got {control_dt_s!r}")
    if start_s < 0:
        raise ValueError(f"max_abs_after: start_s must be >= 0, got {start_s!r}")
    v = np.abs(np.asarray(values, dtype=np.float64))
    first = int(math.floor(start_s / control_dt_s + 1e-9))  # steps 0..first-1 end at or before start_s
    tail = v[first:]
    return float(np.max(tail)) if tail.size else float("nan")
