"""Bearing pursuit with collision avoidance from the markers' apparent size.

The bearing pursuit law (:mod:`circform.laws.bearing_pursuit`) balances five robots with a 90
deg camera but lets bodies touch during the transient. Robots are discs; a camera measures the
bearing of each marker it sees and, from the marker's width in pixels, its monocular range
``rho_hat``. This law adds a repulsive turn, in the spirit of the spacing term (19)-(21) of the
paper but one-sided (it only repels, and only inside a safety distance ``d_s``)::

    omega_i = pursuit_i + kappa_c sum_{j seen} phi(rho_ij) w(beta_ij) g(beta_ij)
    phi(rho) = max(0, 1/rho - 1/d_s)                (0 beyond d_s, growing as 1/rho close in)
    w(beta)  = (1 + cos beta) / 2                   (1 ahead, 1/2 abeam, 0 behind)
    g(beta)  = -sgn(omega0)  if sgn(omega0) beta >= split,  +sgn(omega0) otherwise

so a robot close ahead-left (for ``omega0 > 0``) makes robot ``i`` turn right and one close
ahead-right makes it turn left; a robot dead ahead (between ``split`` and 0) counts as left, so
two robots meeting head-on both turn right and pass each other left to left. ``pursuit_i`` is the
bearing pursuit command.

**The balanced polygon stays an equilibrium, with the same linearisation.** At the polygon
``{N/1}`` of radius ``R = v/omega0`` the nearest robots are the neighbours at the chord
``2 R sin(pi/N)`` (1.176 m for N = 5, R = 1 m); for ``d_s`` below it, ``phi = 0`` in a
neighbourhood of the polygon, so the avoidance term and its derivatives vanish there: the
equilibrium and the Jacobian are those of bearing pursuit (``camera_equilibrium`` checks it,
:func:`max_safety_distance` gives the bound). Needs ranges: ``needs_range = True`` (monocular).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from circform.errors import ConfigError, require_finite, require_positive
from circform.laws.base import BaseLaw
from circform.laws.bearing_pursuit import BearingPursuitLaw
from circform.registry import take_params


def max_safety_distance(n: int, radius: float) -> float:
    """The chord ``2 R sin(pi/n)``: the nearest distance between robots at the ``{n/1}``
    polygon; a safety distance below it keeps the polygon's equilibrium and linearisation."""
    return 2.0 * require_positive("radius", radius) * math.sin(math.pi / n)


