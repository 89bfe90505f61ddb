"""Robustness of the laws to robots as they are: bearing noise, delay, field of view, dropout.

For a scenario (a run config, e.g. Fig. 8 or Fig. 9) the study replaces ``[sensing]`` by the
direct bearing sensor (:class:`circform.sensing.BearingSensor`) and varies one impairment at a
time from the ideal sensor (no noise, no delay, 360 degrees, no dropout), running ``seeds``
trials per point as one batched simulation. The trials of every point start from the same seeded
initial poses (common random numbers), so the points differ by the impairment only.

Per point it reports:

- ``balanced_rate``: fraction of trials that reach the paper's goal, a balanced formation on the
  circle of radius ``v/|omega0|`` (the scenario's ``[convergence]`` criteria: ``|p|`` and the
  spread of the circle centres ``c_i = r_i + (v/omega0) v_i_perp``, held for the dwell time);
- ``circular_rate``: fraction that settle on *some* common circle, balanced (``|p|`` within
  tolerance, every robot's distance to the centroid within ``center_spread_tol_m`` of the mean
  distance, held for the dwell time). A limited field of view hides the robots behind, the cosine
  terms of eq. (17) no longer cancel and the common circle grows; this rate tells that apart from
  a failure to form any circle;
- ``median_time_s``: median convergence time of the balanced trials (NaN when none);
- ``radius_m``: mean final distance of the robots to their centroid;
- ``visible``: mean number of neighbours each robot saw over the last tenth of the run.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from circform.analysis.metrics import ConvergenceCriteria, convergence, order_parameter
from circform.config import RunConfig, run_config
from circform.errors import ConfigError

AXES: dict[str, tuple[float, ...]] = {
    "noise_deg": (0.0, 1.0, 2.0, 5.0, 10.0),
    "delay_s": (0.0, 0.1, 0.2, 0.3, 0.5),
    "fov_deg": (360.0, 300.0, 270.0, 240.0, 180.0, 120.0, 90.0),
    "dropout": (0.0, 0.1, 0.2, 0.3, 0.4, 0.5),
}
"""The impairments and their default values (the first value of each is the ideal sensor)."""

NOMINAL = {"noise_deg": 0.0, "delay_s": 0.0, "fov_deg": 360.0, "dropout": 0.0}

COLUMNS = (
    "scenario",
    "axis",
    "value",
    "seeds",
    "balanced_rate",
    "circular_rate",
    "median_time_s",
    "radius_m",
    "visible",
)

TAIL_FRACTION = 0.1
"""The last tenth of a run, over which the visible-neighbour count is averaged."""


def point_config(cfg: RunConfig, sensing: dict[str, float], seeds: int) -> RunConfig:
    """``cfg`` with the bearing sensor ``sensing`` as ``[sensing]`` and ``seeds`` trials."""
    raw = cfg.to_dict()
    raw["robots"].pop("profile", None)  # already merged in
    raw["sensing"] = {"kind": "bearing", **sensing}
    raw["init"]["batch"] = seeds
    if raw["sim"]["integrator"] != "sampled":
        raw["sim"]["integrator"] = "sampled"
    return RunConfig.from_dict(raw, source=cfg.source)


def circular_convergence(
    t: np.ndarray, x: np.ndarray, criteria: ConvergenceCriteria
) -> tuple[np.ndarray, np.ndarray]:
    """Whether each trial settles balanced on a common circle of any radius, and that radius.

    Args:
        t: ``(T,)`` sample times.
        x: ``(B, T, N, 3)`` states.
        criteria: ``|p|`` tolerance, radial tolerance (``center_spread_tol_m``), dwell.

    Returns:
        ``(converged (B,) bool, final mean radius (B,) metres)``.
    """
    xy = x[..., :2]
    dist = np.linalg.norm(xy - xy.mean(axis=-2, keepdims=True), axis=-1)
    radial = np.abs(dist - dist.mean(axis=-1, keepdims=True)).max(axis=-1)
    ok = (order_parameter(x[..., 2]) <= criteria.order_parameter_tol) & (
        radial <= criteria.center_spread_tol_m
    )
    # a trial has converged when the samples of the last dwell_s seconds are all ok
    recent = t >= t[-1] - criteria.dwell_s
    converged = ok[:, recent].all(axis=-1) & (t[-1] - t[0] >= criteria.dwell_s)
    return converged, dist[:, -1].mean(axis=-1)


def run_point(
    cfg: RunConfig,
    sensing: dict[str, float],
    seeds: int,
    criteria: ConvergenceCriteria | None = None,
) -> dict[str, Any]:
    """One point of the study: ``seeds`` batched trials with the bearing sensor ``sensing``."""
    point = point_config(cfg, sensing, seeds)
    criteria = criteria or point.criteria()
    traj = run_config(point)
    omega0 = point.make_law().omega0
    conv = convergence(traj.t, traj.x, v=point.v, omega0=omega0, criteria=criteria)
    circular, radius = circular_convergence(traj.t, traj.x, criteria)
    times = conv["convergence_time_s"][conv["converged"]]
    tail = traj.t >= traj.t[-1] - TAIL_FRACTION * (traj.t[-1] - traj.t[0])
    return {
        "seeds": seeds,
        "balanced_rate": float(conv["converged"].mean()),
        "circular_rate": float(circular.mean()),
        "median_time_s": float(np.median(times)) if len(times) else math.nan,
        "radius_m": float(radius.mean()),
        "visible": float(traj.n_visible[:, tail].mean()),
    }


def robustness_study(
    cfg: RunConfig,
    *,
    scenario: str | None = None,
    axes: dict[str, Sequence[float]] | None = None,
    seeds: int = 16,
    criteria: ConvergenceCriteria | None = None,
    on_point: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Success rate and convergence time of ``cfg`` against each impairment, one at a time.

    Args:
        cfg: the scenario.
        scenario: its name in the rows (default ``cfg``'s ``name`` or source file stem).
        axes: impairment -> values (default :data:`AXES`); keys from :data:`NOMINAL`.
        seeds: trials per point (batched).
        criteria: convergence criteria (default: the scenario's ``[convergence]``).
        on_point: called with each row as it is computed (progress reporting).

    Returns:
        Rows with the keys of :data:`COLUMNS`.
    """
    axes = dict(AXES if axes is None else axes)
    for name in axes:
        if name not in NOMINAL:
            raise ConfigError("robustness.axis", name, f"allowed: {', '.join(NOMINAL)}")
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ConfigError("robustness.seeds", seeds, "must be an integer >= 1")
    name = scenario or cfg.data.get("name") or "scenario"
    cache: dict[tuple, dict[str, Any]] = {}
    rows = []
    for axis, values in axes.items():
        for value in values:
            sensing = {**NOMINAL, axis: float(value)}
            key = tuple(sorted(sensing.items()))
            if key not in cache:
                cache[key] = run_point(cfg, sensing, seeds, criteria)
            row = {"scenario": name, "axis": axis, "value": float(value), **cache[key]}
            rows.append(row)
            if on_point is not None:
                on_point(row)
    return rows


def breaking_points(rows: list[dict[str, Any]], *, rate: float = 0.5) -> dict[tuple, Any]:
    """Per ``(scenario, axis)``, the first value at which ``balanced_rate`` falls below ``rate``.

    ``None`` when the law holds over the whole range.
    """
    out: dict[tuple, Any] = {}
    for row in rows:
        key = (row["scenario"], row["axis"])
        out.setdefault(key, None)
        if out[key] is None and row["balanced_rate"] < rate:
            out[key] = row["value"]
    return out
