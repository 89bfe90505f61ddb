"""Config factories of the issue-4 models, registered in :data:`circform.config.SENSORS` and
:data:`circform.config.ACTUATORS`.

``[sensing]`` kinds and their keys (``delay_s`` is accepted by every kind; the control rate is
``[sim] control_dt`` and applies to every kind):

- ``ideal``: ``delay_s`` (0).
- ``bearing``: ``noise_deg`` (0), ``fov_deg`` (360), ``max_range_m`` (inf), ``dropout`` (0),
  ``range_noise_m`` (0).
- ``tracking``: ``position_std_m`` (0.02), ``heading_std_deg`` (5), ``tracking_rate_hz`` (10),
  ``odometry_std_mps`` (0.005), ``wheel_base_m`` (the actuator's, else 0.21), ``ekf`` (true).

``[actuation] kind = "differential_drive"``: ``wheel_base_m``, ``wheel_radius_m`` (required),
``wheel_speed_max_radps`` (inf); the body limit is ``[robots] omega_max``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from circform.actuation import DifferentialDrive
from circform.errors import ConfigError
from circform.sensing import IdealSensor
from circform.sensors.bearing_sensor import BearingSensor
from circform.sensors.delay import DelayedSensor
from circform.sensors.tracking import TrackingSensor

SCARAB_WHEEL_BASE_M = 0.21
"""The Scarab's wheel base (Section V), the default of the odometry model."""

BEARING_KEYS = ("noise_deg", "fov_deg", "max_range_m", "dropout", "range_noise_m")
TRACKING_KEYS = (
    "position_std_m",
    "heading_std_deg",
    "tracking_rate_hz",
    "odometry_std_mps",
    "wheel_base_m",
    "ekf",
)


def _take(params: dict, section: str, kind: str, allowed: tuple[str, ...]) -> dict[str, Any]:
    """The keys of ``params`` after checking that each is allowed for ``kind``."""
    for key in params:
        if key not in allowed:
            raise ConfigError(
                f"{section}.{key}",
                params[key],
                f"unknown key for kind '{kind}'; allowed: {', '.join(allowed) or 'none'}",
            )
    return dict(params)


def _with_delay(sensor: Any, delay_s: float) -> Any:
    return sensor if delay_s == 0 else DelayedSensor(sensor, delay_s)


def ideal_sensor(params: dict, cfg: Any) -> Any:
    """``kind = "ideal"``: exact bearings, optionally delayed."""
    p = _take(params, "sensing", "ideal", ("delay_s",))
    return _with_delay(IdealSensor(), p.get("delay_s", 0.0))


def bearing_sensor(params: dict, cfg: Any) -> Any:
    """``kind = "bearing"``: :class:`~circform.sensors.BearingSensor`, optionally delayed."""
    p = _take(params, "sensing", "bearing", (*BEARING_KEYS, "delay_s"))
    delay = p.pop("delay_s", 0.0)
    return _with_delay(BearingSensor(**p), delay)


def tracking_sensor(params: dict, cfg: Any) -> Any:
    """``kind = "tracking"``: :class:`~circform.sensors.TrackingSensor`, optionally delayed."""
    p = _take(params, "sensing", "tracking", (*TRACKING_KEYS, "delay_s"))
    delay = p.pop("delay_s", 0.0)
    if "ekf" in p:
        p["use_ekf"] = p.pop("ekf")
    if "wheel_base_m" not in p:
        p["wheel_base_m"] = cfg.data["actuation"].get("wheel_base_m", SCARAB_WHEEL_BASE_M)
    return _with_delay(TrackingSensor(**p), delay)


def differential_drive(params: dict, cfg: Any) -> DifferentialDrive:
    """``kind = "differential_drive"``: :class:`~circform.actuation.DifferentialDrive`."""
    p = _take(
        params,
        "actuation",
        "differential_drive",
        ("wheel_base_m", "wheel_radius_m", "wheel_speed_max_radps"),
    )
    for key in ("wheel_base_m", "wheel_radius_m"):
        if key not in p:
            raise ConfigError(f"actuation.{key}", None, "required by kind 'differential_drive'")
    omega_max = cfg.data["robots"]["omega_max"]
    return DifferentialDrive(
        p["wheel_base_m"],
        p["wheel_radius_m"],
        p.get("wheel_speed_max_radps", math.inf),
        math.inf if omega_max is None else omega_max,
    )


def register(
    sensors: dict[str, Callable[[dict, Any], Any]],
    actuators: dict[str, Callable[[dict, Any], Any]],
) -> None:
    """Add the issue-4 models to the config registries (``ideal`` gains ``delay_s``)."""
    sensors["ideal"] = ideal_sensor
    sensors["bearing"] = bearing_sensor
    sensors["tracking"] = tracking_sensor
    actuators["differential_drive"] = differential_drive
