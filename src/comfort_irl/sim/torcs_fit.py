"""The values that make the built-in simulator drive as TORCS 1.3.7 does (``EnvConfig.dynamics =
"torcs"``), in one file: ``sim/torcs_fit.toml``, written by ``comfort-irl torcs fit``.

``[clock] handover_calls``: the robot call of TORCS's race at which the rolling start hands the
car over (its clock then runs on by TORCS's rule, ``kernel.torcs_control_periods``);
``[start] handover_speed_kmh``: the speed of that first state; ``[vehicle]``: ``VehicleParams``
fields that differ from car1-trb1's files (the z sensor's offset, the fitted ones).
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import Any

from ..config import ConfigError, load_toml
from .vehicle import VehicleParams

__all__ = ["FIT_FILE", "TorcsFit", "load_torcs_fit"]

FIT_FILE = Path(__file__).with_name("torcs_fit.toml")


@dataclasses.dataclass(frozen=True)
class TorcsFit:
    handover_calls: int
    handover_speed_kmh: float
    vehicle_values: tuple[tuple[str, float], ...]

    def vehicle(self) -> VehicleParams:
        return dataclasses.replace(VehicleParams(), **dict(self.vehicle_values))


def _parse(data: dict[str, Any], path: Path) -> TorcsFit:
    def need(section: str, key: str, kind: type) -> Any:
        try:
            value = data[section][key]
        except KeyError:
            raise ConfigError(f"{path}: [{section}] {key} missing") from None
        if not isinstance(value, (int, float)) or isinstance(value, bool) or (kind is int and not isinstance(value, int)):
            raise ConfigError(f"{path}: [{section}] {key} = {value!r}, expected a {kind.__name__}")
        return kind(value)

    calls = need("clock", "handover_calls", int)
    if calls < 0:
        raise ConfigError(f"{path}: [clock] handover_calls = {calls}, expected >= 0")
    speed = need("start", "handover_speed_kmh", float)
    if speed <= 0:
        raise ConfigError(f"{path}: [start] handover_speed_kmh = {speed}, expected > 0")
    known = {f.name for f in dataclasses.fields(VehicleParams)}
    values = []
    for key, value in (data.get("vehicle") or {}).items():
        if key not in known:
            raise ConfigError(f"{path}: [vehicle] {key}: not a VehicleParams field")
        values.append((key, need("vehicle", key, float)))
    fit = TorcsFit(calls, speed, tuple(values))
    try:
        fit.vehicle()
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: [vehicle]: {exc}") from exc
    return fit


@functools.lru_cache(maxsize=4)
def load_torcs_fit(path: str | Path | None = None) -> TorcsFit:
    """The fitted values (``FIT_FILE`` unless ``path``); a missing or malformed value is an
    error naming the file, the section and the key."""
    p = Path(path) if path is not None else FIT_FILE
    return _parse(load_toml(p), p)