@dataclass(frozen=True)
class PursuitAvoidanceLaw(BaseLaw):
    """Bearing pursuit plus a one-sided repulsive turn (module docstring).

    Attributes:
        omega0, kappa, n, cut_deg, omega_search, error: the bearing pursuit law's
            (:class:`~circform.laws.bearing_pursuit.BearingPursuitLaw`).
        safety_m: safety distance ``d_s`` (metres) inside which a seen robot repels.
        kappa_c: avoidance gain (rad m / s).
        split_deg: bearing (degrees, mirrored for ``omega0 < 0``) that divides "turn away to
            the right" from "to the left"; slightly negative so that head-on means right.
    """

    omega0: float
    kappa: float
    n: int
    safety_m: float = 0.8
    kappa_c: float = 1.0
    split_deg: float = -5.0
    cut_deg: float = -90.0
    omega_search: float | None = None
    error: str = "wrap"
    needs_range = True
    range_slots_checked = False  # a detection without a usable range adds no repulsion

    def __post_init__(self) -> None:
        pursuit = BearingPursuitLaw(
            self.omega0, self.kappa, self.n, self.cut_deg, self.omega_search, self.error
        )
        object.__setattr__(self, "omega0", pursuit.omega0)
        object.__setattr__(self, "kappa", pursuit.kappa)
        object.__setattr__(self, "n", pursuit.n)
        object.__setattr__(self, "cut_deg", pursuit.cut_deg)
        object.__setattr__(self, "omega_search", pursuit.omega_search)
        object.__setattr__(self, "safety_m", require_positive("law.safety_m", self.safety_m))
        object.__setattr__(self, "kappa_c", require_positive("law.kappa_c", self.kappa_c))
        split = require_finite("law.split_deg", self.split_deg)
        if not -90.0 <= split <= 90.0:
            raise ConfigError("law.split_deg", self.split_deg, "degrees in [-90, 90]")
        object.__setattr__(self, "split_deg", split)
        object.__setattr__(self, "_pursuit", pursuit)

    @classmethod
    def from_config(cls, params: dict[str, Any], ctx: Any) -> PursuitAvoidanceLaw:
        """``[law] kind = "pursuit_avoidance"``: the pursuit keys (``omega0``, ``kappa``,
        ``cut_deg``, ``omega_search``, ``error``, ``n``) and ``safety_m``, ``kappa_c``,
        ``split_deg``."""
        keys = ("omega0", "kappa", "cut_deg", "omega_search", "error", "n")
        p = take_params(
            params,
            "law",
            "pursuit_avoidance",
            (*keys, "safety_m", "kappa_c", "split_deg"),
            required=("omega0", "kappa"),
        )
        base = BearingPursuitLaw.from_config({k: p[k] for k in keys if k in p}, ctx)
        extra = {k: p[k] for k in ("safety_m", "kappa_c", "split_deg") if k in p}
        law = cls(
            base.omega0,
            base.kappa,
            base.n,
            cut_deg=base.cut_deg,
            omega_search=base.omega_search,
            error=base.error,
            **extra,
        )
        if getattr(ctx, "section", None) is not None:
            radius = ctx.section("robots")["v"] / abs(law.omega0)
            bound = max_safety_distance(law.n, radius)
            if law.safety_m >= bound:
                raise ConfigError(
                    "law.safety_m",
                    law.safety_m,
                    f"below the polygon's chord 2 R sin(pi/N) = {bound:.3f} m (else the "
                    "balanced formation is not an equilibrium)",
                )
        return law

    @property
    def pursuit(self) -> BearingPursuitLaw:
        """The bearing pursuit part."""
        return self._pursuit  # type: ignore[attr-defined]

    @property
    def target_bearing(self) -> float:
        return self.pursuit.target_bearing

    def avoidance(self, bearing: np.ndarray, valid: np.ndarray, range: np.ndarray) -> np.ndarray:
        """The repulsive turn ``(...)`` from ``(..., K)`` bearings, validity and ranges."""
        s = math.copysign(1.0, self.omega0)
        rho = np.where(valid, np.asarray(range, dtype=float), np.inf)
        rho = np.where(np.isfinite(rho) & (rho > 0), rho, np.inf)
        phi = np.maximum(0.0, 1.0 / rho - 1.0 / self.safety_m)
        weight = 0.5 * (1.0 + np.cos(bearing))
        left = s * np.asarray(bearing) >= math.radians(self.split_deg)
        away = np.where(left, -s, s)
        return self.kappa_c * np.where(valid, phi * weight * away, 0.0).sum(axis=-1)

    def _omega(
        self, bearing: np.ndarray, valid: np.ndarray, range: np.ndarray | None = None
    ) -> np.ndarray:
        """Turn rate from ``(..., K)`` bearings, validity and (monocular) ranges."""
        if range is None:
            raise ConfigError("measurements.range", None, "the pursuit avoidance law needs ranges")
        bearing = np.asarray(bearing, dtype=float)
        valid = np.asarray(valid, dtype=bool)
        base = self.pursuit._omega(bearing, valid)
        if bearing.shape[-1] == 0:
            return base
        return base + self.avoidance(bearing, valid, range)

    def describe(self) -> dict:
        return {
            **self.pursuit.describe(),
            "kind": "pursuit_avoidance",
            "safety_m": self.safety_m,
            "kappa_c": self.kappa_c,
            "split_deg": self.split_deg,
        }
