"""Complete-graph bearing sums: every unordered pair once, tiled, reduced in a fixed order.

For robots ``i != j`` with ``q_ij = r_ij/|r_ij|`` (one square root and one divide per pair)::

    cos(beta_ij) = <(cos th_i, sin th_i), q_ij>      sin(beta_ij) = <(-sin th_i, cos th_i), q_ij>
    q_ji = -q_ij,   mu_ij = mu_ji = 1/|r_ij| - d0/|r_ij|^2                           (17), (19)

so one pair feeds robot ``i`` and, with ``j``'s heading and the opposite sign, robot ``j``. The
pair space is cut into square tiles of ``T`` robots (upper triangle); each tile writes its partial
sums to its own buffer rows and the buffers are summed robot by robot over the tiles in a fixed
order. A run's numbers therefore do not depend on how many threads took part. No ``N x N``
array exists: the buffers hold ``ntiles * T ~ N * nblocks / 2`` numbers per sum, with
``nblocks <= MAX_BLOCKS``.

Coincident robots (``|r_ij| < COINCIDENT_DISTANCE``) add nothing and are counted for both robots,
as :func:`circform.sensing.relative_geometry` counts both slots.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from circform.fast.trig import INLINED, KERNEL
from circform.sensing import COINCIDENT_DISTANCE

TILE = 256
"""Robots per tile side: four float64 rows of a tile fit in L1 alongside its accumulators."""
MAX_BLOCKS = 32
"""At most this many tiles per side, so the buffers stay O(N)."""

_EPS = COINCIDENT_DISTANCE


class TilePlan:
    """Tiling of the pair space of ``n`` robots: ``size``, tile rows ``ti``/``tj``, ``index``."""

    def __init__(self, n: int) -> None:
        self.size = min(n, max(TILE, -(-n // MAX_BLOCKS)))
        blocks = -(-n // self.size)
        self.blocks = blocks
        pairs = [(a, b) for a in range(blocks) for b in range(a, blocks)]
        self.ti = np.array([a for a, _ in pairs], dtype=np.int64)
        self.tj = np.array([b for _, b in pairs], dtype=np.int64)
        self.index = np.full((blocks, blocks), -1, dtype=np.int64)
        for t, (a, b) in enumerate(pairs):
            self.index[a, b] = t

    def buffers(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-tile work buffers: sums rows (cos of I, cos of J, mu sin of I, of J), counts."""
        ntiles = len(self.ti)
        return np.zeros((ntiles, 4, self.size)), np.zeros((ntiles, 2, self.size), dtype=np.int64)


@njit(**INLINED)
def _tile(px, py, s, c, i0, i1, j0, j1, diag, avoid, d0, sums, counts) -> None:
    """Partial sums of one tile: rows ``i0:i1`` against columns ``j0:j1`` (``j > i`` if diag)."""
    sums[:, :] = 0.0
    counts[:, :] = 0
    close = 0
    for i in range(i0, i1):
        xi = px[i]
        yi = py[i]
        ci = c[i]
        si = s[i]
        js = i + 1 if diag else j0
        xj = px[js:j1]
        yj = py[js:j1]
        cj = c[js:j1]
        sj = s[js:j1]
        acc_c = sums[1, js - j0 :]
        acc_s = sums[3, js - j0 :]
        a_c = 0.0
        a_s = 0.0
        hits = 0
        if avoid:
            for j in range(xj.shape[0]):
                dx = xj[j] - xi
                dy = yj[j] - yi
                r = math.sqrt(dx * dx + dy * dy)
                far = r >= _EPS
                inv = 1.0 / r
                inv = inv if far else 0.0
                hits += not far
                qx = dx * inv
                qy = dy * inv
                mu = inv - d0 * inv * inv
                a_c += ci * qx + si * qy
                a_s += mu * (ci * qy - si * qx)
                acc_c[j] -= cj[j] * qx + sj[j] * qy
                acc_s[j] -= mu * (cj[j] * qy - sj[j] * qx)
        else:
            for j in range(xj.shape[0]):
                dx = xj[j] - xi
                dy = yj[j] - yi
                r = math.sqrt(dx * dx + dy * dy)
                far = r >= _EPS
                inv = 1.0 / r
                inv = inv if far else 0.0
                hits += not far
                a_c += ci * (dx * inv) + si * (dy * inv)
                acc_c[j] -= cj[j] * (dx * inv) + sj[j] * (dy * inv)
        sums[0, i - i0] = a_c
        sums[2, i - i0] = a_s
        close += hits
    if close > 0:  # rare: attribute each coincident pair to both robots
        for i in range(i0, i1):
            for j in range(i + 1 if diag else j0, j1):
                dx = px[j] - px[i]
                dy = py[j] - py[i]
                if math.sqrt(dx * dx + dy * dy) < _EPS:
                    counts[0, i - i0] += 1
                    counts[1, j - j0] += 1


