"""Control laws: steering rates from measurements only, never from positions.

One law per module: :mod:`~circform.laws.bearing_only` (eq. 17),
:mod:`~circform.laws.bearing_avoidance` (eq. 21); the :class:`Law` protocol and the shared terms
in :mod:`~circform.laws.base`. ``[law] kind = NAME`` names a law registered in :data:`LAWS`
(:mod:`~circform.laws.registry`), or a ``"package.module:Class"`` of your own: its
constructor's keyword arguments are the section's keys, unless it defines
``from_config(params, ctx)``. A new law is one module (and one registry line for a short name).
"""

from typing import Any

from circform.laws.base import Law, potential, potential_gradient_norm
from circform.laws.bearing_avoidance import BearingAvoidanceLaw, balanced_d0
from circform.laws.bearing_only import BearingOnlyLaw
from circform.laws.registry import LAWS


def make_law(kind: str, ctx: Any = None, **params: Any) -> Law:
    """Build a law by its config name (or ``"package.module:Class"``) from keyword parameters."""
    return LAWS.build({"kind": kind, **params}, ctx)


__all__ = [
    "LAWS",
    "BearingAvoidanceLaw",
    "BearingOnlyLaw",
    "Law",
    "balanced_d0",
    "make_law",
    "potential",
    "potential_gradient_norm",
]
