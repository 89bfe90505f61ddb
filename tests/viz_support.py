"""Synthetic trajectories with closed-form poses for the viz tests (no simulation needed)."""

from __future__ import annotations

import numpy as np

from circform.trajectory import Trajectory

V, OMEGA0 = 0.2, 0.2  # radius 1 m


def circle_config(n: int, *, name: str = "synthetic", graph: str = "complete") -> dict:
    return {
        "schema": "circform.run/1",
        "name": name,
        "graph": {"kind": graph, "n": n},
        "law": {"kind": "bearing_only", "omega0": OMEGA0, "kappa": 0.1},
        "sensor": {"kind": "ideal"},
        "sim": {"v": V, "dt": 0.1, "t_final": 0.0, "integrator": "rk4"},
        "convergence": {"order_parameter_tol": 0.05, "center_spread_tol_m": 0.1, "dwell_s": 5.0},
    }


def make_trajectory(t: np.ndarray, x: np.ndarray, config: dict) -> Trajectory:
    """A Trajectory of given samples ``t`` (T,) and states ``x`` (B, T, N, 3)."""
    b, t_count, n, _ = x.shape
    config = dict(config)
    config["sim"] = dict(config["sim"], t_final=float(t[-1]))
    return Trajectory(
        t=t,
        x=x,
        omega=np.full((b, t_count, n), OMEGA0),
        n_visible=np.full((b, t_count, n), n - 1, dtype=np.int32),
        coincident_events=np.zeros(b, dtype=np.int64),
        config=config,
    )


def balanced_circle(n: int, *, t_final: float = 40.0, dt: float = 0.1, centre=(0.0, 0.0)):
    """``n`` robots evenly spaced on the 1 m circle about ``centre``, circling at ``omega0``
    (converged from t = 0; closest approach ``2 sin(pi/n)``)."""
    t = np.arange(0.0, t_final + dt / 2, dt)
    phase = 2 * np.pi * np.arange(n) / n + OMEGA0 * t[:, None]
    x = np.empty((1, len(t), n, 3))
    x[0, ..., 0] = centre[0] + np.cos(phase)
    x[0, ..., 1] = centre[1] + np.sin(phase)
    x[0, ..., 2] = np.angle(np.exp(1j * (phase + np.pi / 2)))
    return make_trajectory(t, x, circle_config(n))


def parked(positions: np.ndarray, headings: np.ndarray, *, t_final: float = 10.0, dt: float = 1.0):
    """Robots standing at ``positions`` (N, 2) with ``headings`` (N,) for the whole run."""
    t = np.arange(0.0, t_final + dt / 2, dt)
    n = len(positions)
    x = np.empty((1, len(t), n, 3))
    x[0, :, :, :2] = positions
    x[0, :, :, 2] = headings
    return make_trajectory(t, x, circle_config(n, name="parked"))
