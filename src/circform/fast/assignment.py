"""Compiled minimum-cost assignment, the same choice as the reference association's, ties included.

The reference (:func:`circform.sensing.camera_association._assign`) pads each image's track x
detection costs to a square ``m x m`` matrix and solves it exactly: for ``m <=
MAX_PERMUTATION_SIZE`` by enumerating ``itertools.permutations`` (the first minimum total, in
lexicographic order, summed row by row), beyond by SciPy's ``linear_sum_assignment``. The kernel
makes the same choice with the same rule in each regime:

- :func:`permutation_assign`: a depth-first walk over the permutations in the same order with the
  same prefix sums (so the same totals, bit for bit), skipping a branch whose prefix already
  reaches the best total (with costs ``>= 0`` a skipped total is never strictly smaller), or the
  full enumeration when a cost is negative;
- :func:`shortest_path_assign`: the shortest augmenting path method (Jonker-Volgenant as
  described by Crouse, "On implementing 2D rectangular assignment algorithms", IEEE Trans. AES
  52(4), 2016, pp. 1685-1686), with SciPy's rules where the method leaves a choice, so that ties
  resolve as SciPy resolves them: the costs are shifted by their minimum first; the unvisited
  columns are scanned from a list that starts in descending order and drops a visited column by
  moving the list's last entry into its place; among columns of equal reduced path cost the first
  in that scan wins unless a later one is still unassigned (it ends the path at once); rows are
  added in index order. Only additions and subtractions, in the same order, so the same bits.

Every scratch array is passed in (the camera kernel calls these per observer and lane, without
allocating); :func:`linear_sum_assignment` is the allocating front door (tests, studies).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from circform.fast.trig import EXACT_MATH

_OPTS = {"cache": True, "fastmath": EXACT_MATH, "error_model": "numpy", "forceinline": True}
"""Inlined by LLVM into the calling kernel (no call across compiled libraries, so the bits do not
depend on Numba's cache; ``tests/test_cache_bits.py``)."""


@njit(**_OPTS)
def permutation_assign(cost, m, perms, pick, used, col, nxt, part):
    """Rows ``0 .. m-1`` of ``cost`` to distinct columns ``0 .. m-1``: ``pick[r]``, the first
    minimum total in ``perms`` order (``(m!, m)``, ``itertools.permutations`` order), totals
    summed row by row. ``used, col, nxt``: scratch of ``m``; ``part``: of ``m + 1``."""
    nonneg = True
    for r in range(m):
        for c in range(m):
            nonneg = nonneg and cost[r, c] >= 0.0
    best = np.inf
    if not nonneg:
        bp = 0
        for p in range(perms.shape[0]):
            total = cost[0, perms[p, 0]]
            for r in range(1, m):
                total += cost[r, perms[p, r]]
            if total < best:
                best = total
                bp = p
        for r in range(m):
            pick[r] = perms[bp, r]
        return
    for c in range(m):
        used[c] = False
        pick[c] = perms[0, c]  # no total below inf (e.g. an infinite gate): the first, as argmin
    part[0] = 0.0
    d = 0
    nxt[0] = 0
    while d >= 0:
        c = nxt[d]
        while c < m and used[c]:
            c += 1
        if c == m:  # depth d exhausted: back up
            d -= 1
            if d >= 0:
                used[col[d]] = False
                nxt[d] = col[d] + 1
            continue
        total = part[d] + cost[d, c]
        nxt[d] = c + 1
        if d == m - 1:
            if total < best:
                best = total
                for r in range(d):
                    pick[r] = col[r]
                pick[d] = c
        elif total < best:
            col[d] = c
            used[c] = True
            part[d + 1] = total
            d += 1
            nxt[d] = 0


@njit(**_OPTS)
def shortest_path_assign(
    cost, nr, nc, col4row, reduced, u, v, path_cost, path, row4col, rows_seen, cols_seen, todo
):  # fmt: skip
    """Rows ``0 .. nr-1`` of ``cost`` (``nr <= nc``) to distinct columns: ``col4row[r]``, the
    minimum total, by shortest augmenting paths (module docstring). False when no finite
    assignment exists. Scratch: ``reduced (>= nr, >= nc)``; ``u, rows_seen`` of ``>= nr``;
    ``v, path_cost, path, row4col, cols_seen, todo`` of ``>= nc``."""
    low = np.inf
    for r in range(nr):
        for c in range(nc):
            low = min(low, cost[r, c])
    for r in range(nr):
        u[r] = 0.0
        col4row[r] = -1
        for c in range(nc):
            reduced[r, c] = cost[r, c] - low
    for c in range(nc):
        v[c] = 0.0
        path[c] = -1
        row4col[c] = -1
    for start in range(nr):
        # Dijkstra over alternating paths from the free row `start` to a free column
        for r in range(nr):
            rows_seen[r] = False
        for k in range(nc):
            todo[k] = nc - 1 - k
            path_cost[k] = np.inf
            cols_seen[k] = False
        left = nc
        row = start
        reach = 0.0
        sink = -1
        while sink < 0:
            rows_seen[row] = True
            at = -1
            lowest = np.inf
            for k in range(left):
                c = todo[k]
                r_cost = reach + reduced[row, c] - u[row] - v[c]
                if r_cost < path_cost[c]:
                    path[c] = row
                    path_cost[c] = r_cost
                pc = path_cost[c]
                if pc < lowest or (pc == lowest and row4col[c] < 0):
                    lowest = pc
                    at = k
            reach = lowest
            if not reach < np.inf:
                return False
            c = todo[at]
            if row4col[c] < 0:
                sink = c
            else:
                row = row4col[c]
            cols_seen[c] = True
            left -= 1
            todo[at] = todo[left]
        # dual update, then flip the path
        u[start] += reach
        for r in range(nr):
            if rows_seen[r] and r != start:
                u[r] += reach - path_cost[col4row[r]]
        for c in range(nc):
            if cols_seen[c]:
                v[c] -= reach - path_cost[c]
        c = sink
        while True:
            r = path[c]
            row4col[c] = r
            c, col4row[r] = col4row[r], c
            if r == start:
                break
    return True


def linear_sum_assignment(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, cols)`` of the minimum-cost assignment of a ``(R, C)`` cost matrix, as
    ``scipy.optimize.linear_sum_assignment`` returns them (rows ascending; a tall matrix is
    solved transposed), by :func:`shortest_path_assign`.

    Raises:
        ValueError: a cost is NaN or ``-inf``, or no finite assignment exists.
    """
    cost = np.asarray(cost, dtype=np.float64)
    if cost.ndim != 2:
        raise ValueError(f"cost: expected a 2-D matrix, got shape {cost.shape}")
    if np.isnan(cost).any() or np.isneginf(cost).any():
        raise ValueError("cost: contains NaN or -inf (allowed: finite or +inf)")
    tall = cost.shape[0] > cost.shape[1]
    work = np.ascontiguousarray(cost.T if tall else cost)
    nr, nc = work.shape
    if nr == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    col4row = np.empty(nr, dtype=np.int64)
    ok = shortest_path_assign(
        work, nr, nc, col4row, np.empty((nr, nc)), np.empty(nr), np.empty(nc), np.empty(nc),
        np.empty(nc, dtype=np.int64), np.empty(nc, dtype=np.int64), np.empty(nr, dtype=np.bool_),
        np.empty(nc, dtype=np.bool_), np.empty(nc, dtype=np.int64),
    )  # fmt: skip
    if not ok:
        raise ValueError("cost: no assignment of finite total cost exists")
    if tall:
        order = np.argsort(col4row)
        return col4row[order], order.astype(np.int64)
    return np.arange(nr, dtype=np.int64), col4row
