"""Unicycle dynamics (eq. 15) and stateless integration steps.

State ``x`` has shape ``(B, N, 3)``: ``[px, py, theta]``. Speeds ``v`` are floats or ``(B, N)``
arrays (m/s), turn rates ``omega`` are ``(B, N)`` (rad/s).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from circform.angles import wrap

ARC_SMALL_TURN = 1e-6
"""Below this ``|omega dt|`` (rad) :func:`arc_step` uses a series, not ``sin(a)/omega``."""


def unicycle_rhs(x: np.ndarray, omega: np.ndarray, v: float | np.ndarray) -> np.ndarray:
    """Eq. (15): ``px' = v cos(theta)``, ``py' = v sin(theta)``, ``theta' = omega``."""
    theta = x[..., 2]
    return np.stack([v * np.cos(theta), v * np.sin(theta), omega * np.ones_like(theta)], axis=-1)


def rk4_step(
    f: Callable[[float, np.ndarray], np.ndarray], t: float, x: np.ndarray, dt: float
) -> np.ndarray:
    """One classical Runge-Kutta step of ``x' = f(t, x)``; holds no state."""
    k1 = f(t, x)
    k2 = f(t + dt / 2, x + (dt / 2) * k1)
    k3 = f(t + dt / 2, x + (dt / 2) * k2)
    k4 = f(t + dt, x + dt * k3)
    return x + (dt / 6) * (k1 + 2 * k2 + 2 * k3 + k4)


def arc_step(x: np.ndarray, omega: np.ndarray, v: float | np.ndarray, dt: float) -> np.ndarray:
    """Exact motion of a unicycle for ``dt`` seconds at constant ``v`` and ``omega``.

    The robot drives a circular arc of radius ``v/omega`` (a straight segment when ``omega`` is
    zero)::

        px(t+dt) = px + v dt [sin(th + w dt) - sin(th)] / (w dt)
        py(t+dt) = py - v dt [cos(th + w dt) - cos(th)] / (w dt)

    computed as ``v dt sinc-like`` factors that stay exact for small ``w dt``.
    """
    theta = x[..., 2]
    a = omega * dt
    half = 0.5 * a
    small = np.abs(a) < ARC_SMALL_TURN
    safe = np.where(small, 1.0, half)
    # chord factor sin(a/2)/(a/2), series 1 - a^2/24 for small a
    factor = np.where(small, 1.0 - half * half / 6.0, np.sin(safe) / safe)
    chord = v * dt * factor
    heading = theta + half
    out = np.empty_like(x)
    out[..., 0] = x[..., 0] + chord * np.cos(heading)
    out[..., 1] = x[..., 1] + chord * np.sin(heading)
    out[..., 2] = wrap(theta + a)
    return out
