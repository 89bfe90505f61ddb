"""Dynamics: the unicycle (eq. 15) and its integration steps; actuation and its registry.

| module | holds |
|---|---|
| :mod:`~circform.dynamics.unicycle` | :func:`unicycle_rhs`, :func:`rk4_step`, :func:`arc_step` |
| :mod:`~circform.dynamics.actuation` | :class:`Actuator` protocol, :class:`OmegaLimit`, |
|  | :class:`DifferentialDrive` |

Config: ``[actuation] kind = NAME`` with ``NAME`` registered in :data:`ACTUATORS` (or a
``"package.module:Class"`` of your own).
"""

from circform.dynamics.actuation import (
    Actuator,
    DifferentialDrive,
    OmegaLimit,
    body_speeds,
    saturate,
    wheel_speeds,
)
from circform.dynamics.unicycle import ARC_SMALL_TURN, arc_step, rk4_step, unicycle_rhs
from circform.registry import Registry

ACTUATORS = Registry("actuation", default="unicycle")
"""Actuators by ``[actuation] kind``."""
ACTUATORS.register("unicycle", "circform.dynamics.actuation:OmegaLimit")
ACTUATORS.register("differential_drive", "circform.dynamics.actuation:DifferentialDrive")

__all__ = [
    "ACTUATORS",
    "ARC_SMALL_TURN",
    "Actuator",
    "DifferentialDrive",
    "OmegaLimit",
    "arc_step",
    "body_speeds",
    "rk4_step",
    "saturate",
    "unicycle_rhs",
    "wheel_speeds",
]
