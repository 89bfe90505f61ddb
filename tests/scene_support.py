"""Helpers of the scene tests: the metrics by circform.analysis, yaw of a decoded quaternion."""

from __future__ import annotations

import math

import numpy as np

from circform.analysis.metrics import center_spread, order_parameter, potential_energy
from circform.analysis.summary import energy_d0, graph_of


def analysis_metrics(traj, trial: int = 0) -> dict[str, np.ndarray]:
    """``(T,)`` |p|, centre spread and potential energy of a trial, by circform.analysis."""
    x = traj.x[trial]
    graph = graph_of(traj)
    v, omega0 = traj.config["sim"]["v"], traj.config["law"]["omega0"]
    return {
        "order_parameter": order_parameter(x[..., 2]),
        "center_spread_m": center_spread(x, v, omega0),
        "potential_energy": potential_energy(x, graph, energy_d0(traj, graph)),
    }


def yaw(q) -> float:
    """Yaw (rad) of a decoded quaternion message (any object with x, y, z, w)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def angle_error(a: float, b: float) -> float:
    """``|a - b|`` wrapped to [0, pi]."""
    return abs(math.atan2(math.sin(a - b), math.cos(a - b)))
