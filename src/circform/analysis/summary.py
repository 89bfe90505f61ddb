"""The per-run summary (``summary.json``) computed from a Trajectory and its embedded config."""

from __future__ import annotations

from typing import Any

import numpy as np

from circform.analysis.contacts import contact_summary
from circform.analysis.metrics import (
    ConvergenceCriteria,
    convergence,
    min_pairwise_distance,
    potential_energy,
    ring_polygon,
)
from circform.graphs import Graph, graph_from_description
from circform.laws import balanced_d0

SUMMARY_KEYS = (
    "n",
    "graph",
    "converged",
    "convergence_time_s",
    "final_order_parameter",
    "final_center_spread_m",
    "min_pairwise_distance_m",
    "final_polygon_d",
    "potential_energy_monotone",
    "contacts",
    "contact_time_s",
    "max_contact_impulse_Ns",
    "steps",
    "wall_time_s",
)

ENERGY_TRANSIENT_FRACTION = 0.2
"""The first fifth of a run is the transient the monotone-energy check ignores."""

ENERGY_INCREASE_TOL = 0.01
"""Largest rise of the potential energy between samples, relative to its range over the run,
that still counts as 'monotone'. Under (21) the approach to the formation is oscillatory, so the
energy wobbles by a fraction of a percent around a decreasing envelope (see README)."""


def graph_of(traj: Any) -> Graph:
    """The graph a trajectory ran on, rebuilt from its description."""
    return graph_from_description(traj.config["graph"])


def criteria_of(traj: Any) -> ConvergenceCriteria:
    return ConvergenceCriteria(**traj.config.get("convergence", {}))


def energy_d0(traj: Any, graph: Graph) -> float:
    """The ``d0`` for energy plots: the law's, else the config's ``analysis.d0``, else balanced."""
    law = traj.config["law"]
    if "d0" in law:
        return float(law["d0"])
    if "d0" in traj.config.get("analysis", {}):
        return float(traj.config["analysis"]["d0"])
    return balanced_d0(graph, traj.config["sim"]["v"] / abs(law["omega0"]))


def energy_monotone(energy: np.ndarray, t: np.ndarray) -> bool:
    """Whether ``energy`` ``(T,)`` never rises by more than ``ENERGY_INCREASE_TOL`` of its range
    between two samples after the transient (the first ``ENERGY_TRANSIENT_FRACTION`` of the run)."""
    start = np.searchsorted(t, t[0] + ENERGY_TRANSIENT_FRACTION * (t[-1] - t[0]))
    tail = energy[start:]
    if len(tail) < 2:
        return True
    scale = max(float(np.ptp(energy)), 1e-12)
    return bool(np.max(np.diff(tail)) <= ENERGY_INCREASE_TOL * scale)


def summarize(
    traj: Any, *, trial: int = 0, criteria: ConvergenceCriteria | None = None
) -> dict[str, Any]:
    """The summary of one trial: exactly the keys of :data:`SUMMARY_KEYS`."""
    return summarize_all(traj, criteria=criteria)[trial]


def summarize_all(traj: Any, *, criteria: ConvergenceCriteria | None = None) -> list[dict]:
    """One summary dict per trial of a (batched) trajectory."""
    graph = graph_of(traj)
    law = traj.config["law"]
    v = traj.config["sim"]["v"]
    criteria = criteria or criteria_of(traj)
    conv = convergence(traj.t, traj.x, v=v, omega0=law["omega0"], criteria=criteria)
    final = traj.x[:, -1]
    d0 = energy_d0(traj, graph)
    out = []
    for b in range(traj.batch):
        polygon_d = None
        if graph.is_cycle and conv["converged"][b]:
            polygon_d, _ = ring_polygon(final[b, :, 2])
        monotone = None
        if law.get("d0") is not None:  # a law with a spacing potential (eq. 18)
            energy = potential_energy(traj.x[b], graph, d0)
            monotone = energy_monotone(energy, traj.t)
        t_conv = conv["convergence_time_s"][b]
        out.append(
            {
                "n": traj.n,
                "graph": graph.kind,
                "converged": bool(conv["converged"][b]),
                "convergence_time_s": None if np.isnan(t_conv) else float(t_conv),
                "final_order_parameter": float(conv["order_parameter"][b, -1]),
                "final_center_spread_m": float(conv["center_spread_m"][b, -1]),
                "min_pairwise_distance_m": float(min_pairwise_distance(traj.x[b]).min()),
                "final_polygon_d": polygon_d,
                "potential_energy_monotone": monotone,
                **contact_summary(traj, b),  # None without bodies (the kinematic plant)
                "steps": int(round(traj.t[-1] / traj.config["sim"]["dt"])),
                "wall_time_s": float(traj.wall_time_s),
            }
        )
    return out
