"""One large swarm over both cores: a Python loop of parallel kernels (W1, the million ring).

Each law evaluation is one or two parallel launches, each per-robot pass does all of a robot's
work at once (sine and cosine, the sums, the law, the RK4 accumulation, the next stage state),
and stages are double-buffered: neighbours are read from the stage being evaluated while the
next one is written elsewhere. Same maths, records and counts as :func:`circform.fast.loops.
run_chunk`, and the same order of arithmetic: the pair sums use the same tiles (complete graph)
or each robot's own slots (neighbour table), reduced in the same order, so the bits do not
depend on the thread count (and match the serial loop to round-off).

The time loop is Python on purpose: a parallel kernel called from another cached kernel can
crash Numba when both are loaded from the disk cache; called from Python it cannot, and a launch
from Python costs microseconds next to a step of milliseconds.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from circform.fast.kernels_complete import complete_reduce, tiles_parallel
from circform.fast.kernels_sparse import BLOCK, ring_block, table_block
from circform.fast.loops import COMPLETE, RING, arc_chord
from circform.fast.trig import FASTMATH, sincos_array, wrap_array

BLOCK_KERNEL = {"cache": True, "fastmath": FASTMATH - {"contract"}, "error_model": "numpy"}
"""``njit`` options of this module's kernels: the kernels' flags without FMA contraction. A robot's
update is one loop over its block that LLVM vectorises behind run-time checks (alignment, the
arrays' overlap) whose outcome depends on where the block's scratch arrays were allocated, i.e.
on the thread; with contraction the vector body and the scalar loop fused different products
into FMAs, so one robot in 5000 came out one ulp apart between 1 and 2 threads, from the disk
cache (``tests/test_fast_path.py::test_parallel_table_driver_equals_reference``, ring, sampled;
a fresh compile happened to agree). Without it both paths round every operation alike."""
BLOCK_INLINED = {**BLOCK_KERNEL, "forceinline": True}


@njit(**BLOCK_INLINED)
def _law_and_update(
    lo, hi, s, c, sum_c, sum_s, base, nxt, acc, prm, flags, weight, step, final, om
):
    """Robots ``lo:hi``: ``om`` from the sums (17), (21); with ``step == 0`` nothing else (a
    control update), else ``acc = k`` (weight 0) or ``acc += weight k``, then
    ``nxt = base + step k``, or for the ``final`` stage ``base += dt/6 (acc + k)`` wrapped.
    ``s, c, sum_c, sum_s`` are indexed from ``lo``."""
    px, py, th = base
    ox, oy, ot = nxt
    ax, ay, at = acc
    avoid = flags[0]
    limit = flags[1]
    omega0, gain, kappa_s, omega_max = prm[0], prm[1], prm[2], prm[6]
    v = prm[4]
    dt = prm[5]
    for i in range(lo, hi):
        r = i - lo
        w = omega0 + gain * sum_c[r]
        if avoid:
            w += kappa_s * sum_s[r]
        if limit:
            w = min(max(w, -omega_max), omega_max)
        om[i] = w
        if step == 0.0:
            continue
        kx = v * c[r]
        ky = v * s[r]
        if weight == 0.0:
            ax[i] = kx
            ay[i] = ky
            at[i] = w
        elif not final:
            ax[i] += weight * kx
            ay[i] += weight * ky
            at[i] += weight * w
        if final:
            px[i] = px[i] + dt / 6.0 * (ax[i] + kx)
            py[i] = py[i] + dt / 6.0 * (ay[i] + ky)
            th[i] = th[i] + dt / 6.0 * (at[i] + w)
        else:
            ox[i] = px[i] + step * kx
            oy[i] = py[i] + step * ky
            ot[i] = th[i] + step * w
    if final:
        wrap_array(th[lo:hi])


@njit(**BLOCK_INLINED)
def _block_sums(px, py, th, table, ring, avoid, d0, lo, hi, co):
    """Robots ``lo:hi`` of a neighbour table (``ring``: the ring's, by arithmetic): block-local
    ``(s, c, sum_c, sum_s)``, the sine and cosine of their headings and their bearing sums, and
    their coincident neighbours into ``co[lo:hi]``."""
    m = hi - lo
    s = np.empty(m)
    c = np.empty(m)
    sum_c = np.empty(m)
    sum_s = np.empty(m)
    sincos_array(th[lo:hi], s, c)
    if ring:
        ring_block(px, py, s, c, avoid, d0, lo, hi, sum_c, sum_s, co[lo:hi])
    else:
        table_block(px, py, s, c, table, avoid, d0, lo, hi, sum_c, sum_s, co[lo:hi])
    return s, c, sum_c, sum_s


@njit(parallel=True, **BLOCK_KERNEL)
def _table_stage(state, base, nxt, acc, table, ring, prm, flags, weight, step, final, om, co, hits):
    """A whole stage on a neighbour table (``ring``: the ring's, by arithmetic), robot blocks in
    parallel (block-local scratch)."""
    qx, qy, qt = state
    n = qx.shape[0]
    for b in prange(-(-n // BLOCK)):
        lo = b * BLOCK
        hi = min(n, lo + BLOCK)
        s, c, sum_c, sum_s = _block_sums(qx, qy, qt, table, ring, flags[0], prm[3], lo, hi, co)
        _law_and_update(
            lo, hi, s, c, sum_c, sum_s, base, nxt, acc, prm, flags, weight, step, final, om
        )
        count = 0
        for i in range(lo, hi):
            count += co[i]
        hits[b] = count


@njit(parallel=True, **BLOCK_KERNEL)
def _sampled_step(base, nxt, table, ring, prm, flags, om, co, hits, bad) -> None:
    """A control update and the arc after it in one pass, robot blocks in parallel: ``om`` and
    ``co`` at ``base`` as :func:`_table_stage` with ``step == 0``, then ``nxt`` = the arc of
    :func:`_arc` from ``base`` (neighbours are read from ``base`` while ``nxt`` is written);
    ``hits[b]``, ``bad[b]``: coincidences and non-finite new states in block ``b``.

    The chord heading's sine and cosine come by angle addition from those of the heading (already
    computed for the law) and of the half turn: one sine-cosine pair less per robot than
    :func:`_arc`, equal to it to round-off."""
    px, py, th = base
    ox, oy, ot = nxt
    n = px.shape[0]
    v = prm[4]
    dt = prm[5]
    for b in prange(-(-n // BLOCK)):
        lo = b * BLOCK
        hi = min(n, lo + BLOCK)
        m = hi - lo
        s, c, sum_c, sum_s = _block_sums(px, py, th, table, ring, flags[0], prm[3], lo, hi, co)
        _law_and_update(lo, hi, s, c, sum_c, sum_s, base, nxt, nxt, prm, flags, 0.0, 0.0, False, om)
        halves = np.empty(m)
        for r in range(m):
            halves[r] = 0.5 * (om[lo + r] * dt)
        sincos_array(halves, sum_s, sum_c)  # the sums are spent: sin and cos of the half turn
        for r in range(m):
            i = lo + r
            a = om[i] * dt
            chord = arc_chord(a, sum_s[r], v, dt)
            ox[i] = px[i] + chord * (c[r] * sum_c[r] - s[r] * sum_s[r])
            oy[i] = py[i] + chord * (s[r] * sum_c[r] + c[r] * sum_s[r])
            ot[i] = th[i] + a
        wrap_array(ot[lo:hi])
        count = 0
        worse = 0
        for i in range(lo, hi):
            count += co[i]
            worse += not (
                (abs(ox[i]) < math.inf) & (abs(oy[i]) < math.inf) & (abs(ot[i]) < math.inf)
            )
        hits[b] = count
        bad[b] = worse


@njit(parallel=True, **BLOCK_KERNEL)
def _arc(px, py, th, om, v, dt) -> None:
    """:func:`circform.dynamics.arc_step` in place, robot blocks in parallel."""
    n = px.shape[0]
    for b in prange(-(-n // BLOCK)):
        lo = b * BLOCK
        hi = min(n, lo + BLOCK)
        m = hi - lo
        halves = np.empty(m)
        heads = np.empty(m)
        half_sin = np.empty(m)
        s = np.empty(m)
        c = np.empty(m)
        for r in range(m):
            half = 0.5 * (om[lo + r] * dt)
            halves[r] = half
            heads[r] = th[lo + r] + half
        sincos_array(halves, half_sin, c)
        sincos_array(heads, s, c)
        for r in range(m):
            i = lo + r
            a = om[i] * dt
            chord = arc_chord(a, half_sin[r], v, dt)
            px[i] = px[i] + chord * c[r]
            py[i] = py[i] + chord * s[r]
            th[i] = th[i] + a
        wrap_array(th[lo:hi])


@njit(parallel=True, **BLOCK_KERNEL)
def _record(base, om, co, deg, x_out, om_out, vis_out) -> None:
    """One record: ``x_out (N, 3)`` the state, ``om_out`` the turn rates, ``vis_out`` the
    visible neighbours, robots in parallel (a record of a million robots is 40 MB of writes)."""
    px, py, th = base
    for i in prange(px.shape[0]):
        x_out[i, 0] = px[i]
        x_out[i, 1] = py[i]
        x_out[i, 2] = th[i]
        om_out[i] = om[i]
        vis_out[i] = deg[i] - co[i]


@njit(parallel=True, **BLOCK_KERNEL)
def _finite(px, py, th) -> bool:
    bad = 0
    for i in prange(px.shape[0]):
        bad += not ((abs(px[i]) < math.inf) & (abs(py[i]) < math.inf) & (abs(th[i]) < math.inf))
    return bad == 0


def run_parallel(x0, graph, deg, prm, flags, rk4, control_every, n_steps, rec, out):
    """One trial ``x0 (N, 3)``; fills ``out = (xs (T, N, 3), oms (T, N), vis (T, N))``.

    Returns ``(coincident_events, failed_step)`` like :func:`circform.fast.loops.run_chunk`.
    """
    kind, table, size, ti, tj, index, sums, counts = graph
    xs, oms, vis = out
    n = x0.shape[0]
    base = tuple(np.ascontiguousarray(x0[:, k]) for k in range(3))
    buf1 = tuple(np.empty(n) for _ in range(3))
    buf2 = tuple(np.empty(n) for _ in range(3))
    acc = tuple(np.empty(n) for _ in range(3))
    om = np.zeros(n)
    co = np.zeros(n, dtype=np.int64)
    hits = np.zeros(-(-n // BLOCK), dtype=np.int64)
    bad = np.zeros_like(hits)
    ring = kind == RING
    s, c, sum_c, sum_s = (np.empty(n) for _ in range(4))
    avoid, d0 = bool(flags[0]), float(prm[3])

    def stage(state, nxt, weight, step, final):
        if kind != COMPLETE:
            _table_stage(
                state, base, nxt, acc, table, ring, prm, flags, weight, step, final, om, co, hits
            )
            return int(hits.sum())
        sincos_array(state[2], s, c)
        tiles_parallel(state[0], state[1], s, c, avoid, d0, size, ti, tj, sums, counts)
        found = complete_reduce(n, size, index, sums, counts, sum_c, sum_s, co)
        _law_and_update(
            0, n, s, c, sum_c, sum_s, base, nxt, acc, prm, flags, weight, step, final, om
        )
        return found

    def record(slot):
        _record(base, om, co, deg, xs[slot], oms[slot], vis[slot])

    dt = float(prm[5])
    coincident = 0
    slot = 0
    for k in range(n_steps + 1):
        is_rec = slot < len(rec) and k == rec[slot]
        if not rk4 and kind != COMPLETE and k % control_every == 0 and k < n_steps:
            # control update and arc fused, into the spare buffer, which becomes the state
            _sampled_step(base, buf1, table, ring, prm, flags, om, co, hits, bad)
            coincident += int(hits.sum())
            if is_rec:
                record(slot)
                slot += 1
            base, buf1 = buf1, base
            if bad.any():
                return coincident, k + 1
            continue
        if (rk4 and (is_rec or k < n_steps)) or (not rk4 and k % control_every == 0):
            found = stage(base, buf1, 0.0, 0.5 * dt if rk4 else 0.0, False)
            coincident += found * (2 if (rk4 and is_rec and k < n_steps) else 1)
        if is_rec:
            record(slot)
            slot += 1
        if k == n_steps:
            break
        if rk4:
            coincident += stage(buf1, buf2, 2.0, 0.5 * dt, False)
            coincident += stage(buf2, buf1, 2.0, dt, False)
            coincident += stage(buf1, buf2, 1.0, dt, True)
        else:
            _arc(base[0], base[1], base[2], om, float(prm[4]), dt)
        if not _finite(base[0], base[1], base[2]):
            return coincident, k + 1
    return coincident, -1
