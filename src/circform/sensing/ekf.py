"""The per-robot extended Kalman filter of the paper's Section V, vectorised over robots.

Each robot estimates its own pose ``m = (x, y, theta)`` with covariance ``P`` by fusing wheel
odometry with the overhead tracker's pose measurements:

- predict with the unicycle (eq. 15) driven by odometry ``(v, omega)`` held for ``dt`` (the exact
  arc of :func:`circform.dynamics.arc_step`)::

      m <- f(m, u, dt),   P <- F P F^T + G Q G^T,   F = df/dm,  G = df/du

  where ``Q`` is the covariance of the odometry speeds. Wheel encoders with independent rim-speed
  errors of standard deviation ``sigma_w`` on each wheel of a drive with wheel base ``b`` give
  ``v = (v_r + v_l)/2`` and ``omega = (v_r - v_l)/b``, so ``Q = sigma_w^2 diag(1/2, 2/b^2)``.
- update with a tracker pose ``z = pose + n``, ``n ~ N(0, R)``, ``H = I``, the heading innovation
  wrapped to (-pi, pi]; Joseph form for ``P``.

All functions are pure and take ``(..., 3)`` means and ``(..., 3, 3)`` covariances.
"""

from __future__ import annotations

import numpy as np

from circform.angles import wrap
from circform.dynamics import arc_step


def odometry_covariance(wheel_std_mps: float, wheel_base_m: float) -> np.ndarray:
    """``(2, 2)`` covariance of odometry ``(v, omega)`` from per-wheel rim-speed noise."""
    s2 = wheel_std_mps**2
    return np.diag([s2 / 2.0, 2.0 * s2 / wheel_base_m**2])


def tracker_covariance(position_std_m: float, heading_std_rad: float) -> np.ndarray:
    """``(3, 3)`` covariance ``R`` of a tracker pose measurement."""
    return np.diag([position_std_m**2, position_std_m**2, heading_std_rad**2])


def predict(
    mean: np.ndarray, cov: np.ndarray, u: np.ndarray, dt: float, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """EKF prediction over ``dt`` seconds with odometry ``u = (v, omega)``.

    Args:
        mean: ``(..., 3)`` pose estimates.
        cov: ``(..., 3, 3)`` covariances.
        u: ``(..., 2)`` odometry speeds, held over ``dt``.
        dt: seconds.
        q: ``(2, 2)`` odometry covariance.

    Returns:
        ``(mean, cov)`` after the motion.
    """
    v, omega = u[..., 0], u[..., 1]
    new = arc_step(mean, omega, v, dt)
    heading = mean[..., 2] + 0.5 * omega * dt
    # the arc moves the robot along its chord (dx, dy) = chord * (cos, sin)(heading)
    dx = new[..., 0] - mean[..., 0]
    dy = new[..., 1] - mean[..., 1]
    shape = mean.shape[:-1]
    jac_f = np.broadcast_to(np.eye(3), (*shape, 3, 3)).copy()
    jac_f[..., 0, 2] = -dy
    jac_f[..., 1, 2] = dx
    jac_g = np.zeros((*shape, 3, 2))
    cos_h, sin_h = np.cos(heading), np.sin(heading)
    jac_g[..., 0, 0] = dt * cos_h
    jac_g[..., 1, 0] = dt * sin_h
    # first-order effect of a turn-rate error: the heading of the chord turns by dt/2 per rad/s
    jac_g[..., 0, 1] = -0.5 * dt * dy
    jac_g[..., 1, 1] = 0.5 * dt * dx
    jac_g[..., 2, 1] = dt
    cov = jac_f @ cov @ np.swapaxes(jac_f, -1, -2) + jac_g @ q @ np.swapaxes(jac_g, -1, -2)
    return new, cov


def update(
    mean: np.ndarray, cov: np.ndarray, z: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """EKF update with a full pose measurement ``z`` ``(..., 3)`` of covariance ``r`` ``(3, 3)``.

    ``r`` must be positive definite (the tracking sensor handles exact tracking separately).
    """
    innovation = z - mean
    innovation[..., 2] = wrap(innovation[..., 2])
    s = cov + r
    # K = P S^-1 (S and P symmetric): solve S K^T = P
    gain = np.swapaxes(np.linalg.solve(s, cov), -1, -2)
    new = mean + np.einsum("...ij,...j->...i", gain, innovation)
    new[..., 2] = wrap(new[..., 2])
    eye_minus = np.eye(3) - gain
    cov = eye_minus @ cov @ np.swapaxes(eye_minus, -1, -2) + gain @ r @ np.swapaxes(gain, -1, -2)
    return new, 0.5 * (cov + np.swapaxes(cov, -1, -2))


def nees(error: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Normalised estimation error squared ``e^T P^-1 e``; ``(..., 3)`` errors, heading wrapped."""
    e = np.array(error, dtype=float, copy=True)
    e[..., 2] = wrap(e[..., 2])
    return np.einsum("...i,...i->...", e, np.linalg.solve(cov, e[..., None])[..., 0])
