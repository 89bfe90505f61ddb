"""Fused parallel loop for one large swarm on a neighbour table (a ring of a million robots).

Every pass over the robots is split into blocks spread over threads, and each pass does all the
per-robot work at once (sine and cosine, the slot sums, the law, the RK4 accumulation, the next
stage state), so a step reads and writes each robot's numbers a few times instead of a few dozen.
Stages are double-buffered: robot ``i``'s neighbours are read from the stage being evaluated
while the next stage is written elsewhere. Same maths and records as :mod:`~circform.fast.loops`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from circform.dynamics import ARC_SMALL_TURN
from circform.fast.kernels_sparse import BLOCK, table_block
from circform.fast.trig import FASTMATH, sincos_array, wrap_array

_OPTS = {"cache": True, "fastmath": FASTMATH, "error_model": "numpy"}


@njit(parallel=True, **_OPTS)
def _stage(state, base, nxt, acc, table, prm, flags, weight, step, final, work, hits):
    """Evaluate the law at ``state`` (``om``, ``co``); with ``step == 0`` nothing else (a
    control update), else ``acc = k`` (weight 0) or ``acc += weight k``, then
    ``nxt = base + step k``, or for the ``final`` stage ``base += dt/6 (acc + k)`` wrapped."""
    qx, qy, qt = state
    px, py, th = base
    ox, oy, ot = nxt
    ax, ay, at = acc
    om, co = work
    avoid = flags[0]
    limit = flags[1]
    omega0, gain, kappa_s, d0, v, dt, omega_max = (
        prm[0],
        prm[1],
        prm[2],
        prm[3],
        prm[4],
        prm[5],
        prm[6],
    )
    n = qx.shape[0]
    for b in prange(-(-n // BLOCK)):
        lo = b * BLOCK
        hi = min(n, lo + BLOCK)
        # block-local scratch stays in cache; only om and co go back to memory
        s = np.empty(hi - lo)
        c = np.empty(hi - lo)
        sum_c = np.empty(hi - lo)
        sum_s = np.empty(hi - lo)
        sincos_array(qt[lo:hi], s, c)
        table_block(qx, qy, s, c, table, avoid, d0, lo, hi, sum_c, sum_s, co[lo:hi])
        count = 0
        for i in range(lo, hi):
            r = i - lo
            w = omega0 + gain * sum_c[r]
            if avoid:
                w += kappa_s * sum_s[r]
            if limit:
                w = min(max(w, -omega_max), omega_max)
            om[i] = w
            count += co[i]
            if step == 0.0:  # the law only (sampled-data control update)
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
        hits[b] = count


@njit(parallel=True, **_OPTS)
def _arc(px, py, th, om, v, dt) -> None:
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
            half = 0.5 * a
            factor = 1.0 - half * half / 6.0 if abs(a) < ARC_SMALL_TURN else half_sin[r] / half
            chord = v * dt * factor
            px[i] = px[i] + chord * c[r]
            py[i] = py[i] + chord * s[r]
            th[i] = th[i] + a
        wrap_array(th[lo:hi])


@njit(parallel=True, **_OPTS)
def _finite(px, py, th) -> bool:
    bad = 0
    for i in prange(px.shape[0]):
        bad += not ((abs(px[i]) < math.inf) & (abs(py[i]) < math.inf) & (abs(th[i]) < math.inf))
    return bad == 0


@njit(**_OPTS)
def run_table_parallel(x0, table, deg, prm, flags, rk4, control_every, n_steps, rec, out):
    """One trial ``x0 (N, 3)`` on a neighbour table, every pass parallel; fills ``out`` =
    ``(xs (T, N, 3), oms (T, N), vis (T, N))``; returns ``(coincident_events, failed_step)``."""
    xs, oms, vis = out
    n = x0.shape[0]
    base = (x0[:, 0].copy(), x0[:, 1].copy(), x0[:, 2].copy())
    buf1 = (np.empty(n), np.empty(n), np.empty(n))
    buf2 = (np.empty(n), np.empty(n), np.empty(n))
    acc = (np.empty(n), np.empty(n), np.empty(n))
    om = np.zeros(n)
    co = np.zeros(n, dtype=np.int64)
    work = (om, co)
    hits = np.zeros(-(-n // BLOCK), dtype=np.int64)
    dt = prm[5]
    coincident = 0
    slot = 0
    for k in range(n_steps + 1):
        is_rec = slot < rec.shape[0] and k == rec[slot]
        if (rk4 and (is_rec or k < n_steps)) or (not rk4 and k % control_every == 0):
            # stage 1 (or the control update): law at the state, next stage into buf1
            law_only = 0.0 if not rk4 else 0.5 * dt
            _stage(base, base, buf1, acc, table, prm, flags, 0.0, law_only, False, work, hits)
            coincident += hits.sum() * (2 if (rk4 and is_rec and k < n_steps) else 1)
        if is_rec:
            xs[slot, :, 0] = base[0]
            xs[slot, :, 1] = base[1]
            xs[slot, :, 2] = base[2]
            oms[slot] = om
            for i in range(n):
                vis[slot, i] = deg[i] - co[i]
            slot += 1
        if k == n_steps:
            break
        if rk4:
            _stage(buf1, base, buf2, acc, table, prm, flags, 2.0, 0.5 * dt, False, work, hits)
            coincident += hits.sum()
            _stage(buf2, base, buf1, acc, table, prm, flags, 2.0, dt, False, work, hits)
            coincident += hits.sum()
            _stage(buf1, base, buf2, acc, table, prm, flags, 1.0, dt, True, work, hits)
            coincident += hits.sum()
        else:
            _arc(base[0], base[1], base[2], om, prm[4], dt)
        if not _finite(base[0], base[1], base[2]):
            return coincident, k + 1
    return coincident, -1
