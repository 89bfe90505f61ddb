"""The compiled backend ``"numba"``: what it handles, how it picks threads, what it returns.

It handles the ideal sensor with every law whose registration declares a fused kernel variant
(:data:`FUSED_LAWS`; laws (17) and (21)), on every graph kind, both integrators and the
``|omega| <= omega_max`` limit, and returns ``None`` for anything else (stateful or noisy
sensors, custom actuators, laws without a declared variant), so that
:func:`circform.sim.simulate` with ``backend="auto"`` falls back to the NumPy reference path.

Threads by size: a parallel launch costs microseconds, more than a whole step of five robots.

- small trials (``N <= LANES_MAX_ROBOTS``): up to ``LANES`` trials side by side in SIMD lanes,
  chunks of them spread over threads, each chunk's loop serial (one launch per run);
- one large swarm: the pair sums of each evaluation are split over threads (tiles for the
  complete graph, robot blocks for a neighbour table);
- otherwise: one serial call.

Either way a run's numbers never depend on the thread count (the driver is chosen by size). The
serial and parallel drivers do the same arithmetic in the same order but are compiled apart, so
between them (e.g. ``parallel=`` forced, or a forked worker) they agree to round-off, not always
to the bit.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from circform import stop
from circform.dynamics import OmegaLimit
from circform.fast.cache import ensure_fresh_cache
from circform.fast.drive_parallel import run_parallel
from circform.fast.kernels_complete import TilePlan
from circform.fast.kernels_lanes import LANES
from circform.fast.loops import COMPLETE, RING, TABLE, run_chunk, run_chunks
from circform.laws.registry import fused_variant
from circform.plants import no_contacts
from circform.progress import Progress
from circform.sensing import IdealSensor
from circform.sim.observe import Observer, Skipping, sample
from circform.sim.problem import Problem
from circform.trajectory import Trajectory

PARALLEL_MIN_ROBOTS_COMPLETE = 512
"""Complete graphs from this size split each evaluation over threads (measured crossover ~500)."""
PARALLEL_MIN_ROBOTS_TABLE = 200_000
"""Neighbour-table graphs from this size split each evaluation over threads (on a shared machine
the parallel driver only beat the serial loop clearly at 10^6 robots)."""
LANES_MAX_ROBOTS = 12
"""Trials of at most this many robots run ``LANES`` side by side in SIMD lanes (W2-sized studies);
larger ones one by one, vectorised over neighbours."""


@dataclass(frozen=True)
class FusedVariant:
    """A law the kernels of :mod:`circform.fast.loops` compute fused with ideal sensing::

        omega_i = omega0 - sgn(omega0) kappa sum_j cos(beta_ij)
                  [+ kappa_s sum_j (1/rho_ij - d0/rho_ij^2) sin(beta_ij)   where ``spacing``]

    ``params``: the law attributes it reads, in the order ``omega0, kappa[, kappa_s, d0]``."""

    params: tuple[str, ...]
    spacing: bool

    def law_params(self, law: Any) -> tuple[float, float, float, float, bool]:
        """``(omega0, -sgn(omega0) kappa, kappa_s, d0, spacing)`` of ``law`` (zeros unused)."""
        values = [float(getattr(law, name)) for name in self.params]
        omega0, kappa = values[0], values[1]
        kappa_s, d0 = (values[2], values[3]) if self.spacing else (0.0, 0.0)
        return omega0, -math.copysign(1.0, omega0) * kappa, kappa_s, d0, self.spacing


FUSED_LAWS = {
    "balancing": FusedVariant(("omega0", "kappa"), spacing=False),  # eq. (17)
    "balancing_spacing": FusedVariant(("omega0", "kappa", "kappa_s", "d0"), spacing=True),  # (21)
}
"""The fused kernel variants by name. A law is compiled when its registration in
:data:`circform.laws.LAWS` declares one (``meta`` ``fused=NAME``): declared, not type-checked
here. A declared law must equal its reference loop to 1e-12 (tests/test_fast_path.py)."""


_FORKED = False


def _mark_forked() -> None:
    global _FORKED
    _FORKED = True


os.register_at_fork(after_in_child=_mark_forked)


def threads_allowed() -> bool:
    """False in a process forked from one that imported circform.fast (a process-pool worker):
    Numba's default thread pool does not survive ``fork`` and a parallel launch there crashes.
    Such workers run the same kernels serially."""
    return not _FORKED


def unsupported(problem: Problem) -> str | None:
    """Why the compiled path cannot run ``problem`` (None: it can)."""
    plant = problem.plant
    if not getattr(plant, "stateless_kinematic", False):
        return f"plant {type(plant).__name__} (only the kinematic unicycle is compiled)"
    if type(problem.sensor) is not IdealSensor:
        return f"sensor {type(problem.sensor).__name__} (only IdealSensor is compiled)"
    variant = fused_variant(problem.law)
    if variant not in FUSED_LAWS:
        declared = "no fused kernel declared" if variant is None else f"unknown variant {variant!r}"
        return f"law {type(problem.law).__name__} ({declared}; see circform.laws.registry)"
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
    kind = RING if graph.kind == "ring" else TABLE
    packed = (
        kind, table, 1, none, none, np.zeros((1, 1), dtype=np.int64),
        np.zeros((1, 4, 1)), np.zeros((1, 2, 1), dtype=np.int64),
    )  # fmt: skip
    deg = np.zeros(n, dtype=np.int64)
    for k in range(table.shape[1]):  # column by column: a row sum over K ~ 2 is slow in NumPy
        deg += table[:, k] >= 0
    return packed, deg


def choose_parallel(graph) -> bool:
    """Whether one evaluation of this graph is big enough to split over threads."""
    limit = PARALLEL_MIN_ROBOTS_COMPLETE if graph.kind == "complete" else PARALLEL_MIN_ROBOTS_TABLE
    return graph.n >= limit


def _lane_chunks(x0: np.ndarray, lanes: int) -> np.ndarray:
    """``(B, N, 3)`` -> ``(C, N, L, 3)``, the last chunk padded with copies of the last trial."""
    batch = x0.shape[0]
    chunks = -(-batch // lanes)
    padded = np.concatenate([x0, np.repeat(x0[-1:], chunks * lanes - batch, axis=0)])
    return np.ascontiguousarray(padded.reshape(chunks, lanes, *x0.shape[1:]).transpose(0, 2, 1, 3))


def _run_chunks(chunks, graph, common, out, status) -> None:
    """:func:`run_chunks` over threads, or chunk by chunk in a forked worker.

    ``out`` holds the ``(B, T, N, ...)`` records of the real trials only."""
    if threads_allowed():
        run_chunks(chunks, graph, *common, out, status)
        return
    lanes = chunks.shape[2]
    kind, table, size, ti, tj, index, sums, counts = graph
    for b in range(chunks.shape[0]):
        own = (kind, table, size, ti, tj, index, np.zeros_like(sums), np.zeros_like(counts))
        mine = tuple(a[b * lanes : (b + 1) * lanes] for a in out)
        hits, failed = run_chunk(chunks[b], own, *common, mine)
        status[b, :lanes] = hits
        status[b, lanes] = failed


OBSERVE_SPAN_STEPS = 256
"""With an observer, the kernel runs at most about this many steps per call (from one recorded
control step to another); the observer sees each span's records when it ends."""

