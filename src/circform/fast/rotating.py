"""Compiled twin of :func:`circform.rotating.simulate_rotating_frame` (eq. 3 on phases).

Eq. (3) is the bearing sum of (17) in disguise: with "positions" ``z_i = (cos psi_i, sin psi_i)``
and "headings" ``v_i = J z_i = (cos, sin)(psi_i + pi/2)``, ``<v_i, q_ij>`` is ``cos(beta_ij)``,
so the same pair kernels give ``u_i = -kappa sum_j <v_i, q_ij>``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from circform.fast.backend import graph_arrays
from circform.fast.cache import ensure_fresh_cache
from circform.fast.kernels_complete import complete_terms
from circform.fast.kernels_sparse import table_terms
from circform.fast.loops import COMPLETE
from circform.fast.trig import INLINED, KERNEL, sincos_array, wrap_array
from circform.graphs import Graph


@njit(**INLINED)
def _u(psi, kappa, graph, zx, zy, vx, vy, sum_c, sum_s, co, u) -> None:
    kind, table, size, ti, tj, index, sums, counts = graph
    sincos_array(psi, zy, zx)
    for i in range(psi.shape[0]):
        vx[i] = -zy[i]
        vy[i] = zx[i]
    # kernels take (px, py, s, c): the heading's cosine is vx, its sine vy
    if kind == COMPLETE:
        complete_terms(
            zx, zy, vy, vx, False, 0.0, size, ti, tj, index, sums, counts, sum_c, sum_s, co
        )
    else:
        table_terms(zx, zy, vy, vx, table, False, 0.0, sum_c, sum_s, co)
    for i in range(psi.shape[0]):
        u[i] = -kappa * sum_c[i]


@njit(**INLINED)
def _run_one(psi0, graph, kappa, dt, n_steps, rec, psis, us) -> None:
    n = psi0.shape[0]
    psi = psi0.copy()
    zx = np.empty(n)
    zy = np.empty(n)
    vx = np.empty(n)
    vy = np.empty(n)
    sum_c = np.empty(n)
    sum_s = np.empty(n)
    co = np.zeros(n, dtype=np.int64)
    u = np.empty(n)
    stage = np.empty(n)
    acc = np.empty(n)
    slot = 0
    for k in range(n_steps + 1):
        for s in range(4 if k < n_steps else 1):  # one call site of _u (compiled once)
            _u(psi if s == 0 else stage, kappa, graph, zx, zy, vx, vy, sum_c, sum_s, co, u)
            if s == 0:
                if slot < rec.shape[0] and k == rec[slot]:
                    psis[slot] = psi
                    us[slot] = u
                    slot += 1
                for i in range(n):
                    acc[i] = u[i]
                    stage[i] = psi[i] + 0.5 * dt * u[i]
            else:
                step = 0.5 * dt if s == 1 else dt
                weight = 2.0 if s < 3 else 1.0
                for i in range(n):
                    acc[i] += weight * u[i]
                    stage[i] = psi[i] + step * u[i]
        if k == n_steps:
            break
        for i in range(n):
            psi[i] = psi[i] + dt / 6.0 * acc[i]
        wrap_array(psi)


@njit(parallel=True, **KERNEL)
def _run_many(psi0, graph, kappa, dt, n_steps, rec, psis, us) -> None:
    kind, table, size, ti, tj, index, sums, counts = graph
    for b in prange(psi0.shape[0]):
        own = (kind, table, size, ti, tj, index, np.zeros_like(sums), np.zeros_like(counts))
        _run_one(psi0[b], own, kappa, dt, n_steps, rec, psis[b], us[b])


def run_rotating(psi: np.ndarray, graph: Graph, kappa: float, dt: float, n_steps: int, rec):
    """Run ``(B, N)`` phases; returns ``(t, psi, u)`` of a :class:`circform.rotating.PhaseRun`."""
    ensure_fresh_cache()
    packed, _ = graph_arrays(graph)
    rec = np.asarray(rec, dtype=np.int64)
    psis = np.empty((psi.shape[0], len(rec), graph.n))
    us = np.empty_like(psis)
    _run_many(
        np.ascontiguousarray(psi), packed, float(kappa), float(dt), int(n_steps), rec, psis, us
    )
    return rec * dt, psis, us
