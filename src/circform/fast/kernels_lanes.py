"""Bearing sums for many small trials at once: trials side by side in SIMD lanes.

Arrays are ``(N, L)``: robot ``i`` of the ``L`` trials of a chunk. Every pair loop runs over the
lanes innermost, so a step of ``L`` five-robot trials costs about what one costs in scalar code.
A lane's numbers depend only on its own trial (lanes never mix), so a trial gives the same bits
whichever chunk and lane it lands in. Complete graphs: each unordered pair once (as in
:mod:`~circform.fast.kernels_complete`); neighbour tables: each robot its own slots.
"""

from __future__ import annotations

import math

from numba import njit

from circform.fast.trig import FASTMATH
from circform.sensing import COINCIDENT_DISTANCE

LANES = 8
"""Trials per chunk: one AVX-512 register of float64 (two AVX2 registers)."""

_EPS = COINCIDENT_DISTANCE
_OPTS = {"cache": True, "fastmath": FASTMATH, "error_model": "numpy"}


@njit(**_OPTS)
def lanes_terms(px, py, s, c, complete, table, avoid, d0, out_c, out_s, out_co) -> int:
    """``(N, L)`` version of :func:`~circform.fast.kernels_complete.complete_terms` and
    :func:`~circform.fast.kernels_sparse.table_terms`; returns the coincident slot count."""
    n = px.shape[0]
    out_c[:, :] = 0.0
    out_s[:, :] = 0.0
    out_co[:, :] = 0
    if complete:
        for i in range(n):
            for j in range(i + 1, n):
                for lane in range(LANES):
                    dx = px[j, lane] - px[i, lane]
                    dy = py[j, lane] - py[i, lane]
                    r = math.sqrt(dx * dx + dy * dy)
                    close = r < _EPS
                    inv = 1.0 / r
                    inv = 0.0 if close else inv
                    qx = dx * inv
                    qy = dy * inv
                    ci = c[i, lane]
                    si = s[i, lane]
                    cj = c[j, lane]
                    sj = s[j, lane]
                    out_c[i, lane] += ci * qx + si * qy
                    out_c[j, lane] -= cj * qx + sj * qy
                    if avoid:
                        mu = inv - d0 * inv * inv
                        out_s[i, lane] += mu * (ci * qy - si * qx)
                        out_s[j, lane] -= mu * (cj * qy - sj * qx)
                    out_co[i, lane] += close
                    out_co[j, lane] += close
    else:
        for i in range(n):
            for k in range(table.shape[1]):
                j = table[i, k]
                if j < 0:
                    continue
                for lane in range(LANES):
                    dx = px[j, lane] - px[i, lane]
                    dy = py[j, lane] - py[i, lane]
                    r = math.sqrt(dx * dx + dy * dy)
                    close = r < _EPS
                    inv = 1.0 / r
                    inv = 0.0 if close else inv
                    qx = dx * inv
                    qy = dy * inv
                    ci = c[i, lane]
                    si = s[i, lane]
                    out_c[i, lane] += ci * qx + si * qy
                    if avoid:
                        mu = inv - d0 * inv * inv
                        out_s[i, lane] += mu * (ci * qy - si * qx)
                    out_co[i, lane] += close
    total = 0
    for i in range(n):
        for lane in range(LANES):
            total += out_co[i, lane]
    return total
