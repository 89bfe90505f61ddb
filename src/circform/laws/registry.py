"""The registry of control laws: ``[law] kind = NAME`` (a new law adds one line)."""

from circform.registry import Registry

LAWS = Registry("law")
"""Control laws by ``[law] kind``; ``meta`` ``compiled=True``: :mod:`circform.fast` runs it."""
LAWS.register("bearing_only", "circform.laws.bearing_only:BearingOnlyLaw", compiled=True)
LAWS.register(
    "bearing_avoidance", "circform.laws.bearing_avoidance:BearingAvoidanceLaw", compiled=True
)
LAWS.register("bearing_pursuit", "circform.laws.bearing_pursuit:BearingPursuitLaw")
LAWS.register("pursuit_avoidance", "circform.laws.pursuit_avoidance:PursuitAvoidanceLaw")
