"""circform: bearing-only control of balanced circular formations of ground robots.

Moshtagh, Michael, Jadbabaie, Daniilidis, "Bearing-only control laws for balanced circular
formations of ground robots". The layers (see docs/DESIGN.md): graphs -> sensing -> laws ->
dynamics -> sim -> analysis -> viz, with config/io, cli, sweep and ros around them.
"""

from circform.graphs import Graph, complete, directed_ring, from_adjacency, from_edges, ring
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw, balanced_d0
from circform.rotating import rotating_frame_law
from circform.sensing import IdealSensor, Measurements
from circform.sim import random_initial_states, simulate
from circform.trajectory import Trajectory

__version__ = "0.1.0"

__all__ = [
    "BearingAvoidanceLaw",
    "BearingOnlyLaw",
    "Graph",
    "IdealSensor",
    "Measurements",
    "Trajectory",
    "balanced_d0",
    "complete",
    "directed_ring",
    "from_adjacency",
    "from_edges",
    "random_initial_states",
    "ring",
    "rotating_frame_law",
    "simulate",
]