STOP_SPAN_PAIRS = 2**26
"""In a CLI run (:mod:`circform.stop`: a stop request is looked at between spans) without an
observer, a span holds about this many pair evaluations (~0.05 s of one core at 1-2 G pair
terms/s), at least one recorded step: a stop lands within about that, and the spans' own cost
(a kernel launch each, 50-100 ms on a machine loaded 10x over its cores) stays small. Spans of
the observer's 256 steps made a one-trial, four-robot run 4x slower on such a machine."""


def run(
    problem: Problem, *, parallel: bool | None = None, observer: Observer | None = None
) -> Trajectory | None:
    """Run ``problem`` (a :class:`circform.sim.problem.Problem`) compiled; None when not handled.

    Args:
        parallel: force splitting each evaluation over threads (True) or not (False); default by
            size (:func:`choose_parallel`). The numbers agree to round-off either way.
        observer: called with each recorded :class:`~circform.sim.observe.Sample` while the
            run goes: the kernel then runs in spans of at most :data:`OBSERVE_SPAN_STEPS`
            steps, each continuing exactly where the last stopped (same bits as one call).
    """
    if unsupported(problem) is not None:
        return None
    ensure_fresh_cache()
    started = time.perf_counter()
    p = problem
    omega0, gain, kappa_s, d0, avoid = FUSED_LAWS[fused_variant(p.law)].law_params(p.law)
    omega_max = _omega_max(p)
    prm = np.array(
        [
            omega0,
            gain,
            kappa_s,
            d0,
            p.v,
            p.dt,
            omega_max if math.isfinite(omega_max) else 0.0,
        ]
    )
    flags = np.array([avoid, math.isfinite(omega_max)])
    graph, deg = graph_arrays(p.graph)
    rec = p.record_steps().astype(np.int64)
    x0 = np.ascontiguousarray(p.x0, dtype=np.float64)
    batch, n, t_count = x0.shape[0], x0.shape[1], len(rec)
    split = choose_parallel(p.graph) if parallel is None else parallel
    split = split and threads_allowed()
    progress = Progress(batch, enabled=p.progress, label="simulate", unit="trials")
    # records of the real trials only: padding lanes are computed but never stored
    xs = np.empty((batch, t_count, n, 3))
    oms = np.empty((batch, t_count, n))
    vis = np.zeros((batch, t_count, n), dtype=np.int32)
    kernel = _Kernel(graph, deg, prm, flags, p, split, progress)
    if observer is None and not stop.armed():
        coincident, failed = kernel.span(x0, p.n_steps, rec, (xs, oms, vis))
    else:  # watched, or a CLI run that must stop when asked: in spans (the same bits)
        most = OBSERVE_SPAN_STEPS if observer is not None else kernel.stop_span_steps(batch)
        coincident, failed, shown = _observed(kernel, x0, rec, (xs, oms, vis), observer, most)
    progress.update(batch)
    progress.close()
    if failed:
        # a state went non-finite: the reference path defines where and how the run stops
        from circform.sim.reference import run_numpy

        if observer is None:
            return run_numpy(p)
        return run_numpy(p, observer=Skipping(observer, shown))
    return Trajectory(
        t=rec * p.dt,
        x=xs,
        omega=oms,
        n_visible=vis,
        coincident_events=coincident,
        config=p.config,
        status="ok",
        wall_time_s=time.perf_counter() - started,
        speed=np.full(oms.shape, p.v),
        contacts=no_contacts(),
    )


