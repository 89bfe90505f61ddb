"""Bearing sums for many small trials at once: trials side by side in SIMD lanes.

Arrays are ``(N, L)``: robot ``i`` of the ``L`` trials of a chunk. Every pair loop runs over the
lanes innermost, so a step of ``L`` five-robot trials costs about what one costs in scalar code.
A lane's numbers depend only on its own trial (lanes never mix), so a trial gives the same bits
whichever chunk and lane it lands in. Each robot sums its own slots, in the order of
:meth:`circform.graphs.Graph.neighbor_table` (for the complete graph the slots are implicit:
``j = k + (k >= i)``, no table is built). With five robots, evaluating each ordered pair
vectorises better than sharing unordered pairs, whose two-row updates LLVM must guard against
aliasing.
"""

from __future__ import annotations

import math

from numba import njit

from circform.fast.trig import INLINED
from circform.sensing import COINCIDENT_DISTANCE

LANES = 32
"""Trials per chunk. The lane loop's trip count is read from the array shape, so that LLVM
vectorises it (a constant 8 got unrolled into scalar code); per-row alias checks are amortised
over the chunk: on W2 (N = 5) 16 lanes gave 5,600 trials/s per core, 32 gave 8,400, 64 gave
9,600 (sampled), and 32 keeps a lone trial cheap."""

_EPS = COINCIDENT_DISTANCE


@njit(**INLINED)
def lanes_terms(px, py, s, c, complete, table, avoid, d0, out_c, out_s, out_co) -> None:
    """``(N, L)`` version of :func:`~circform.fast.kernels_complete.complete_terms` and
    :func:`~circform.fast.kernels_sparse.table_terms`."""
    n = px.shape[0]
    lanes = px.shape[1]
    slots = n - 1 if complete else table.shape[1]
    for i in range(n):
        for lane in range(lanes):
            out_c[i, lane] = 0.0
            out_s[i, lane] = 0.0
            out_co[i, lane] = 0
        for k in range(slots):
            if complete:
                j = k + (k >= i)
            else:
                j = table[i, k]
                if j < 0:
                    continue
            if avoid:
                for lane in range(lanes):
                    dx = px[j, lane] - px[i, lane]
                    dy = py[j, lane] - py[i, lane]
                    r = math.sqrt(dx * dx + dy * dy)
                    close = r < _EPS
                    inv = 1.0 / r
                    inv = 0.0 if close else inv
                    qx = dx * inv
                    qy = dy * inv
                    mu = inv - d0 * inv * inv
                    out_c[i, lane] += c[i, lane] * qx + s[i, lane] * qy
                    out_s[i, lane] += mu * (c[i, lane] * qy - s[i, lane] * qx)
                    out_co[i, lane] += close
            else:
                for lane in range(lanes):
                    dx = px[j, lane] - px[i, lane]
                    dy = py[j, lane] - py[i, lane]
                    r = math.sqrt(dx * dx + dy * dy)
                    close = r < _EPS
                    inv = 1.0 / r
                    inv = 0.0 if close else inv
                    out_c[i, lane] += (c[i, lane] * dx + s[i, lane] * dy) * inv
                    out_co[i, lane] += close
