"""Fused time loops: the whole run of a chunk of trials in one compiled call.

Mirrors :func:`circform.sim.run_numpy` step for step (same evaluation points, same records, same
coincidence counting) so that the two agree to round-off:

- ``rk4``: classical RK4 of the continuous loop, the law evaluated at each of the four stages on
  unwrapped stage headings, the heading wrapped after the step; at a recorded step the law at the
  state is recorded (and its coincidences counted a second time, as the reference does).
- ``sampled``: the law every ``control_every`` steps, held, and the exact arc of
  :func:`circform.dynamics.arc_step` including its series for ``|omega dt| < ARC_SMALL_TURN``.

State is kept flat, index ``q = i * L + lane``, for ``L`` trials side by side: ``L = 1`` is one
(possibly huge) swarm evaluated by the tiled or table kernels; ``L = LANES`` is a chunk of small
trials evaluated by :mod:`~circform.fast.kernels_lanes`. Every pass over robots is elementwise
on the flat arrays, so both layouts share this loop.

``prm`` packs ``[omega0, gain, kappa_s, d0, v, dt, omega_max]`` with ``gain = -sgn(omega0) kappa``
so that ``omega_i = omega0 + gain sum cos(beta_ij) + kappa_s sum mu_ij sin(beta_ij)`` (17), (21).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from circform.dynamics import ARC_SMALL_TURN
from circform.fast.kernels_complete import complete_terms
from circform.fast.kernels_lanes import lanes_terms
from circform.fast.kernels_sparse import table_terms
from circform.fast.trig import INLINED, KERNEL, sincos_array, wrap_array

COMPLETE = 0
TABLE = 1
RING = 2
"""A neighbour table that is the undirected ring's (the serial loop reads the table; the parallel
driver finds the neighbours by arithmetic, :func:`~circform.fast.kernels_sparse.ring_block`)."""
_BLOCK = 8192


@njit(inline="always", **KERNEL)
def arc_chord(a, sin_half, v, dt):
    """Chord ``v dt sin(a/2) / (a/2)`` of the arc turned by ``a = omega dt`` (``sin_half``:
    ``sin(a/2)``), by its series ``v dt (1 - (a/2)^2 / 6)`` for ``|a| < ARC_SMALL_TURN``, as
    :func:`circform.dynamics.arc_step`."""
    half = 0.5 * a
    factor = 1.0 - half * half / 6.0 if abs(a) < ARC_SMALL_TURN else sin_half / half
    return v * dt * factor


@njit(**INLINED)
def _evaluate(px, py, th, s, c, om, co, sum_c, sum_s, graph, lanes, prm, flags):
    """Saturated ``omega`` into ``om``, ``sin``/``cos`` of ``th`` into ``s``/``c``, coincident
    neighbours per robot and lane into ``co``; all flat ``(N * lanes,)``."""
    kind, table, size, ti, tj, index, sums, counts = graph
    avoid = flags[0]
    limit = flags[1]
    sincos_array(th, s, c)
    if lanes > 1:
        m = px.shape[0] // lanes
        shape = (m, lanes)
        lanes_terms(
            px.reshape(shape), py.reshape(shape), s.reshape(shape), c.reshape(shape),
            kind == COMPLETE, table, avoid, prm[3],
            sum_c.reshape(shape), sum_s.reshape(shape), co.reshape(shape),
        )  # fmt: skip
    elif kind == COMPLETE:
        complete_terms(
            px, py, s, c, avoid, prm[3], size, ti, tj, index, sums, counts, sum_c, sum_s, co
        )
    else:
        table_terms(px, py, s, c, table, avoid, prm[3], sum_c, sum_s, co)
    omega0 = prm[0]
    gain = prm[1]
    kappa_s = prm[2]
    omega_max = prm[6]
    for q in range(px.shape[0]):
        w = omega0 + gain * sum_c[q]
        if avoid:
            w += kappa_s * sum_s[q]
        if limit:
            w = min(max(w, -omega_max), omega_max)
        om[q] = w


@njit(**INLINED)
def _count(co, lanes, times, coincident) -> None:
    for i in range(co.shape[0] // lanes):
        for lane in range(lanes):
            coincident[lane] += times * co[i * lanes + lane]


@njit(**INLINED)
def _all_finite(px, py, th) -> bool:
    ok = True
    for q in range(px.shape[0]):  # NaN compares false: vectorisable, no early exit
        ok &= (abs(px[q]) < math.inf) & (abs(py[q]) < math.inf) & (abs(th[q]) < math.inf)
    return ok


@njit(**INLINED)
def run_chunk(x0, graph, deg, prm, flags, rk4, control_every, n_steps, rec, out):
    """Run ``L`` trials side by side from ``x0`` ``(N, L, 3)``.

    Fills ``xs (R, T, N, 3)``, ``oms (R, T, N)``, ``vis (R, T, N)`` of ``out`` for the first
    ``R <= L`` lanes (the real trials; padding lanes are computed, never recorded, so memory
    follows the trials run) and returns ``(coincident_events (L,), failed_step)``;
    ``failed_step = -1`` when every state stayed finite, else the first step whose state was not.
    """
    xs, oms, vis = out
    n = x0.shape[0]
    lanes = x0.shape[1]
    recorded = xs.shape[0]
    m = n * lanes
    px = x0[:, :, 0].copy().reshape(m)
    py = x0[:, :, 1].copy().reshape(m)
    th = x0[:, :, 2].copy().reshape(m)
    s = np.empty(m)
    c = np.empty(m)
    om = np.zeros(m)
    co = np.zeros(m, dtype=np.int64)
    sum_c = np.empty(m)
    sum_s = np.empty(m)
    # stage state and RK4 accumulators (rk4), or arc scratch (sampled)
    sx = np.empty(m)
    sy = np.empty(m)
    st = np.empty(m)
    ax = np.empty(m)
    ay = np.empty(m)
    at = np.empty(m)
    coincident = np.zeros(lanes, dtype=np.int64)
    v = prm[4]
    dt = prm[5]
    h = 0.5 * dt
    slot = 0
    for k in range(n_steps + 1):
        is_rec = slot < rec.shape[0] and k == rec[slot]
        at_state = (rk4 and (is_rec or k < n_steps)) or (not rk4 and k % control_every == 0)
        # stage 0: the law at the state (recorded); RK4 stages 1-3 at the stage states. One call
        # site of _evaluate, so that its inlined body is compiled once (cold compile time)
        for stage in range(4 if rk4 and k < n_steps else 1):
            if stage > 0 or at_state:
                qx = px if stage == 0 else sx
                qy = py if stage == 0 else sy
                qt = th if stage == 0 else st
                _evaluate(qx, qy, qt, s, c, om, co, sum_c, sum_s, graph, lanes, prm, flags)
                times = 2 if (stage == 0 and rk4 and is_rec and k < n_steps) else 1
                _count(co, lanes, times, coincident)
            if stage == 0:
                if is_rec:
                    for i in range(n):
                        for lane in range(recorded):
                            q = i * lanes + lane
                            xs[lane, slot, i, 0] = px[q]
                            xs[lane, slot, i, 1] = py[q]
                            xs[lane, slot, i, 2] = th[q]
                            oms[lane, slot, i] = om[q]
                            vis[lane, slot, i] = deg[i] - co[q]
                    slot += 1
                if rk4 and k < n_steps:
                    for q in range(m):
                        kx = v * c[q]
                        ky = v * s[q]
                        ax[q] = kx
                        ay[q] = ky
                        at[q] = om[q]
                        sx[q] = px[q] + h * kx
                        sy[q] = py[q] + h * ky
                        st[q] = th[q] + h * om[q]
            else:
                step = h if stage == 1 else dt
                weight = 2.0 if stage < 3 else 1.0
                for q in range(m):
                    kx = v * c[q]
                    ky = v * s[q]
                    ax[q] += weight * kx
                    ay[q] += weight * ky
                    at[q] += weight * om[q]
                    sx[q] = px[q] + step * kx
                    sy[q] = py[q] + step * ky
                    st[q] = th[q] + step * om[q]
        if k == n_steps:
            break
        if rk4:
            sixth = dt / 6.0
            for q in range(m):
                px[q] = px[q] + sixth * ax[q]
                py[q] = py[q] + sixth * ay[q]
                th[q] = th[q] + sixth * at[q]
            wrap_array(th)
        else:
            for q in range(m):
                half = 0.5 * (om[q] * dt)
                sx[q] = half
                st[q] = th[q] + half
            sincos_array(sx, ax, ay)  # ax = sin(half)
            sincos_array(st, s, c)  # s, c of the chord heading
            for q in range(m):
                a = om[q] * dt
                chord = arc_chord(a, ax[q], v, dt)
                px[q] = px[q] + chord * c[q]
                py[q] = py[q] + chord * s[q]
                th[q] = th[q] + a
            wrap_array(th)
        if not _all_finite(px, py, th):
            return coincident, k + 1
    return coincident, -1


@njit(parallel=True, **KERNEL)
def run_chunks(x0s, graph, deg, prm, flags, rk4, control_every, n_steps, rec, out, status):
    """Chunks ``x0s (C, N, L, 3)`` in parallel, each by a serial :func:`run_chunk`.

    ``out`` holds the ``(B, T, N, ...)`` records of the ``B <= C L`` real trials, chunk ``c``
    writing trials ``c L .. c L + L - 1``; ``status[c] = (coincident (L,), failed)``.
    A trial's numbers depend only on its own inputs, never on the thread that ran it.
    """
    xs, oms, vis = out
    kind, table, size, ti, tj, index, sums, counts = graph
    lanes = x0s.shape[2]
    for b in prange(x0s.shape[0]):
        own = (kind, table, size, ti, tj, index, np.zeros_like(sums), np.zeros_like(counts))
        lo = b * lanes
        hi = min(lo + lanes, xs.shape[0])
        mine = (xs[lo:hi], oms[lo:hi], vis[lo:hi])
        hits, failed = run_chunk(
            x0s[b], own, deg, prm, flags, rk4, control_every, n_steps, rec, mine
        )
        for lane in range(lanes):
            status[b, lane] = hits[lane]
        status[b, lanes] = failed
