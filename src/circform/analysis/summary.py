"""The per-run summary (``summary.json``) computed from a Trajectory and its embedded config."""

from __future__ import annotations

from typing import Any

import numpy as np

from circform.analysis.contacts import contact_summary
from circform.analysis.energy import energy_rise
from circform.analysis.identities import mislabel_counts, mislabel_summary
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
    "status",
    "status_reason",
    "n",
    "graph",
    "converged",
    "convergence_time_s",
    "final_order_parameter",
    "final_center_spread_m",
    "min_pairwise_distance_m",
    "final_polygon_d",
    "potential_energy_monotone",
    "potential_energy_rise",
    "contacts",
    "contact_time_s",
    "max_contact_impulse_Ns",
    "mislabeled",
    "steps",
    "wall_time_s",
)


RUN_STATUSES = ("ok", "interrupted", "stopped early", "degraded")
"""What ``summary.json``'s ``status`` says of a run; ``status_reason`` says why (null for ok):

- ``ok``: the run ran to its end;
- ``interrupted``: a stop signal (Ctrl-C, SIGTERM, SIGHUP) stopped it and what was computed so
  far was written (a live run); the reason is the trajectory's ``interrupted at t = 12.3 s ...``;
- ``stopped early``: it ended before ``t_final`` for another reason (a non-finite state, a ROS
  node that died, a launcher whose parent ended); the reason is the trajectory's status
  (``stopped: non-finite state at t = ...``);
- ``degraded``: it ran to its end, but not as configured (ROS: robots stood still, stopped by a
  safety timeout); the reason says what and how long.

The first three mirror ``trajectory.npz``'s ``status`` (``"ok"`` or why the run stopped,
:func:`run_status`); ``degraded`` is set by the writer that knows it (:func:`mark_degraded`)."""


def run_status(status: str) -> str:
    """The :data:`RUN_STATUSES` entry of a trajectory's ``status`` text."""
    if status == "ok":
        return "ok"
    if status.startswith("interrupted"):
        return "interrupted"
    if status.startswith("degraded"):
        return "degraded"
    return "stopped early"


def mark_degraded(summary: dict[str, Any], reason: str) -> dict[str, Any]:
    """``summary`` of a run that ended but not as configured: ``status`` ``degraded`` with
    ``reason``, unless it already says the run did not end (interrupted, stopped early)."""
    if summary.get("status", "ok") == "ok":
        summary["status"], summary["status_reason"] = "degraded", reason
    return summary


def graph_of(traj: Any) -> Graph:
    """The graph a trajectory ran on, rebuilt from its description."""
    return graph_from_description(traj.config["graph"])


def criteria_of(traj: Any) -> ConvergenceCriteria:
    return ConvergenceCriteria(**traj.config.get("convergence", {}))


def energy_d0(traj: Any, graph: Graph) -> float:
    """The ``d0`` for energy plots: the law's, else the config's ``analysis.d0``, else balanced."""
    law = traj.config["law"]
    if law.get("d0") is not None:
        return float(law["d0"])
    if (traj.config.get("analysis") or {}).get("d0") is not None:  # a config fills in None
        return float(traj.config["analysis"]["d0"])
    return balanced_d0(graph, traj.config["sim"]["v"] / abs(law["omega0"]))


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
    identities = mislabel_counts(traj)  # None unless the sensor can get identities wrong
    out = []
    for b in range(traj.batch):
        polygon_d = None
        if graph.is_cycle and conv["converged"][b]:
            polygon_d, _ = ring_polygon(final[b, :, 2])
        rise = None
        if law.get("d0") is not None:  # a law with a spacing potential (eq. 18)
            rise = energy_rise(potential_energy(traj.x[b], graph, d0), traj.t)
        t_conv = conv["convergence_time_s"][b]
        out.append(
            {
                "status": run_status(traj.status),
                "status_reason": None if traj.status == "ok" else traj.status,
                "n": traj.n,
                "graph": graph.kind,
                "converged": bool(conv["converged"][b]),
                "convergence_time_s": None if np.isnan(t_conv) else float(t_conv),
                "final_order_parameter": float(conv["order_parameter"][b, -1]),
                "final_center_spread_m": float(conv["center_spread_m"][b, -1]),
                "min_pairwise_distance_m": float(min_pairwise_distance(traj.x[b]).min()),
                "final_polygon_d": polygon_d,
                "potential_energy_monotone": None if rise is None else rise.monotone,
                "potential_energy_rise": None if rise is None else rise.as_dict(),
                **contact_summary(traj, b),  # None without bodies (the kinematic plant)
                "mislabeled": mislabel_summary(identities, b),
                "steps": int(round(traj.t[-1] / traj.config["sim"]["dt"])),
                "wall_time_s": float(traj.wall_time_s),
            }
        )
    return out
