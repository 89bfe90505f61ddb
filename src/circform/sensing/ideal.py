"""The paper's ideal sensing: exact bearings (and ranges) of every graph neighbour."""

from __future__ import annotations

import numpy as np

from circform.graphs import Graph
from circform.sensing.base import Measurements, relative_geometry
from circform.sensing.slot import SlotSensor


class IdealSensor(SlotSensor):
    """Exact bearings of every graph neighbour, no noise, no delay (the paper's Sections III-IV).

    ``[sensing] kind = "ideal"`` (the default); takes only ``delay_s``.
    """

    stateless = True

    def measure(self, t: float, x: np.ndarray, u_applied: np.ndarray | None = None) -> Measurements:
        table = self.table()
        bearing, dist, valid, coincident = relative_geometry(x, table)
        return Measurements(bearing, valid, dist if self._with_range else None, table, coincident)

    def describe(self) -> dict:
        return {"kind": "ideal"}


def ideal_measurements(x: np.ndarray, graph: Graph, *, with_range: bool = False) -> Measurements:
    """Exact bearings (and ranges) of every graph neighbour: the paper's ideal sensing."""
    table = graph.neighbor_table()
    bearing, dist, valid, coincident = relative_geometry(x, table)
    return Measurements(bearing, valid, dist if with_range else None, table, coincident)
