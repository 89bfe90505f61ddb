"""Balanced equilibria of the ring and their local stability (Section III-C, Theorem 3.5).

A ring of ``N`` robots has one balanced equilibrium per polygon ``{N/d}``, ``d = 1..N-1``: the
robots sit on one circle with relative phase ``phi0 = 2 pi d / N`` between ring neighbours
(Section II-B). This module linearises three closed loops at each of them:

1. **The phase model (11)** of the proof of Theorem 3.5, ``theta' = kappa B sin(B^T theta)``, whose
   Jacobian the paper gives as ``J = kappa cos(phi0) B B^T``: stable exactly when
   ``phi0 in (pi/2, 3 pi/2)``, i.e. ``d in (N/4, 3N/4)``. Computed from the formula *and* by
   central finite differences of :func:`phase_model_rhs`; the two agree to round-off.
2. **The exact rotating-frame law (3)**, ``theta_i' = u_i`` with ``u`` from
   :func:`circform.rotating.rotating_frame_law` (the ``1/|z_ij|`` weights kept). Its Jacobian is
   ``-(kappa/2) |sin(phi0/2)| L_ring``: negative semidefinite for *every* ``d``, so under (3) every
   splay is locally stable. The paper's ``J`` is the phase model's, not this one.
3. **The bearing law (17) on real unicycles** (positions and headings, eq. 15), linearised in a
   frame that co-rotates with the formation. Three modes are neutral by symmetry (rotation: 0;
   translation of the circle: ``+-i omega0``). Its stable set is *smaller* than Theorem 3.5's:
   only ``d = N/2`` (even ``N``) or ``d = (N +- 1)/2`` (odd ``N``), which are also the only
   polygons Monte Carlo runs of (17) converge to (:mod:`circform.studies.roa`). The other
   polygons of Theorem 3.5's set are unstable (e.g. ``{7/2}``) or marginal, with one neutral
   pair ``+-i omega0`` more than the symmetries (``{4/1}``, ``{6/2}``, ``{8/3}``, ``{10/4}``).
   Marginal is not neutral: near them the headings stay locked while the centre spread ``s``
   shrinks algebraically, ``ds/dt = -c s^3`` (``s ~ t^(-1/2)``), far too slowly to converge
   within any practical horizon (:mod:`circform.studies.marginal_decay`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from circform.errors import ConfigError, require_positive
from circform.graphs import Graph, ring
from circform.laws import BearingOnlyLaw
from circform.rotating import rotating_frame_rhs
from circform.sensing import ideal_measurements

FD_STEP = 1e-6
"""Step (rad or m) of the central finite differences."""

STABILITY_TOL = 1e-6
"""Eigenvalues with real part within ``STABILITY_TOL * kappa`` of zero count as neutral."""

BEARING_NEUTRAL_MODES = 3
"""Symmetry modes of the co-rotating unicycle loop: rotation (0) and translation (+-i omega0)."""


def splay_phases(n: int, d: int) -> np.ndarray:
    """Rotating-frame angles ``theta_k = k phi0``, ``phi0 = 2 pi d / n``, of polygon ``{n/d}``."""
    if isinstance(d, bool) or not isinstance(d, int | np.integer) or not 1 <= d <= n - 1:
        raise ConfigError("d", d, f"a polygon {{{n}/d}} needs an integer d in 1..{n - 1}")
    return np.arange(n) * (2 * np.pi * d / n)


def phase_model_rhs(theta: np.ndarray, kappa: float, graph: Graph) -> np.ndarray:
    """Eq. (11): ``theta_i' = kappa sum_{j in N_i} sin(theta_i - theta_j)``.

    That is ``theta' = kappa B sin(B^T theta)``, summed over neighbour slots (not built from B).

    Law (3) with the ``1/|z_ij|`` weights dropped, on the angles ``z_i = (cos theta_i, sin
    theta_i)`` of the rotating frame. ``theta`` is ``(..., N)``.
    """
    table = graph.neighbor_table()
    slot = table >= 0
    safe = np.where(slot, table, np.arange(graph.n)[:, None])
    theta = np.asarray(theta, dtype=float)
    terms = np.sin(theta[..., :, None] - theta[..., safe])
    return kappa * np.where(slot, terms, 0.0).sum(axis=-1)


def bearing_loop_rhs(y: np.ndarray, law: BearingOnlyLaw, graph: Graph, v: float) -> np.ndarray:
    """Unicycles (15) under law (17) in a frame rotating at ``omega0`` about the origin.

    With ``p = R(omega0 t) q`` and ``theta = psi + omega0 t`` the closed loop is autonomous::

        q' = v (cos psi, sin psi) - omega0 J q,     psi' = omega(meas(q, psi)) - omega0

    (``J`` the rotation by +90 degrees; bearings do not change under a common rotation). A
    balanced circle of radius ``v/omega0`` about the origin is a fixed point.

    Args:
        y: ``(..., 3N)`` flattened states ``[qx, qy, psi]`` per robot.
    """
    x = np.asarray(y, dtype=float).reshape(-1, graph.n, 3)
    omega = law(ideal_measurements(x, graph))
    return co_rotating_rhs(x, omega, v, law.omega0).reshape(np.shape(y))


def co_rotating_rhs(x: np.ndarray, omega: np.ndarray, v: float, omega0: float) -> np.ndarray:
    """``(q', psi')`` of unicycles ``x`` ``(..., N, 3)`` turning at ``omega`` ``(..., N)``, in the
    frame rotating at ``omega0`` (see :func:`bearing_loop_rhs`)."""
    out = np.empty_like(x)
    out[..., 0] = v * np.cos(x[..., 2]) + omega0 * x[..., 1]
    out[..., 1] = v * np.sin(x[..., 2]) - omega0 * x[..., 0]
    out[..., 2] = omega - omega0
    return out


def balanced_circle_state(n: int, d: int, *, v: float, omega0: float) -> np.ndarray:
    """``(N, 3)`` poses of polygon ``{n/d}`` on the circle of radius ``v/|omega0|`` about 0."""
    phase = splay_phases(n, d)
    radius = v / abs(omega0)
    heading = phase + np.sign(omega0) * np.pi / 2
    return np.stack([radius * np.cos(phase), radius * np.sin(phase), heading], axis=-1)


def numerical_jacobian(
    f: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, *, step: float = FD_STEP
) -> np.ndarray:
    """Central finite differences ``J[:, k] = (f(x0 + h e_k) - f(x0 - h e_k)) / 2h``.

    All ``2 n`` evaluations go through ``f`` as one batch ``(2n, n)``.
    """
    x0 = np.asarray(x0, dtype=float)
    n = x0.size
    eye = np.eye(n) * step
    batch = np.concatenate([x0[None] + eye, x0[None] - eye])
    values = np.asarray(f(batch)).reshape(2 * n, -1)
    return ((values[:n] - values[n:]) / (2 * step)).T


def stability_verdict(eigenvalues: np.ndarray, neutral: int, tol: float) -> str:
    """Verdict of the linearisation, modulo ``neutral`` symmetry modes.

    ``"unstable"`` when some eigenvalue has ``Re > tol``; ``"stable"`` (locally exponentially,
    transversally to the symmetry orbit) when exactly ``neutral`` eigenvalues have ``|Re| <= tol``
    and all others ``Re < -tol``; otherwise ``"marginal"`` (more neutral modes than symmetries:
    the linearisation decides nothing).
    """
    re = np.sort(np.real(eigenvalues))[::-1]
    if re[0] > tol:
        return "unstable"
    if len(re) == neutral or re[neutral] < -tol:
        return "stable"
    return "marginal"


def top_real_part_beyond(eigenvalues: np.ndarray, symmetry: list[complex]) -> float:
    """Largest real part once the eigenvalue nearest each ``symmetry`` value is set aside."""
    rest = list(np.asarray(eigenvalues, dtype=complex))
    for target in symmetry:
        rest.pop(int(np.argmin(np.abs(np.asarray(rest) - target))))
    return float(max(e.real for e in rest)) if rest else 0.0


@dataclass(frozen=True)
class RingEquilibrium:
    """One balanced equilibrium ``{n/d}`` of the ring and its linearisations.

    ``eigenvalues_analytic`` are those of the paper's ``kappa cos(phi0) B B^T`` and
    ``eigenvalues_numeric`` those of the finite-difference Jacobian of the phase model (11) (both
    real, ascending); ``stable`` is the phase model's verdict (Theorem 3.5). ``exact_*`` are law
    (3)'s, ``bearing_*`` the unicycle closed loop (17)'s (complex, by decreasing real part); the
    verdicts are those of :func:`stability_verdict`.
    """

    n: int
    d: int
    phi0: float
    jacobian_analytic: np.ndarray
    jacobian_numeric: np.ndarray
    eigenvalues_analytic: np.ndarray
    eigenvalues_numeric: np.ndarray
    stable: bool
    verdict: str
    exact_eigenvalues: np.ndarray
    exact_verdict: str
    bearing_eigenvalues: np.ndarray | None
    bearing_verdict: str | None
    bearing_top_real_part: float | None

    @property
    def max_abs_error(self) -> float:
        """Largest entry of ``|J_analytic - J_numeric|``."""
        return float(np.max(np.abs(self.jacobian_analytic - self.jacobian_numeric)))

    def as_row(self) -> dict[str, Any]:
        """JSON-able: ``n, d, phi0, eigenvalues_analytic, eigenvalues_numeric, stable`` and more."""
        row: dict[str, Any] = {
            "n": self.n,
            "d": self.d,
            "phi0": self.phi0,
            "eigenvalues_analytic": self.eigenvalues_analytic.tolist(),
            "eigenvalues_numeric": self.eigenvalues_numeric.tolist(),
            "stable": self.stable,
            "jacobian_max_abs_error": self.max_abs_error,
            "verdict": self.verdict,
            "exact_law3_eigenvalues": self.exact_eigenvalues.tolist(),
            "exact_law3_verdict": self.exact_verdict,
        }
        if self.bearing_eigenvalues is not None:
            row["bearing_law17_eigenvalues"] = [
                [float(e.real), float(e.imag)] for e in self.bearing_eigenvalues
            ]
            row["bearing_law17_top_real_part"] = self.bearing_top_real_part
            row["bearing_law17_verdict"] = self.bearing_verdict
        return row


def ring_equilibrium(
    n: int,
    d: int,
    *,
    kappa: float = 1.0,
    bearing_loop: bool = True,
    v: float = 0.2,
    omega0: float = 0.2,
    bearing_kappa: float = 0.1,
) -> RingEquilibrium:
    """Linearise the ring's closed loops at polygon ``{n/d}``.

    Args:
        n: robots (``>= 3``).
        d: polygon index, ``1..n-1``.
        kappa: gain of the phase model (11) and of law (3).
        bearing_loop: also linearise the unicycle loop under (17) (``3n x 3n``).
        v, omega0, bearing_kappa: speed, turn rate and gain of that loop.
    """
    kappa = require_positive("kappa", kappa)
    graph = ring(n)
    theta0 = splay_phases(n, d)
    phi0 = float(2 * np.pi * d / n)
    incidence = graph.incidence()
    j_analytic = kappa * np.cos(phi0) * incidence @ incidence.T
    j_numeric = numerical_jacobian(lambda th: phase_model_rhs(th, kappa, graph), theta0)
    eig_analytic = np.linalg.eigvalsh(j_analytic)
    eig_numeric = np.sort(np.linalg.eigvals(j_numeric).real)
    tol = STABILITY_TOL * kappa
    j_exact = numerical_jacobian(lambda th: rotating_frame_rhs(th, kappa, graph), theta0)
    eig_exact = np.sort(np.linalg.eigvals(j_exact).real)
    verdict = stability_verdict(eig_analytic, 1, tol)
    bearing_eigs: np.ndarray | None = None
    bearing_verdict: str | None = None
    bearing_top: float | None = None
    if bearing_loop:
        law = BearingOnlyLaw(omega0=omega0, kappa=bearing_kappa)
        y0 = balanced_circle_state(n, d, v=v, omega0=omega0).ravel()
        j_bearing = numerical_jacobian(lambda y: bearing_loop_rhs(y, law, graph, v), y0)
        bearing_eigs = np.linalg.eigvals(j_bearing)
        bearing_eigs = bearing_eigs[np.argsort(-bearing_eigs.real, kind="stable")]
        bearing_top = top_real_part_beyond(bearing_eigs, [0.0, 1j * omega0, -1j * omega0])
        bearing_verdict = stability_verdict(
            bearing_eigs, BEARING_NEUTRAL_MODES, STABILITY_TOL * bearing_kappa
        )
    return RingEquilibrium(
        n=n,
        d=d,
        phi0=phi0,
        jacobian_analytic=j_analytic,
        jacobian_numeric=j_numeric,
        eigenvalues_analytic=eig_analytic,
        eigenvalues_numeric=eig_numeric,
        stable=verdict == "stable",
        verdict=verdict,
        exact_eigenvalues=eig_exact,
        exact_verdict=stability_verdict(eig_exact, 1, tol),
        bearing_eigenvalues=bearing_eigs,
        bearing_verdict=bearing_verdict,
        bearing_top_real_part=bearing_top,
    )


def ring_equilibria(n: int, **kwargs: Any) -> list[RingEquilibrium]:
    """:func:`ring_equilibrium` for every ``d = 1..n-1``."""
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 3:
        raise ConfigError("n", n, "a ring needs an integer number of robots >= 3")
    return [ring_equilibrium(int(n), d, **kwargs) for d in range(1, n)]


def theorem_stable_set(n: int) -> list[int]:
    """Theorem 3.5's stable polygons: ``pi/2 < 2 pi d/n < 3 pi/2``, i.e. ``n/4 < d < 3n/4``."""
    return [d for d in range(1, n) if n < 4 * d < 3 * n]
