"""Sensing: from the true state to what each robot measures (one package, one base class).

| module | holds |
|---|---|
| :mod:`~circform.sensing.base` | :class:`Measurements`, the :class:`Sensor` protocol, eq. (16) |
| :mod:`~circform.sensing.slot` | :class:`SlotSensor`, the one base class of the models |
| :mod:`~circform.sensing.registry` | :data:`SENSORS`, the registry of models |
| :mod:`~circform.sensing.ideal` | :class:`IdealSensor` (the paper's Sections III-IV) |
| :mod:`~circform.sensing.bearing` | :class:`BearingSensor`: noise, field of view, range, dropout |
| :mod:`~circform.sensing.tracking` | :class:`TrackingSensor`: tracker, odometry, EKF (Sec. V) |
| :mod:`~circform.sensing.ekf` | the per-robot EKF |
| :mod:`~circform.sensing.delay` | :class:`DelayedSensor` around any model |
| :mod:`~circform.sensing.visibility` | field-of-view, range and dropout masks |

Config: ``[sensing] kind = NAME`` with ``NAME`` registered in :data:`SENSORS` (or a
``"package.module:Class"`` of your own); the section's other keys are the model's constructor
arguments, and every kind takes ``delay_s``. A new sensor is one module and one line in
:mod:`~circform.sensing.registry`.
Stateful or noisy models are valid only with ``integrator = "sampled"``.
"""

from circform.sensing.base import (
    COINCIDENT_DISTANCE,
    Measurements,
    Sensor,
    bearings_from_positions,
    relative_geometry,
)
from circform.sensing.bearing import BearingSensor
from circform.sensing.delay import DelayedSensor
from circform.sensing.ideal import IdealSensor, ideal_measurements
from circform.sensing.registry import SENSORS
from circform.sensing.slot import SlotSensor
from circform.sensing.tracking import TrackingSensor

__all__ = [
    "COINCIDENT_DISTANCE",
    "SENSORS",
    "BearingSensor",
    "DelayedSensor",
    "IdealSensor",
    "Measurements",
    "Sensor",
    "SlotSensor",
    "TrackingSensor",
    "bearings_from_positions",
    "ideal_measurements",
    "relative_geometry",
]