class _Kernel:
    """The compiled loop of one problem over a span of steps, by the driver its size takes."""

    def __init__(self, graph, deg, prm, flags, p: Problem, split: bool, progress) -> None:
        self.graph, self.deg, self.prm, self.flags = graph, deg, prm, flags
        self.rk4 = p.integrator == "rk4"
        self.control_every = p.control_every
        self.split, self.progress = split, progress
        self.n = p.x0.shape[1]

    def stop_span_steps(self, batch: int) -> int:
        """Steps of a span of about :data:`STOP_SPAN_PAIRS` pair evaluations (padding lanes
        count: they are computed)."""
        if self.n <= LANES_MAX_ROBOTS and not self.split:
            batch = -(-batch // LANES) * LANES
        evaluations = 4.0 if self.rk4 else 1.0 / self.control_every
        per_step = batch * (float(self.deg.sum()) * evaluations + self.n)
        return max(1, int(STOP_SPAN_PAIRS // max(per_step, 1.0)))

    def span(self, x0: np.ndarray, n_steps: int, rec: np.ndarray, out: tuple):
        """Run ``n_steps`` steps from ``x0`` ``(B, N, 3)``, recording steps ``rec`` into
        ``out = (xs, oms, vis)``; returns ``(coincident (B,), failed)``."""
        graph, batch = self.graph, x0.shape[0]
        common = (self.deg, self.prm, self.flags, self.rk4, self.control_every, n_steps, rec)
        xs, oms, vis = out
        if self.n <= LANES_MAX_ROBOTS and not self.split:
            lanes = LANES  # fixed, even for one trial: a trial's bits must not depend on B
            chunks = _lane_chunks(x0, lanes)
            status = np.zeros((chunks.shape[0], lanes + 1), dtype=np.int64)
            _run_chunks(chunks, graph, common, out, status)
            coincident = status[:, :lanes].reshape(-1)[:batch].copy()
            return coincident, bool((status[:, lanes] >= 0).any())
        if self.split:
            coincident = np.zeros(batch, dtype=np.int64)
            failed = False
            for b in range(batch):
                hits, step = run_parallel(x0[b], graph, *common, (xs[b], oms[b], vis[b]))
                coincident[b] = hits
                failed |= step >= 0
                self.progress.update(b + 1)
            return coincident, failed
        status = np.zeros((batch, 2), dtype=np.int64)
        _run_chunks(x0[:, :, None, :], graph, common, out, status)
        return status[:, 0].copy(), bool((status[:, 1] >= 0).any())


def span_bounds(rec: np.ndarray, control_every: int, max_steps: int) -> list[tuple[int, int]]:
    """Record slots ``(s0, s1)`` of the spans an observed run is cut into: each from a recorded
    control step to the next one at least ``max_steps`` later (or the last record), so that a
    span restarts from a recorded state where the law is evaluated anew (the held command of
    the sampled loop is recomputed, not carried)."""
    last = len(rec) - 1
    bounds, s0 = [], 0
    cuts = np.flatnonzero(rec % control_every == 0)
    while s0 < last:
        later = cuts[(cuts > s0) & (rec[cuts] - rec[s0] >= max_steps)]
        s1 = int(later[0]) if len(later) else last
        bounds.append((s0, s1))
        s0 = s1
    return bounds or [(0, 0)]


def _observed(kernel: _Kernel, x0, rec, out, observer: Observer | None, most: int):
    """The run in spans of about ``most`` steps (:func:`span_bounds`), each span's records
    shown to ``observer`` (if any); a stop requested (:mod:`circform.stop`) raises between two
    spans.

    A span starts from the recorded state its predecessor ended on and records that slot again
    (the same bits); the law's coincidences at that step, counted by both spans, are counted
    once (``deg - n_visible`` of the slot: what the law found there)."""
    xs, oms, vis = out
    batch = x0.shape[0]
    coincident = np.zeros(batch, dtype=np.int64)
    shown = 0
    every = 1 if kernel.rk4 else kernel.control_every
    for s0, s1 in span_bounds(rec, every, most):
        stop.check()
        start = x0 if s0 == 0 else np.ascontiguousarray(xs[:, s0])
        size = s1 - s0 + 1
        buf = (
            np.empty((batch, size, kernel.n, 3)),
            np.empty((batch, size, kernel.n)),
            np.zeros((batch, size, kernel.n), dtype=np.int32),
        )
        hits, failed = kernel.span(start, int(rec[s1] - rec[s0]), rec[s0 : s1 + 1] - rec[s0], buf)
        if failed:
            return coincident, True, shown
        first = 0 if s0 == 0 else 1  # the slot the last span recorded is not written again
        if s0 > 0:
            hits = hits - (kernel.deg[None, :] - buf[2][:, 0]).sum(axis=1)
        coincident += hits
        for whole, part in zip(out, buf, strict=True):
            whole[:, s0 + first : s1 + 1] = part[:, first:]
        if observer is None:
            continue
        for k in range(s0 + first, s1 + 1):
            observer(sample(k, rec[k] * kernel.prm[5], xs[:, k], oms[:, k], vis[:, k]))
            shown = k + 1
    return coincident, False, shown
