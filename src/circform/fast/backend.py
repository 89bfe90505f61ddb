"""The compiled backend ``"numba"``: what it handles, how it picks threads, what it returns.

It handles the ideal sensor with the laws (17) and (21) on every graph kind, both integrators and
the ``|omega| <= omega_max`` limit, and returns ``None`` for anything else (stateful or noisy
sensors, custom actuators, other laws), so that :func:`circform.sim.simulate` with
``backend="auto"`` falls back to the NumPy reference path.

Threads by size: a parallel launch costs microseconds, more than a whole step of five robots.

- many small trials: one call, trials spread over threads, each trial's loop serial;
- one large swarm: the pair sums of each evaluation are split over threads (tiles for the
  complete graph, robot blocks for a neighbour table);
- otherwise: one serial call.

Either way every number depends only on the inputs, never on the thread count.
"""

from __future__ import annotations

import math
import time

import numpy as np

from circform.dynamics import OmegaLimit
from circform.fast.kernels_complete import TilePlan
from circform.fast.loops import COMPLETE, TABLE, run_trial, run_trials
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw
from circform.progress import Progress
from circform.sensing import IdealSensor
from circform.trajectory import Trajectory

PARALLEL_MIN_ROBOTS_COMPLETE = 384
"""Complete graphs from this size split each evaluation over threads."""
PARALLEL_MIN_ROBOTS_TABLE = 50_000
"""Neighbour-table graphs from this size split each evaluation over threads."""


def unsupported(problem) -> str | None:
    """Why the compiled path cannot run ``problem`` (None: it can)."""
    if type(problem.sensor) is not IdealSensor:
        return f"sensor {type(problem.sensor).__name__} (only IdealSensor is compiled)"
    if type(problem.law) not in (BearingOnlyLaw, BearingAvoidanceLaw):
        return f"law {type(problem.law).__name__} (only eq. 17 and 21 are compiled)"
    actuator = getattr(problem, "actuator", None)
    if actuator is not None and type(actuator) is not OmegaLimit:
        return f"actuator {type(actuator).__name__} (only the omega limit is compiled)"
    if problem.x0.dtype != np.float64:
        return f"dtype {problem.x0.dtype}"
    return None


def _omega_max(problem) -> float:
    actuator = getattr(problem, "actuator", None)
    if actuator is not None:
        return float(actuator.omega_max)
    return float(problem.omega_max)


def graph_arrays(graph) -> tuple:
    """The graph as the kernels take it: ``(kind, table, tile plan...)`` and out-degrees."""
    n = graph.n
    if graph.kind == "complete":
        plan = TilePlan(n)
        sums, counts = plan.buffers()
        table = np.zeros((1, 1), dtype=np.int64)
        packed = (COMPLETE, table, plan.size, plan.ti, plan.tj, plan.index, sums, counts)
        return packed, np.full(n, n - 1, dtype=np.int64)
    table = np.ascontiguousarray(graph.neighbor_table(), dtype=np.int64)
    none = np.zeros(1, dtype=np.int64)
    packed = (
        TABLE, table, 1, none, none, np.zeros((1, 1), dtype=np.int64),
        np.zeros((1, 4, 1)), np.zeros((1, 2, 1), dtype=np.int64),
    )  # fmt: skip
    return packed, (table >= 0).sum(axis=1).astype(np.int64)


def choose_parallel(graph) -> bool:
    """Whether one evaluation of this graph is big enough to split over threads."""
    limit = PARALLEL_MIN_ROBOTS_COMPLETE if graph.kind == "complete" else PARALLEL_MIN_ROBOTS_TABLE
    return graph.n >= limit


def run(problem, *, parallel: bool | None = None) -> Trajectory | None:
    """Run ``problem`` (a :class:`circform.sim.Problem`) compiled; None when not handled.

    Args:
        parallel: force splitting each evaluation over threads (True) or not (False); default by
            size (:func:`choose_parallel`). The numbers are the same either way.
    """
    if unsupported(problem) is not None:
        return None
    started = time.perf_counter()
    p = problem
    law = p.law
    avoid = isinstance(law, BearingAvoidanceLaw)
    omega_max = _omega_max(p)
    prm = np.array(
        [
            law.omega0,
            -math.copysign(1.0, law.omega0) * law.kappa,
            law.kappa_s if avoid else 0.0,
            law.d0 if avoid else 0.0,
            p.v,
            p.dt,
            omega_max if math.isfinite(omega_max) else 0.0,
        ]
    )
    flags = np.array([avoid, math.isfinite(omega_max)])
    graph, deg = graph_arrays(p.graph)
    rec = p.record_steps().astype(np.int64)
    x0 = np.ascontiguousarray(p.x0, dtype=np.float64)
    batch, n = x0.shape[0], x0.shape[1]
    xs = np.empty((batch, len(rec), n, 3))
    oms = np.empty((batch, len(rec), n))
    vis = np.zeros((batch, len(rec), n), dtype=np.int32)
    rk4 = p.integrator == "rk4"
    split = choose_parallel(p.graph) if parallel is None else parallel
    common = (deg, prm, flags, rk4, p.control_every, p.n_steps, rec)
    progress = Progress(batch, enabled=p.progress, label="simulate", unit="trials")
    if batch > 1 and not split:
        out = np.zeros((batch, 2), dtype=np.int64)
        run_trials(x0, graph, *common, xs, oms, vis, out)
        progress.update(batch)
    else:
        out = np.zeros((batch, 2), dtype=np.int64)
        for b in range(batch):
            out[b] = run_trial(x0[b], graph, *common, split, xs[b], oms[b], vis[b])
            progress.update(b + 1)
    progress.close()
    if (out[:, 1] >= 0).any():
        # a state went non-finite: the reference path defines where and how the run stops
        from circform.sim import run_numpy

        return run_numpy(p)
    return Trajectory(
        t=rec * p.dt,
        x=xs,
        omega=oms,
        n_visible=vis,
        coincident_events=out[:, 0].copy(),
        config=p.config,
        status="ok",
        wall_time_s=time.perf_counter() - started,
    )
