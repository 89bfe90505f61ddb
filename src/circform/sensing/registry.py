"""The registry of sensing models: ``[sensing] kind = NAME`` (a new sensor adds one line)."""

from circform.registry import Registry

SENSORS = Registry("sensing", default="ideal")
"""Sensing models by ``[sensing] kind``."""
SENSORS.register("ideal", "circform.sensing.ideal:IdealSensor")
SENSORS.register("bearing", "circform.sensing.bearing:BearingSensor")
SENSORS.register("tracking", "circform.sensing.tracking:TrackingSensor")
SENSORS.register("camera", "circform.sensing.camera:CameraSensor")
