"""Which laws the compiled camera kernel runs, by declaration, and their parameter vectors.

A law is compiled with the camera when its registration in :data:`circform.laws.LAWS` declares a
camera variant (``meta`` ``camera=NAME``, a key of :data:`CAMERA_LAWS`), as ``fused=`` declares
the ideal-sensor variant for :mod:`circform.fast.backend`. Nothing here checks a law's type: the
variant names the attributes it reads. The kernel's formulas
(:mod:`~circform.fast.camera_lanes`), with ``s = sgn(omega0)`` and the sums over the seen
neighbour slots::

    balancing            omega0 - s kappa sum cos(beta)                                   (17)
    balancing_spacing    (17) + kappa_s sum (1/rho - d0/rho^2) sin(beta)                  (21)
    pursuit              omega0 + kappa e(beta*)               (omega_search if none seen)
    pursuit_avoidance    pursuit + kappa_c sum max(0, 1/rho - 1/d_s) (1 + cos beta)/2 g(beta)

(``beta*`` the first seen bearing counter-clockwise from the cut, ``g = -s`` where
``s beta >= split``, ``+s`` otherwise; the bearing error ``e`` is ``wrap(beta* - target)`` for
``error = "wrap"`` and ``s (((s beta* - cut) mod 2 pi) + cut) - target`` for ``error = "arc"``,
slot ``arc`` 0 or 1; :mod:`circform.laws.bearing_pursuit`, :mod:`circform.laws.pursuit_avoidance`.)
A declared law must equal its reference run to round-off (tests/test_camera_fast.py).

A slot's ``convert`` may refuse a value it has no formula for (:class:`Choice` raises
:class:`NotCompiled`): :func:`law_unsupported` then names the attribute, its value and what the
kernel runs.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from circform.fast.camera_lanes import LAW17, LAW21, PURSUIT, PURSUIT_AVOID
from circform.laws.registry import LAWS

LAW_SLOTS = (
    "omega0", "kappa", "kappa_s", "d0", "target", "cut", "search", "sgn", "inv_safety",
    "kappa_c", "split", "arc",
)  # fmt: skip
"""The kernel's law parameter vector ``lawp``, by slot (unused slots are 0)."""


class NotCompiled(ValueError):
    """A law attribute's value that the kernel has no formula for."""


def _same(value: float) -> float:
    return float(value)


@dataclass(frozen=True)
class Choice:
    """A string attribute as a slot: the index of its value in ``values`` (else
    :class:`NotCompiled`)."""

    values: tuple[str, ...]

    def __call__(self, value: Any) -> float:
        if value not in self.values:
            raise NotCompiled(f"{value!r} (the compiled formula takes {', '.join(self.values)})")
        return float(self.values.index(value))


def _inverse(value: float) -> float:
    return 1.0 / value


@dataclass(frozen=True)
class CameraVariant:
    """A law formula of the camera kernel: its ``kind`` and, per ``lawp`` slot it uses, the law
    attribute it reads (a dotted path reads a part, e.g. ``pursuit.search_rate``) and how
    (``params``: ``(slot, attribute, convert)``)."""

    kind: int
    params: tuple[tuple[str, str, Callable[[Any], float]], ...]
    needs_range: bool

    def law_params(self, law: Any) -> np.ndarray:
        """``lawp`` of ``law`` (slot order :data:`LAW_SLOTS`; ``sgn`` from ``omega0``)."""
        values = dict.fromkeys(LAW_SLOTS, 0.0)
        for slot, attribute, convert in self.params:
            values[slot] = convert(operator.attrgetter(attribute)(law))
        values["sgn"] = math.copysign(1.0, values["omega0"])
        return np.array([values[slot] for slot in LAW_SLOTS], dtype=np.float64)


_BALANCING = (("omega0", "omega0", _same), ("kappa", "kappa", _same))
_PURSUIT = (
    ("omega0", "omega0", _same),
    ("kappa", "kappa", _same),
    ("target", "target_bearing", _same),
    ("cut", "cut_deg", math.radians),
    ("search", "search_rate", _same),
    ("arc", "error", Choice(("wrap", "arc"))),  # the bearing error's branch cut
)
CAMERA_LAWS = {
    "balancing": CameraVariant(LAW17, _BALANCING, needs_range=False),
    "balancing_spacing": CameraVariant(
        LAW21, (*_BALANCING, ("kappa_s", "kappa_s", _same), ("d0", "d0", _same)), True
    ),
    "pursuit": CameraVariant(PURSUIT, _PURSUIT, needs_range=False),
    "pursuit_avoidance": CameraVariant(
        PURSUIT_AVOID,
        (
            *((slot, f"pursuit.{name}", convert) for slot, name, convert in _PURSUIT),
            ("inv_safety", "safety_m", _inverse),
            ("kappa_c", "kappa_c", _same),
            ("split", "split_deg", math.radians),
        ),
        needs_range=True,
    ),
}
"""The camera kernel's law variants by name (a law declares one: ``camera=NAME``)."""


def camera_variant_name(law: Any) -> str | None:
    """The camera variant declared for ``law`` (``meta`` ``camera`` of the registered name of its
    exact class), or None. A subclass declares its own (it may change the formula)."""
    name = LAWS.name_of(law)
    return LAWS.meta(name).get("camera") if name in LAWS else None


def law_unsupported(law: Any) -> str | None:
    """Why the camera kernel cannot run ``law`` (None: it can)."""
    name = camera_variant_name(law)
    if name not in CAMERA_LAWS:
        declared = "no camera variant declared" if name is None else f"unknown variant {name!r}"
        return f"law {type(law).__name__} ({declared}; see circform.laws.registry)"
    if CAMERA_LAWS[name].needs_range != bool(law.needs_range):
        return f"law {type(law).__name__} (needs_range disagrees with variant {name!r})"
    variant = CAMERA_LAWS[name]
    for _, attribute, convert in variant.params:
        try:
            convert(operator.attrgetter(attribute)(law))
        except NotCompiled as refused:
            return f"law.{attribute.rsplit('.', 1)[-1]} {refused}"
    return None


def camera_law(law: Any) -> tuple[np.ndarray, int]:
    """``(lawp, kind)`` of a law that declares a camera variant (:func:`law_unsupported` None)."""
    variant = CAMERA_LAWS[camera_variant_name(law)]
    return variant.law_params(law), variant.kind
