"""Compatibility shim for a moment: actuation lives in :mod:`circform.dynamics.actuation`.

Removed at the end of the architecture change (issue 9); import from ``circform.dynamics``.
"""

from circform.dynamics.actuation import DifferentialDrive, body_speeds, wheel_speeds

__all__ = ["DifferentialDrive", "body_speeds", "wheel_speeds"]
