"""The registry of control laws: ``[law] kind = NAME`` (a new law adds one line).

``meta`` ``fused=VARIANT`` declares that the compiled backend (:mod:`circform.fast`) runs this law
with ideal sensing by the fused kernel variant ``VARIANT`` (:data:`circform.fast.backend.
FUSED_LAWS`), reading the parameters that variant names from the law's attributes. A law without
it runs on the reference path (and any compiled backend of its own).

``camera=VARIANT`` likewise declares that the compiled camera path
(:mod:`circform.fast.camera_loop`) runs this law fused with the camera sensor by the variant
``VARIANT`` (:data:`circform.fast.camera_laws.CAMERA_LAWS`).
"""

from typing import Any

from circform.registry import Registry

LAWS = Registry("law")
"""Control laws by ``[law] kind``."""
LAWS.register(
    "bearing_only",
    "circform.laws.bearing_only:BearingOnlyLaw",
    fused="balancing",
    camera="balancing",
)
LAWS.register(
    "bearing_avoidance",
    "circform.laws.bearing_avoidance:BearingAvoidanceLaw",
    fused="balancing_spacing",
    camera="balancing_spacing",
)
LAWS.register(
    "bearing_pursuit", "circform.laws.bearing_pursuit:BearingPursuitLaw", camera="pursuit"
)
LAWS.register(
    "pursuit_avoidance",
    "circform.laws.pursuit_avoidance:PursuitAvoidanceLaw",
    camera="pursuit_avoidance",
)


def fused_variant(law: Any) -> str | None:
    """The fused kernel variant declared for ``law`` (``meta`` ``fused`` of the registered name
    of its exact class), or None. A subclass is not its parent's registration (it may change the
    formula): it declares its own or runs on the reference path."""
    name = LAWS.name_of(law)
    return LAWS.meta(name).get("fused") if name in LAWS else None
