"""Analysis: metrics of a run, convergence detection, and (later) theory and Monte Carlo."""

from circform.analysis.metrics import (
    center_spread,
    circle_centers,
    convergence,
    lyapunov_w,
    min_pairwise_distance,
    order_parameter,
    potential_energy,
    ring_polygon,
    ring_s,
)

__all__ = [
    "center_spread",
    "circle_centers",
    "convergence",
    "lyapunov_w",
    "min_pairwise_distance",
    "order_parameter",
    "potential_energy",
    "ring_polygon",
    "ring_s",
]
