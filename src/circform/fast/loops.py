"""Fused time loops: the whole run of one trial in one compiled call.

Mirrors :func:`circform.sim.run_numpy` step for step (same evaluation points, same records, same
coincidence counting) so that the two agree to round-off:

- ``rk4``: classical RK4 of the continuous loop, the law evaluated at each of the four stages on
  unwrapped stage headings, the heading wrapped after the step; at a recorded step the law at the
  state is recorded (and its coincidences counted a second time, as the reference does).
- ``sampled``: the law every ``control_every`` steps, held, and the exact arc of
  :func:`circform.dynamics.arc_step` including its series for ``|omega dt| < ARC_SMALL_TURN``.

``prm`` packs ``[omega0, gain, kappa_s, d0, v, dt, omega_max]`` with ``gain = -sgn(omega0) kappa``
so that ``omega_i = omega0 + gain sum cos(beta_ij) + kappa_s sum mu_ij sin(beta_ij)`` (17), (21).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from circform.dynamics import ARC_SMALL_TURN
from circform.fast.kernels_complete import complete_terms
from circform.fast.kernels_sparse import table_terms
from circform.fast.trig import FASTMATH, sincos_array, wrap_angle

COMPLETE = 0
TABLE = 1
_OPTS = {"cache": True, "fastmath": FASTMATH, "error_model": "numpy"}
_BLOCK = 8192


@njit(parallel=True, **_OPTS)
def _sincos_parallel(theta, s, c) -> None:
    n = theta.shape[0]
    for b in prange(-(-n // _BLOCK)):
        lo = b * _BLOCK
        hi = min(n, lo + _BLOCK)
        sincos_array(theta[lo:hi], s[lo:hi], c[lo:hi])


@njit(**_OPTS)
def _evaluate(px, py, th, s, c, om, co, sum_c, sum_s, graph, prm, flags, parallel) -> int:
    """Saturated ``omega`` (into ``om``), ``sin``/``cos`` of ``th``; returns coincident slots."""
    kind, table, size, ti, tj, index, sums, counts = graph
    avoid = flags[0]
    limit = flags[1]
    if parallel and kind != COMPLETE:  # O(N) next to O(N^2): not worth a second launch
        _sincos_parallel(th, s, c)
    else:
        sincos_array(th, s, c)
    if kind == COMPLETE:
        total = complete_terms(
            px, py, s, c, avoid, prm[3], parallel, size, ti, tj, index, sums, counts,
            sum_c, sum_s, co,
        )  # fmt: skip
    else:
        total = table_terms(px, py, s, c, table, avoid, prm[3], parallel, sum_c, sum_s, co)
    omega0 = prm[0]
    gain = prm[1]
    kappa_s = prm[2]
    omega_max = prm[6]
    for i in range(px.shape[0]):
        w = omega0 + gain * sum_c[i]
        if avoid:
            w += kappa_s * sum_s[i]
        if limit:
            w = min(max(w, -omega_max), omega_max)
        om[i] = w
    return total


@njit(**_OPTS)
def _all_finite(px, py, th) -> bool:
    for i in range(px.shape[0]):
        if not (math.isfinite(px[i]) and math.isfinite(py[i]) and math.isfinite(th[i])):
            return False
    return True


@njit(**_OPTS)
def run_trial(x0, graph, deg, prm, flags, rk4, control_every, n_steps, rec, parallel, xs, oms, vis):
    """Run one trial from ``x0`` ``(N, 3)``; fill ``xs (T, N, 3)``, ``oms``, ``vis`` ``(T, N)``.

    Returns ``(coincident_events, failed_step)``, ``failed_step = -1`` when every state stayed
    finite, else the first step whose state was not.
    """
    n = x0.shape[0]
    px = x0[:, 0].copy()
    py = x0[:, 1].copy()
    th = x0[:, 2].copy()
    s = np.empty(n)
    c = np.empty(n)
    om = np.zeros(n)
    co = np.zeros(n, dtype=np.int64)
    sum_c = np.empty(n)
    sum_s = np.empty(n)
    # stage state and RK4 accumulators (rk4), or arc scratch (sampled)
    sx = np.empty(n)
    sy = np.empty(n)
    st = np.empty(n)
    ax = np.empty(n)
    ay = np.empty(n)
    at = np.empty(n)
    v = prm[4]
    dt = prm[5]
    h = 0.5 * dt
    coincident = 0
    slot = 0
    for k in range(n_steps + 1):
        is_rec = slot < rec.shape[0] and k == rec[slot]
        if rk4:
            if is_rec or k < n_steps:
                hits = _evaluate(
                    px, py, th, s, c, om, co, sum_c, sum_s, graph, prm, flags, parallel
                )
                coincident += 2 * hits if (is_rec and k < n_steps) else hits
        elif k % control_every == 0:
            coincident += _evaluate(
                px, py, th, s, c, om, co, sum_c, sum_s, graph, prm, flags, parallel
            )
        if is_rec:
            for i in range(n):
                xs[slot, i, 0] = px[i]
                xs[slot, i, 1] = py[i]
                xs[slot, i, 2] = th[i]
                oms[slot, i] = om[i]
                vis[slot, i] = deg[i] - co[i]
            slot += 1
        if k == n_steps:
            break
        if rk4:
            for i in range(n):
                kx = v * c[i]
                ky = v * s[i]
                ax[i] = kx
                ay[i] = ky
                at[i] = om[i]
                sx[i] = px[i] + h * kx
                sy[i] = py[i] + h * ky
                st[i] = th[i] + h * om[i]
            for stage in range(3):
                coincident += _evaluate(
                    sx, sy, st, s, c, om, co, sum_c, sum_s, graph, prm, flags, parallel
                )
                step = h if stage == 0 else dt
                weight = 2.0 if stage < 2 else 1.0
                for i in range(n):
                    kx = v * c[i]
                    ky = v * s[i]
                    ax[i] += weight * kx
                    ay[i] += weight * ky
                    at[i] += weight * om[i]
                    sx[i] = px[i] + step * kx
                    sy[i] = py[i] + step * ky
                    st[i] = th[i] + step * om[i]
            sixth = dt / 6.0
            for i in range(n):
                px[i] = px[i] + sixth * ax[i]
                py[i] = py[i] + sixth * ay[i]
                th[i] = wrap_angle(th[i] + sixth * at[i])
        else:
            for i in range(n):
                half = 0.5 * (om[i] * dt)
                sx[i] = half
                st[i] = th[i] + half
            sincos_array(sx, ax, ay)  # ax = sin(half)
            sincos_array(st, s, c)  # s, c of the chord heading
            for i in range(n):
                a = om[i] * dt
                half = 0.5 * a
                if abs(a) < ARC_SMALL_TURN:
                    factor = 1.0 - half * half / 6.0
                else:
                    factor = ax[i] / half
                chord = v * dt * factor
                px[i] = px[i] + chord * c[i]
                py[i] = py[i] + chord * s[i]
                th[i] = wrap_angle(th[i] + a)
        if not _all_finite(px, py, th):
            return coincident, k + 1
    return coincident, -1


@njit(parallel=True, **_OPTS)
def run_trials(x0s, graph, deg, prm, flags, rk4, control_every, n_steps, rec, xs, oms, vis, out):
    """Trials in parallel, each by a serial :func:`run_trial`; ``out[b] = (coincident, failed)``.

    A trial's numbers depend only on its own inputs, never on the thread that ran it.
    """
    kind, table, size, ti, tj, index, sums, counts = graph
    for b in prange(x0s.shape[0]):
        own = (kind, table, size, ti, tj, index, np.zeros_like(sums), np.zeros_like(counts))
        hits, failed = run_trial(
            x0s[b], own, deg, prm, flags, rk4, control_every, n_steps, rec, False,
            xs[b], oms[b], vis[b],
        )  # fmt: skip
        out[b, 0] = hits
        out[b, 1] = failed
