"""Bearing sums over a neighbour table: rings, directed rings, edge lists. O(N K) time and memory.

Slot ``k`` of robot ``i`` holds neighbour ``j = table[i, k]`` (``-1``: empty). Each robot sums its
own slots (a pair of an undirected graph is evaluated from both ends: ``K`` is small, and every
robot owns its sums, so the result does not depend on the thread count). The loop runs slot by
slot over a block of robots so that it vectorises with gathers. The undirected ring has its own
:func:`ring_block`, the same numbers without the table.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from circform.fast.trig import INLINED, KERNEL
from circform.sensing import COINCIDENT_DISTANCE

BLOCK = 4096
"""Robots per parallel work item."""

_EPS = COINCIDENT_DISTANCE


@njit(**INLINED)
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


@njit(**INLINED)
def table_terms(px, py, s, c, table, avoid, d0, out_c, out_s, out_co) -> int:
    """Like :func:`circform.fast.kernels_complete.complete_terms` for a neighbour table."""
    n = px.shape[0]
    table_block(px, py, s, c, table, avoid, d0, 0, n, out_c, out_s, out_co)
    total = 0
    for i in range(n):
        total += out_co[i]
    return total


@njit(inline="always", **KERNEL)
def _ring_edge(px, py, e, f, r, ex, ey, inv, close) -> None:
    """Offset, inverse distance (0: coincident) and coincidence of edge ``e -> f``, at ``r``."""
    dx = px[f] - px[e]
    dy = py[f] - py[e]
    dist = math.sqrt(dx * dx + dy * dy)
    near = dist < _EPS
    ex[r] = dx
    ey[r] = dy
    inv[r] = 0.0 if near else 1.0 / dist
    close[r] = near


@njit(inline="always", **KERNEL)
def _ring_side(dx, dy, inv, cs, sn, avoid, d0) -> tuple[float, float]:
    """One occupied slot of :func:`table_block` from its offset and inverse distance."""
    qx = dx * inv
    qy = dy * inv
    term_s = (inv - d0 * inv * inv) * (cs * qy - sn * qx) if avoid else 0.0
    return cs * qx + sn * qy, term_s


@njit(**INLINED)
def ring_block(px, py, s, c, avoid, d0, lo, hi, out_c, out_s, out_co) -> None:
    """:func:`table_block` of the ring's table ``[i + 1, i - 1] mod n`` (same terms, summed in
    the same order), with the neighbours found by arithmetic (no table is read, contiguous loads
    instead of gathers) and each edge's distance computed once for both its robots: edge ``e``
    joins ``e`` and ``e + 1 mod n``; robot ``i`` sees ``i + 1`` along edge ``i`` and ``i - 1``
    along edge ``i - 1`` with the offset negated (exactly: the same distance, the same terms)."""
    n = px.shape[0]
    m = hi - lo
    ex = np.empty(m + 1)  # edge lo - 1 + r at r
    ey = np.empty(m + 1)
    inv = np.empty(m + 1)
    close = np.empty(m + 1, dtype=np.int64)
    _ring_edge(px, py, n - 1 if lo == 0 else lo - 1, lo, 0, ex, ey, inv, close)
    for r in range(1, m):  # edges lo .. hi - 2 need no wrap
        e = lo - 1 + r
        _ring_edge(px, py, e, e + 1, r, ex, ey, inv, close)
    _ring_edge(px, py, hi - 1, 0 if hi == n else hi, m, ex, ey, inv, close)
    for r in range(m):
        cs = c[r]
        sn = s[r]
        c0, s0 = _ring_side(ex[r + 1], ey[r + 1], inv[r + 1], cs, sn, avoid, d0)
        c1, s1 = _ring_side(-ex[r], -ey[r], inv[r], cs, sn, avoid, d0)
        sum_c = 0.0
        sum_c += c0
        sum_c += c1
        sum_s = 0.0
        sum_s += s0
        sum_s += s1
        out_c[r] = sum_c
        out_s[r] = sum_s
        out_co[r] = close[r + 1] + close[r]
