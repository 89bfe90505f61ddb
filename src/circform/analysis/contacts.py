"""Robot-robot contacts of a run, as events: what ``summary.json`` reports about collisions.

A plant with bodies (:class:`~circform.plants.mujoco.MujocoPlant`) records one row per step, trial
and pair of robots that touched in that step, with the normal impulse they exchanged
(``Trajectory.contacts``, fields ``t, trial, i, j, impulse``). A *contact event* is a maximal run
of consecutive steps in which the same pair touched: a collision, or two robots pressed together
for a while. Its impulse is the sum over its steps (N s), its duration the number of its steps
times ``dt``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

EVENT_DTYPE = np.dtype(
    [
        ("trial", np.int64),
        ("i", np.int64),
        ("j", np.int64),
        ("t_start", np.float64),
        ("t_end", np.float64),
        ("impulse", np.float64),
    ]
)
"""One contact event: trial, pair ``i < j``, the end times of its first and last step (s), and
its total normal impulse (N s)."""


def contact_events(contacts: np.ndarray, dt: float) -> np.ndarray:
    """Group per-step contact rows into events (see the module docstring).

    Args:
        contacts: rows with fields ``t, trial, i, j, impulse`` (``Trajectory.contacts``).
        dt: the step of the rows' times, s.

    Returns:
        An array of :data:`EVENT_DTYPE`, ordered by trial, pair and start time.
    """
    if contacts is None or len(contacts) == 0:
        return np.zeros(0, dtype=EVENT_DTYPE)
    order = np.lexsort((contacts["t"], contacts["j"], contacts["i"], contacts["trial"]))
    rows = contacts[order]
    steps = np.rint(rows["t"] / dt).astype(np.int64)
    same_pair = (
        (rows["trial"][1:] == rows["trial"][:-1])
        & (rows["i"][1:] == rows["i"][:-1])
        & (rows["j"][1:] == rows["j"][:-1])
    )
    starts = np.flatnonzero(np.r_[True, ~(same_pair & (np.diff(steps) == 1))])
    ends = np.r_[starts[1:], len(rows)] - 1
    events = np.zeros(len(starts), dtype=EVENT_DTYPE)
    for name in ("trial", "i", "j"):
        events[name] = rows[name][starts]
    events["t_start"] = rows["t"][starts]
    events["t_end"] = rows["t"][ends]
    events["impulse"] = np.add.reduceat(rows["impulse"], starts)
    return events


def contact_summary(traj: Any, trial: int) -> dict[str, Any]:
    """``contacts``, ``contact_time_s`` and ``max_contact_impulse_Ns`` of one trial.

    All three are None for a plant without bodies (the kinematic unicycle: ``contacts`` is
    None, or the plant's description says it has no contact model).
    """
    plant = traj.config.get("plant", {})
    if traj.contacts is None or plant.get("kind", "kinematic") == "kinematic":
        return {"contacts": None, "contact_time_s": None, "max_contact_impulse_Ns": None}
    dt = float(traj.config["sim"]["dt"])
    mine = traj.contacts[traj.contacts["trial"] == trial]
    events = contact_events(mine, dt)
    duration = (events["t_end"] - events["t_start"] + dt).sum() if len(events) else 0.0
    return {
        "contacts": int(len(events)),
        "contact_time_s": float(duration),
        "max_contact_impulse_Ns": float(events["impulse"].max()) if len(events) else 0.0,
    }
