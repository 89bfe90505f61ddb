"""Sensing: from the true state to what each robot can measure.

A robot measures, for each neighbour slot of the graph, the bearing ``beta_ij`` of the neighbour in
its own body frame (x forward, y to the left) and, where the law needs it (avoidance, eq. 21), the
range ``|r_ij|``. The convention, checked against Theorem 3.3 by simulation (see README)::

    beta_ij = atan2(y_j - y_i, x_j - x_i) - theta_i          (eq. 16, direction from i to j)

The paper prints ``atan2(y_i - y_j, x_i - x_j) - theta_i``; with law (17) as printed and
``omega0 > 0`` that sign drives the circle centres apart.

Two robots closer than :data:`COINCIDENT_DISTANCE` have no bearing: the slot is marked invalid
(the neighbour is not seen at that instant, so it adds nothing to the law) and the event is
counted. No NaN leaves this module.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from circform.angles import wrap
from circform.errors import StateError
from circform.graphs import Graph

COINCIDENT_DISTANCE = 1e-9
"""Below this distance (metres) two robots are taken to be at the same point: no bearing."""


@dataclass(frozen=True, eq=False)
class Measurements:
    """What every robot measures at one instant.

    Attributes:
        bearing: ``(B, N, K)`` radians in (-pi, pi], bearing of slot ``k`` in robot ``i``'s frame.
        valid: ``(B, N, K)`` bool, True where robot ``i`` sees the neighbour in slot ``k``.
        range: ``(B, N, K)`` metres, or None when the law does not need ranges.
        neighbors: ``(N, K)`` int64 robot index of each slot (``-1`` padding).
    Invalid slots hold ``bearing = 0`` and ``range = inf``.
    """

    bearing: np.ndarray
    valid: np.ndarray
    range: np.ndarray | None
    neighbors: np.ndarray
    coincident: np.ndarray | None = field(default=None, repr=False)
    """``(B,)`` number of coincident pairs met in this measurement (diagnostic)."""
    mislabeled: np.ndarray | None = field(default=None, repr=False)
    """``(B, N, K)`` bool, the seen slots whose detection came from another robot than the
    slot's neighbour (a marker misread, an association swap, a false detection taken as a
    neighbour); None when the sensor cannot get an identity wrong. Ground truth for the record
    (``Trajectory.mislabeled``), never read by a law."""

    @property
    def n_visible(self) -> np.ndarray:
        """``(B, N)`` number of neighbours each robot sees."""
        return self.valid.sum(axis=-1)


def relative_geometry(
    x: np.ndarray, table: np.ndarray, targets: np.ndarray | None = None
) -> tuple[np.ndarray, ...]:
    """Bearing, range and validity of every neighbour slot from true states.

    Args:
        x: ``(B, N, 3)`` states (the observers' poses).
        table: ``(N, K)`` neighbour table.
        targets: ``(B, N, 2)`` positions at which the neighbours are seen (default: the true
            positions ``x[..., :2]``; the tracking pipeline passes tracked positions here).

    Returns:
        ``(bearing, rng, valid, coincident)``: ``(B, N, K)`` arrays and ``(B,)`` counts.
    """
    targets = x if targets is None else targets
    slot = table >= 0
    safe = np.where(slot, table, np.arange(table.shape[0])[:, None])
    dx = targets[:, safe, 0] - x[:, :, None, 0]
    dy = targets[:, safe, 1] - x[:, :, None, 1]
    dist = np.hypot(dx, dy)
    close = slot[None] & (dist < COINCIDENT_DISTANCE)
    valid = slot[None] & ~close
    bearing = np.where(valid, wrap(np.arctan2(dy, dx) - x[:, :, None, 2]), 0.0)
    dist = np.where(valid, dist, np.inf)
    return bearing, dist, valid, close.sum(axis=(1, 2))


def bearings_from_positions(
    pose: np.ndarray, neighbor_xy: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bearings and ranges of neighbours from one robot's pose, as the paper's robots do (Sec. V).

    Each robot knows its own pose ``(x, y, theta)`` and the positions of its neighbours (from the
    tracker) and computes ``beta_ij`` by eq. (16) in the convention of this module.

    Args:
        pose: ``(3,)`` own pose.
        neighbor_xy: ``(K, 2)`` neighbour positions.

    Returns:
        ``(bearing, rng, valid)``, each ``(K,)``.
    """
    pose = np.asarray(pose, dtype=float)
    xy = np.asarray(neighbor_xy, dtype=float).reshape(-1, 2)
    if pose.shape != (3,) or not np.all(np.isfinite(pose)):
        raise StateError(f"pose: got {pose.tolist()}; expected 3 finite numbers (x, y, theta)")
    if not np.all(np.isfinite(xy)):
        raise StateError(f"neighbor_xy: got {xy.tolist()}; positions must be finite")
    x = np.concatenate([pose[None], np.column_stack([xy, np.zeros(len(xy))])])[None]
    table = np.arange(1, len(xy) + 1, dtype=np.int64)[None, :]
    table = np.concatenate([table, np.full((len(xy), len(xy)), -1, dtype=np.int64)])
    bearing, dist, valid, _ = relative_geometry(x, table)
    return bearing[0, 0], dist[0, 0], valid[0, 0]


class Sensor(Protocol):
    """The interface every sensing model implements (ideal, noisy, EKF, field of view, delay)."""

    stateless: bool
    """True when ``measure`` depends on the current state only (may run at RK4 stages)."""

    def reset(
        self, x0: np.ndarray, graph: Graph, rng: np.random.Generator, *, with_range: bool
    ) -> None:
        """Start a run from the initial states ``x0`` ``(B, N, 3)``."""

    def measure(self, t: float, x: np.ndarray, u_applied: np.ndarray | None) -> Measurements:
        """Measurements at time ``t`` for true states ``x``; ``u_applied`` ``(B, N, 2)`` is the
        ``[v, omega]`` applied since the previous call (odometry), None at the first call."""
