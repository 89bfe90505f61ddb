"""Compatibility shim for a moment: the sensing models live in :mod:`circform.sensing`.

Removed at the end of the architecture change (issue 9); import from ``circform.sensing``.
"""

from circform.sensing import BearingSensor, DelayedSensor, TrackingSensor

__all__ = ["BearingSensor", "DelayedSensor", "TrackingSensor"]
