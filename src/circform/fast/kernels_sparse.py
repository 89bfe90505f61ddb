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


@njit(inline="always", **_OPTS)
def _ring_pair(px, py, i, j, cs, sn, avoid, d0) -> tuple[float, float, int]:
    """One slot of :func:`table_block` (an occupied one): robot ``i`` sees ``j``."""
    dx = px[j] - px[i]
    dy = py[j] - py[i]
    dist = math.sqrt(dx * dx + dy * dy)
    close = dist < _EPS
    inv = 1.0 / dist
    inv = 0.0 if close else inv
    qx = dx * inv
    qy = dy * inv
    term_s = (inv - d0 * inv * inv) * (cs * qy - sn * qx) if avoid else 0.0
    return cs * qx + sn * qy, term_s, close


@njit(inline="always", **_OPTS)
def _ring_robot(px, py, s, c, avoid, d0, r, i, up, down, out_c, out_s, out_co) -> None:
    """Robot ``i`` (local index ``r``) with slots ``[up, down]``, summed in slot order."""
    c0, s0, k0 = _ring_pair(px, py, i, up, c[r], s[r], avoid, d0)
    c1, s1, k1 = _ring_pair(px, py, i, down, c[r], s[r], avoid, d0)
    sum_c = 0.0
    sum_c += c0
    sum_c += c1
    sum_s = 0.0
    sum_s += s0
    sum_s += s1
    out_c[r] = sum_c
    out_s[r] = sum_s
    out_co[r] = k0 + k1


@njit(**_OPTS)
def ring_block(px, py, s, c, avoid, d0, lo, hi, out_c, out_s, out_co) -> None:
    """:func:`table_block` of the ring's table ``[i + 1, i - 1] mod n`` (same slots, same order
    of summation), the neighbours found by arithmetic: no table is read and, away from the two
    ends, the neighbours' positions are contiguous loads rather than gathers."""
    n = px.shape[0]
    first = max(lo, 1)
    last = min(hi, n - 1)
    for i in range(first, last):  # the interior: i - 1 and i + 1 need no wrap
        _ring_robot(px, py, s, c, avoid, d0, i - lo, i, i + 1, i - 1, out_c, out_s, out_co)
    if lo == 0:
        _ring_robot(px, py, s, c, avoid, d0, 0, 0, 1, n - 1, out_c, out_s, out_co)
    if hi == n:
        _ring_robot(px, py, s, c, avoid, d0, n - 1 - lo, n - 1, 0, n - 2, out_c, out_s, out_co)
