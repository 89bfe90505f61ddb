"""Control laws: steering rates from measurements only, never from positions.

Each law is a small frozen dataclass. ``law(meas)`` maps :class:`~circform.sensing.Measurements`
to ``omega`` of shape ``(B, N)``; ``law.omega(bearing, valid, range)`` is the same pure function on
arrays with any leading axes, ``(..., K) -> (...)``, which the ROS controller calls for one robot.

Sign convention (see README, "The bearing convention"): ``beta_ij`` is the direction from robot
``i`` to robot ``j`` in ``i``'s body frame, and the balancing term carries ``sgn(omega0)`` so that
clockwise circling balances too.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from circform.errors import ConfigError, require_finite, require_positive
from circform.graphs import Graph
from circform.sensing import COINCIDENT_DISTANCE, Measurements


class Law(Protocol):
    """What the simulator, the ROS controller and the physics bridge call."""

    needs_range: bool
    omega0: float

    def __call__(self, meas: Measurements) -> np.ndarray: ...

    def omega(
        self, bearing: np.ndarray, valid: np.ndarray, range: np.ndarray | None = None
    ) -> np.ndarray: ...

    def describe(self) -> dict: ...


def _check_omega0(omega0: float) -> float:
    value = require_finite("law.omega0", omega0)
    if value == 0.0:
        raise ConfigError("law.omega0", omega0, "must be non-zero: the circle radius is v/|omega0|")
    return value


def _balancing_term(bearing: np.ndarray, valid: np.ndarray, omega0: float, kappa: float):
    """``-sgn(omega0) kappa sum_j cos(beta_ij)`` over valid slots: ``u_i`` of eq. (17)."""
    cos_sum = np.where(valid, np.cos(bearing), 0.0).sum(axis=-1)
    return -np.sign(omega0) * kappa * cos_sum


def potential(rho: np.ndarray, d0: float) -> np.ndarray:
    """Pair potential ``f_ij = d0/|r_ij| + log|r_ij|`` (Section IV); minimum at ``rho = d0``."""
    rho = np.asarray(rho, dtype=float)
    return d0 / rho + np.log(rho)


def potential_gradient_norm(rho: np.ndarray, d0: float) -> np.ndarray:
    """``mu_ij = 1/|r_ij| - d0/|r_ij|^2`` (eq. 19), signed: negative repels, positive attracts."""
    rho = np.asarray(rho, dtype=float)
    return 1.0 / rho - d0 / rho**2


@dataclass(frozen=True)
class BearingOnlyLaw:
    """Eq. (17): ``omega_i = omega0 - sgn(omega0) kappa sum_{j in N_i} cos(beta_ij)``.

    Attributes:
        omega0: nominal turn rate (rad/s); circle radius ``v/|omega0|``; sign sets the direction.
        kappa: balancing gain ``kappa > 0`` (rad/s).
    """

    omega0: float
    kappa: float
    needs_range = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "omega0", _check_omega0(self.omega0))
        object.__setattr__(self, "kappa", require_positive("law.kappa", self.kappa))

    def omega(
        self, bearing: np.ndarray, valid: np.ndarray, range: np.ndarray | None = None
    ) -> np.ndarray:
        """Turn rate from ``(..., K)`` bearings and validity; returns ``(...)``."""
        return self.omega0 + _balancing_term(bearing, valid, self.omega0, self.kappa)

    def __call__(self, meas: Measurements) -> np.ndarray:
        return self.omega(meas.bearing, meas.valid)

    def describe(self) -> dict:
        return {"kind": "bearing_only", "omega0": self.omega0, "kappa": self.kappa}


@dataclass(frozen=True)
class BearingAvoidanceLaw:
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
        object.__setattr__(self, "omega0", _check_omega0(self.omega0))
        object.__setattr__(self, "kappa", require_positive("law.kappa", self.kappa))
        object.__setattr__(self, "kappa_s", require_positive("law.kappa_s", self.kappa_s))
        object.__setattr__(self, "d0", require_positive("law.d0", self.d0))

    def omega(
        self, bearing: np.ndarray, valid: np.ndarray, range: np.ndarray | None = None
    ) -> np.ndarray:
        """Turn rate from ``(..., K)`` bearings, validity and ranges; returns ``(...)``."""
        if range is None:
            raise ConfigError("measurements.range", None, "the avoidance law (21) needs ranges")
        rho = np.where(valid, range, 1.0)
        mu = np.where(valid, potential_gradient_norm(rho, self.d0), 0.0)
        alpha = self.kappa_s * (mu * np.sin(bearing)).sum(axis=-1)
        return self.omega0 + _balancing_term(bearing, valid, self.omega0, self.kappa) + alpha

    def __call__(self, meas: Measurements) -> np.ndarray:
        return self.omega(meas.bearing, meas.valid, meas.range)

    def describe(self) -> dict:
        return {
            "kind": "bearing_avoidance",
            "omega0": self.omega0,
            "kappa": self.kappa,
            "kappa_s": self.kappa_s,
            "d0": self.d0,
        }


def rotating_frame_law(z: np.ndarray, kappa: float, graph: Graph) -> np.ndarray:
    """Eq. (3) in the rotating frame: ``u_i = -kappa sum_{j in N_i} <v_i, q_ij>``.

    ``z_i = omega0 (r_i - c_i) = -v_i_perp`` are unit vectors, ``v_i = J z_i`` (rotation by +90
    degrees), ``q_ij = (z_j - z_i)/|z_j - z_i|``. Coincident ``z`` give no term.

    Args:
        z: ``(B, N, 2)`` unit vectors.
        kappa: gain ``> 0``.
        graph: connectivity graph.

    Returns:
        ``u``: ``(B, N)``.
    """
    kappa = require_positive("law.kappa", kappa)
    z = np.asarray(z, dtype=float)
    table = graph.neighbor_table()
    slot = table >= 0
    safe = np.where(slot, table, np.arange(graph.n)[:, None])
    diff = z[:, safe, :] - z[:, :, None, :]
    dist = np.linalg.norm(diff, axis=-1)
    ok = slot[None] & (dist > COINCIDENT_DISTANCE)
    v = np.stack([-z[..., 1], z[..., 0]], axis=-1)
    inner = np.einsum("bnkc,bnc->bnk", diff, v) / np.where(ok, dist, 1.0)
    return -kappa * np.where(ok, inner, 0.0).sum(axis=-1)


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
    radius = require_positive("radius", radius)
    n = graph.n
    table = graph.neighbor_table()
    values = []
    for i in range(n):
        js = table[i][table[i] >= 0]
        s = np.abs(np.sin(np.pi * d * (js - i) / n))
        if np.any(s < 1e-12):
            raise ConfigError("d", d, f"polygon {{{n}/{d}}} puts neighbours at the same point")
        values.append(2 * radius * len(js) / np.sum(1.0 / s))
    values = np.asarray(values)
    if np.ptp(values) > 1e-9 * values.mean():
        warnings.warn("robots need different d0 on this graph; returning the mean", stacklevel=2)
    return float(values.mean())


def make_law(kind: str, **params: float) -> BearingOnlyLaw | BearingAvoidanceLaw:
    """Build a law by its config name: ``"bearing_only"`` (17) or ``"bearing_avoidance"`` (21)."""
    if kind == "bearing_only":
        return BearingOnlyLaw(**params)
    if kind == "bearing_avoidance":
        return BearingAvoidanceLaw(**params)
    raise ConfigError("law.kind", kind, "allowed: bearing_only, bearing_avoidance")