@njit(**INLINED)
def _plan_tile(t, px, py, s, c, avoid, d0, size, ti, tj, sums, counts) -> None:
    """:func:`_tile` ``t`` of a :class:`TilePlan`: rows of block ``ti[t]``, columns of ``tj[t]``,
    into its own buffers ``sums[t]``, ``counts[t]``."""
    n = px.shape[0]
    i0 = ti[t] * size
    j0 = tj[t] * size
    _tile(
        px, py, s, c, i0, min(n, i0 + size), j0, min(n, j0 + size), ti[t] == tj[t], avoid, d0,
        sums[t], counts[t],
    )  # fmt: skip


@njit(**INLINED)
def tiles_serial(px, py, s, c, avoid, d0, size, ti, tj, sums, counts) -> None:
    for t in range(ti.shape[0]):
        _plan_tile(t, px, py, s, c, avoid, d0, size, ti, tj, sums, counts)


@njit(parallel=True, **KERNEL)
def tiles_parallel(px, py, s, c, avoid, d0, size, ti, tj, sums, counts) -> None:
    for t in prange(ti.shape[0]):
        _plan_tile(t, px, py, s, c, avoid, d0, size, ti, tj, sums, counts)


@njit(**INLINED)
def complete_reduce(n, size, index, sums, counts, out_c, out_s, out_co) -> int:
    """Sum the tiles' partial sums robot by robot in a fixed tile order; returns the coincident
    slot count. ``out_c[i] = sum_j cos(beta_ij)``, ``out_s[i] = sum_j mu_ij sin(beta_ij)``,
    ``out_co[i]`` coincident neighbours of ``i``."""
    blocks = index.shape[0]
    total = 0
    for b in range(blocks):
        lo = b * size
        m = min(n, lo + size) - lo
        oc = out_c[lo : lo + m]
        os_ = out_s[lo : lo + m]
        oo = out_co[lo : lo + m]
        oc[:] = 0.0
        os_[:] = 0.0
        oo[:] = 0
        for k in range(blocks):  # fixed order: tiles (k, b) for k <= b, then (b, k) for k > b
            if k <= b:
                t = index[k, b]
                for r in range(m):
                    oc[r] += sums[t, 1, r]
                    os_[r] += sums[t, 3, r]
                    oo[r] += counts[t, 1, r]
            if k >= b:
                t = index[b, k]
                for r in range(m):
                    oc[r] += sums[t, 0, r]
                    os_[r] += sums[t, 2, r]
                    oo[r] += counts[t, 0, r]
        for r in range(m):
            total += oo[r]
    return total


@njit(**INLINED)
def complete_terms(
    px, py, s, c, avoid, d0, size, ti, tj, index, sums, counts, out_c, out_s, out_co
) -> int:
    """Serial :func:`tiles_serial` then :func:`complete_reduce`. The parallel driver calls
    :func:`tiles_parallel` instead, from Python (a parallel kernel called from another cached
    kernel can crash Numba when loaded from its cache), and the same reduction."""
    tiles_serial(px, py, s, c, avoid, d0, size, ti, tj, sums, counts)
    return complete_reduce(px.shape[0], size, index, sums, counts, out_c, out_s, out_co)
