"""Sensing models of robots as they are (issue 4): noise, tracking + EKF, field of view, delay.

Every model implements the :class:`circform.sensing.Sensor` protocol. Stateful or noisy models
are valid only with ``integrator = "sampled"``.

| model | module |
|---|---|
| :class:`BearingSensor` (noise, field of view, range, dropout) | ``bearing_sensor`` |
| :class:`TrackingSensor` (overhead tracker, odometry, per-robot EKF; Section V) | ``tracking`` |
| :class:`DelayedSensor` (measurement delay around any model) | ``delay`` |
| visibility masks (field of view, range, dropout) | ``visibility`` |
"""

from circform.sensors.bearing_sensor import BearingSensor
from circform.sensors.delay import DelayedSensor
from circform.sensors.tracking import TrackingSensor

__all__ = ["BearingSensor", "DelayedSensor", "TrackingSensor"]
