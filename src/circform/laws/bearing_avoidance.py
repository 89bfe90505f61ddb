"""Law (21): bearing balancing plus the spacing term of the potential (19)-(20)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from circform.errors import ConfigError, ConfigTypeError, as_int, require_positive
from circform.graphs import Graph
from circform.laws.base import (
    BaseLaw,
    balancing_term,
    check_omega0,
    potential_gradient_norm,
)
from circform.registry import take_params


@dataclass(frozen=True)
class BearingAvoidanceLaw(BaseLaw):
    """Eq. (21): ``omega_i = omega0 + u_i + alpha_i`` with the spacing term (20)::

        u_i     = -sgn(omega0) kappa sum_j cos(beta_ij)                  (17)
        alpha_i = kappa_s sum_j mu(rho_ij) sin(beta_ij),  mu = 1/rho - d0/rho^2   (19)-(20)

    ``sin(beta_ij) = <v_i_perp, q_ij>`` in the body frame. The bearing part needs bearings only;
    the spacing part needs ranges too.

    Attributes:
        omega0: nominal turn rate (rad/s).
        kappa: balancing gain ``kappa_b > 0``.
        kappa_s: spacing gain ``kappa_s > 0`` (rad m / s).
        d0: desired distance of the potential (metres); see :func:`balanced_d0`.
    """

    omega0: float
    kappa: float
    kappa_s: float
    d0: float
    needs_range = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "omega0", check_omega0(self.omega0))
        object.__setattr__(self, "kappa", require_positive("law.kappa", self.kappa))
        object.__setattr__(self, "kappa_s", require_positive("law.kappa_s", self.kappa_s))
        object.__setattr__(self, "d0", require_positive("law.d0", self.d0))

    @classmethod
    def from_config(cls, params: dict[str, Any], ctx: Any) -> BearingAvoidanceLaw:
        """``[law] kind = "bearing_avoidance"``: ``omega0``, ``kappa``, ``kappa_s``, ``d0``
        (metres, or ``"balanced"``: :func:`balanced_d0` of the run's graph and radius, with
        ``polygon_d`` (1) the polygon index)."""
        p = take_params(
            params,
            "law",
            "bearing_avoidance",
            ("omega0", "kappa", "kappa_s", "d0", "polygon_d"),
            required=("omega0", "kappa", "kappa_s", "d0"),
        )
        polygon_d = p.pop("polygon_d", 1)
        polygon_d = as_int("law.polygon_d", polygon_d, minimum=1)  # {N/d}, d >= 1
        if p["d0"] == "balanced":
            if ctx is None:
                raise ConfigError("law.d0", "balanced", "needs the run's graph; give metres")
            omega0 = check_omega0(p["omega0"])
            radius = ctx.section("robots")["v"] / abs(omega0)
            p["d0"] = balanced_d0(ctx.make_graph(), radius, int(polygon_d))
        elif isinstance(p["d0"], str):
            raise ConfigError("law.d0", p["d0"], "expected metres > 0 or 'balanced'")
        return cls(**p)

    def _omega(
        self, bearing: np.ndarray, valid: np.ndarray, range: np.ndarray | None = None
    ) -> np.ndarray:
        if range is None:
            raise ConfigError("measurements.range", None, "the avoidance law (21) needs ranges")
        rho = np.where(valid, range, 1.0)
        mu = np.where(valid, potential_gradient_norm(rho, self.d0), 0.0)
        sin_b = np.where(valid, np.sin(bearing), 0.0)  # an invalid slot's bearing is ignored
        alpha = self.kappa_s * (mu * sin_b).sum(axis=-1)
        return self.omega0 + balancing_term(bearing, valid, self.omega0, self.kappa) + alpha

    def describe(self) -> dict:
        return {
            "kind": "bearing_avoidance",
            "omega0": self.omega0,
            "kappa": self.kappa,
            "kappa_s": self.kappa_s,
            "d0": self.d0,
        }


def balanced_d0(graph: Graph, radius: float, d: int = 1) -> float:
    """The ``d0`` that makes the balanced ``{N/d}`` circle of ``radius`` an equilibrium of (21).

    On a balanced circle the spacing force on each robot is radial by symmetry, so ``alpha_i`` is
    a constant that would change the circle radius away from ``v/omega0``. Choosing ``d0`` so that
    the radial component vanishes keeps the radius. Robot ``i`` sits at phase ``2 pi d i / N``;
    with ``m_i`` neighbours at chord lengths ``l_ij = 2 R s_ij``, ``s_ij = |sin(pi d (j-i)/N)|``::

        d0 = 2 R m_i / sum_j 1/s_ij

    Args:
        graph: connectivity graph (undirected, so the tangential forces cancel).
        radius: circle radius ``v/|omega0|`` in metres.
        d: polygon index (``d = 1`` for the complete graph; any order gives the same pairs).

    Returns:
        ``d0`` in metres.
    """
    if not isinstance(graph, Graph):
        raise ConfigTypeError("graph", type(graph).__name__, "expected a circform.graphs.Graph")
    radius = require_positive("radius", radius)
    n = graph.n
    d = as_int("law.polygon_d", d, minimum=1)
    if d >= n:
        raise ConfigError(
            "law.polygon_d", d, f"the polygon {{{n}/d}} has d in 1..{n - 1} (robots.n = {n})"
        )
    if graph.kind == "complete":  # every robot sees all others: one row, never an N x N table
        rows = [(0, np.arange(1, n))]
    else:
        table = graph.neighbor_table()
        rows = [(i, table[i][table[i] >= 0]) for i in range(n)]
    values = []
    for i, js in rows:
        if len(js) == 0:
            raise ConfigError(
                "law.d0",
                "balanced",
                f"robot {i} sees no neighbour on this graph; give d0 in metres",
            )
        s = np.abs(np.sin(np.pi * d * (js - i) / n))
        if np.any(s < 1e-12):
            raise ConfigError(
                "law.polygon_d", d, f"polygon {{{n}/{d}}} puts neighbours at the same point"
            )
        values.append(2 * radius * len(js) / np.sum(1.0 / s))
    values = np.asarray(values)
    if np.ptp(values) > 1e-9 * values.mean():
        warnings.warn("robots need different d0 on this graph; returning the mean", stacklevel=2)
    return float(values.mean())
