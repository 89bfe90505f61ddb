"""Bearing sums over a neighbour table: rings, directed rings, edge lists. O(N K) time and memory.

Slot ``k`` of robot ``i`` holds neighbour ``j = table[i, k]`` (``-1``: empty). Each robot sums its
own slots (a pair of an undirected graph is evaluated from both ends: ``K`` is small, and every
robot owns its sums, so the result does not depend on the thread count). The loop runs slot by
slot over a block of robots so that it vectorises with gathers.
"""

from __future__ import annotations

import math

from numba import njit

from circform.fast.trig import FASTMATH
from circform.sensing import COINCIDENT_DISTANCE

BLOCK = 4096
"""Robots per parallel work item."""

_EPS = COINCIDENT_DISTANCE
_OPTS = {"cache": True, "fastmath": FASTMATH, "error_model": "numpy"}


@njit(**_OPTS)
def table_block(px, py, s, c, table, avoid, d0, lo, hi, out_c, out_s, out_co) -> None:
    """Slot sums of robots ``lo:hi``; ``s, c, out_*`` are indexed from ``lo`` (block-local
    buffers or slices), ``px, py`` by robot."""
    m = hi - lo
    for r in range(m):
        out_c[r] = 0.0
        out_s[r] = 0.0
        out_co[r] = 0
    for k in range(table.shape[1]):
        for r in range(m):
            i = lo + r
            j = table[i, k]
            used = j >= 0
            jj = j if used else i
            dx = px[jj] - px[i]
            dy = py[jj] - py[i]
            dist = math.sqrt(dx * dx + dy * dy)
            close = used and dist < _EPS
            inv = 1.0 / dist
            inv = inv if (used and not close) else 0.0
            qx = dx * inv
            qy = dy * inv
            out_c[r] += c[r] * qx + s[r] * qy
            if avoid:
                mu = inv - d0 * inv * inv
                out_s[r] += mu * (c[r] * qy - s[r] * qx)
            out_co[r] += close


@njit(**_OPTS)
def table_terms(px, py, s, c, table, avoid, d0, out_c, out_s, out_co) -> int:
    """Like :func:`circform.fast.kernels_complete.complete_terms` for a neighbour table."""
    n = px.shape[0]
    table_block(px, py, s, c, table, avoid, d0, 0, n, out_c, out_s, out_co)
    total = 0
    for i in range(n):
        total += out_co[i]
    return total
