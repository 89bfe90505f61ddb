"""Local stability of the balanced polygon for a law that sees through a camera.

The closed loop of unicycles (15) under a law fed by a noise-free camera (field of view, mounting
yaw and offset, occlusion; no pixel quantisation) is written in a frame co-rotating at ``omega0``
about the circle's centre, as :func:`circform.analysis.ring_theory.bearing_loop_rhs` does for the
ideal sensor::

    q' = v (cos psi, sin psi) - omega0 J q,      psi' = omega(camera(q, psi)) - omega0

The balanced polygon ``{N/d}`` of radius ``v/omega0`` is a fixed point when the law's command
there is ``omega0``; its Jacobian (central differences, all ``2 * 3N`` evaluations in one batch)
has three neutral symmetry modes (rotation about the centre: 0; translation of the circle:
``+-i omega0``). The verdict is :func:`~circform.analysis.ring_theory.stability_verdict` on the
rest. Near the polygon the visible set does not change (no bearing on a field-of-view edge) so
the Jacobian is the classical one; :func:`equilibrium_margin_deg` says how far from an edge the
polygon is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from circform.analysis.ring_theory import (
    BEARING_NEUTRAL_MODES,
    STABILITY_TOL,
    balanced_circle_state,
    co_rotating_rhs,
    numerical_jacobian,
    stability_verdict,
)
from circform.errors import ConfigError, require_positive
from circform.sensing.camera_model import CameraModel
from circform.sensing.camera_view import camera_view


def ideal_camera(camera: CameraModel) -> CameraModel:
    """``camera`` without noise, quantisation, detection losses or false detections."""
    return CameraModel(
        **{
            **camera.describe(),
            "offset_m": tuple(camera.offset_m),
            "centroid_noise_px": 0.0,
            "quantum_px": 0.0,
            "noise_deg": 0.0,
            "detect_half_px": 0.0,
            "width_noise_px": 0.0,
            "false_rate": 0.0,
        }
    )


def camera_loop_rhs(y: np.ndarray, law: Any, camera: CameraModel, n: int, v: float) -> np.ndarray:
    """The co-rotating closed loop (module docstring); ``y`` is ``(..., 3N)``.

    The law sees every robot its camera sees (the complete graph of potential neighbours), as
    the anonymous camera feeds it; ranges are the true ones when the law needs them.
    """
    x = np.asarray(y, dtype=float).reshape(-1, n, 3)
    view = camera_view(x, camera)
    rho = np.where(view.visible, view.rho, np.inf) if law.needs_range else None
    omega = law.omega(view.bearing, view.visible, rho)
    return co_rotating_rhs(x, omega, v, law.omega0).reshape(np.shape(y))


@dataclass(frozen=True)
class CameraEquilibrium:
    """The balanced polygon ``{n/d}`` under a camera-fed law and its linearisation.

    Attributes:
        residual: largest ``|rhs|`` at the polygon (0 when it is an equilibrium).
        eigenvalues: of the ``3N x 3N`` Jacobian, by decreasing real part.
        verdict: ``"stable"``, ``"marginal"`` or ``"unstable"`` (not an equilibrium: ``"none"``).
        decay_rate: ``-max Re`` over the non-symmetry modes (> 0: stable; per second).
        visible: how many robots each robot sees at the polygon.
        margin_deg: smallest angle between a seen or unseen robot and a field-of-view edge.
    """

    n: int
    d: int
    residual: float
    eigenvalues: np.ndarray
    verdict: str
    decay_rate: float
    visible: int
    margin_deg: float

    def as_row(self) -> dict[str, Any]:
        return {
            "n": self.n,
            "d": self.d,
            "residual": self.residual,
            "verdict": self.verdict,
            "decay_rate": self.decay_rate,
            "visible": self.visible,
            "margin_deg": self.margin_deg,
            "eigenvalues": [[float(e.real), float(e.imag)] for e in self.eigenvalues],
        }


def equilibrium_margin_deg(x: np.ndarray, camera: CameraModel) -> float:
    """Smallest angle (deg) of any robot from a field-of-view edge in states ``x`` ``(N, 3)``."""
    if camera.full_circle:
        return 180.0
    view = camera_view(np.asarray(x, dtype=float)[None], camera)
    n = x.shape[0]
    off = ~np.eye(n, dtype=bool)
    edge = np.abs(np.abs(view.angle[0][off]) - 0.5 * camera.fov)
    return float(np.degrees(edge.min()))


def camera_equilibrium(
    law: Any, camera: CameraModel, n: int, *, v: float, d: int = 1, tol: float | None = None
) -> CameraEquilibrium:
    """Linearise the camera-fed loop at the balanced polygon ``{n/d}`` (radius ``v/|omega0|``).

    Requires ``omega0 > 0`` (counter-clockwise; the clockwise case is its mirror image).
    """
    v = require_positive("v", v)
    if law.omega0 <= 0:
        raise ConfigError("law.omega0", law.omega0, "linearised for omega0 > 0 (mirror it)")
    cam = ideal_camera(camera)
    x0 = balanced_circle_state(n, d, v=v, omega0=law.omega0)
    y0 = x0.ravel()

    def f(batch: np.ndarray) -> np.ndarray:
        return camera_loop_rhs(batch, law, cam, n, v)

    residual = float(np.abs(f(y0[None])).max())
    jac = numerical_jacobian(f, y0)
    ev = np.linalg.eigvals(jac)
    ev = ev[np.argsort(-ev.real, kind="stable")]
    scale = getattr(law, "kappa", 1.0)
    tol = STABILITY_TOL * scale if tol is None else tol
    verdict = "none" if residual > 1e-9 else stability_verdict(ev, BEARING_NEUTRAL_MODES, tol)
    rest = _drop_symmetry(ev, law.omega0)
    visible = int(camera_view(x0[None], cam).visible[0].sum(axis=-1).min())
    return CameraEquilibrium(
        n=n,
        d=d,
        residual=residual,
        eigenvalues=ev,
        verdict=verdict,
        decay_rate=float(-max(e.real for e in rest)),
        visible=visible,
        margin_deg=equilibrium_margin_deg(x0, cam),
    )


def _drop_symmetry(ev: np.ndarray, omega0: float) -> list[complex]:
    rest = list(np.asarray(ev, dtype=complex))
    for target in (0.0, 1j * omega0, -1j * omega0):
        rest.pop(int(np.argmin(np.abs(np.asarray(rest) - target))))
    return rest


def stability_threshold(
    make_law: Any, camera: CameraModel, n: int, *, v: float, lo: float, hi: float, iters: int = 40
) -> float:
    """Smallest gain (bisection on ``[lo, hi]``) at which ``make_law(gain)`` is stable at
    ``{n/1}``; ``lo`` must be unstable and ``hi`` stable."""

    def stable(gain: float) -> bool:
        return camera_equilibrium(make_law(gain), camera, n, v=v).verdict == "stable"

    if stable(lo) or not stable(hi):
        raise ConfigError("gain range", (lo, hi), "needs an unstable lo and a stable hi")
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if stable(mid) else (mid, hi)
    return hi
