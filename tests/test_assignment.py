"""The compiled assignments make the reference association's choice, ties included.

Beyond ``MAX_PERMUTATION_SIZE`` the reference solves by SciPy's ``linear_sum_assignment``: the
compiled shortest augmenting path gives SciPy's rows and columns on every one of thousands of
random matrices, square and rectangular, with heavy ties (small integers, values clipped at a
gate, repeated values) and infeasible ones. Up to it the reference takes the first minimum of
``itertools.permutations``: the compiled depth-first walk gives the same permutation."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment as scipy_assignment

from circform.fast.assignment import linear_sum_assignment, permutation_assign
from circform.fast.camera_associate import permutations


def _random_cost(rng: np.random.Generator, kind: int, shape: tuple[int, int]) -> np.ndarray:
    if kind == 0:  # small integers: many optimal assignments
        return rng.integers(0, 3, shape).astype(float)
    if kind == 1:  # a gate: every pair beyond it costs the same
        return np.minimum(rng.exponential(8.0, shape), 16.0)
    if kind == 2:  # a few repeated values, some not exact in binary
        return rng.choice([0.0, 0.1 + 0.2, 0.3, 1.0, 16.0], shape)
    return rng.normal(0.0, 5.0, shape)  # negative costs (shifted by their minimum)


def _optimal_count(cost: np.ndarray) -> int:
    """How many permutations reach the minimum total of a small square matrix."""
    n = cost.shape[0]
    totals = [cost[np.arange(n), list(p)].sum() for p in itertools.permutations(range(n))]
    return int(np.sum(np.isclose(totals, min(totals), rtol=0, atol=1e-12)))


def test_shortest_path_equals_scipy_on_random_matrices_with_ties():
    rng = np.random.default_rng(13)
    mismatches, square, rectangular, tied, infeasible = 0, 0, 0, 0, 0
    for trial in range(4000):
        rows = int(rng.integers(1, 13))
        shape = (rows, rows if trial % 2 else int(rng.integers(1, 13)))
        cost = _random_cost(rng, (trial // 2) % 4, shape)
        if trial % 9 == 0:  # forbidden pairs, sometimes no finite assignment
            cost[rng.random(shape) < (0.3 if trial % 18 else 0.7)] = np.inf
        try:
            want = scipy_assignment(cost)
        except ValueError:
            want = None
        try:
            got = linear_sum_assignment(cost)
        except ValueError:
            got = None
        if want is None or got is None:
            infeasible += want is None
            mismatches += (want is None) != (got is None)
            continue
        same = np.array_equal(want[0], got[0]) and np.array_equal(want[1], got[1])
        mismatches += not same
        square += shape[0] == shape[1]
        rectangular += shape[0] != shape[1]
        if shape[0] == shape[1] <= 6 and np.isfinite(cost).all():
            tied += _optimal_count(cost) > 1
    assert mismatches == 0, (mismatches, square, rectangular, tied, infeasible)
    assert square > 2000 and rectangular > 1500 and infeasible > 40
    assert tied > 100  # the matrices did have several optimal assignments to choose between


def test_shortest_path_closed_forms():
    rows, cols = linear_sum_assignment(np.ones((4, 4)))  # a constant matrix: the identity
    np.testing.assert_array_equal(cols, [0, 1, 2, 3])
    cost = np.array([[4.0, 1.0, 3.0], [2.0, 0.0, 5.0], [3.0, 2.0, 2.0]])  # optimum 1 + 2 + 2
    rows, cols = linear_sum_assignment(cost)
    np.testing.assert_array_equal(cols, [1, 0, 2])
    tall = np.array([[4.0, 1.0], [2.0, 0.5], [3.0, 2.0]])  # every column once: 1 + 2
    rows, cols = linear_sum_assignment(tall)
    np.testing.assert_array_equal(rows, [0, 1])
    np.testing.assert_array_equal(cols, [1, 0])
    with pytest.raises(ValueError, match="NaN"):
        linear_sum_assignment(np.array([[np.nan, 1.0], [1.0, 0.0]]))
    with pytest.raises(ValueError, match="finite"):
        linear_sum_assignment(np.array([[np.inf, np.inf], [1.0, 0.0]]))


@pytest.mark.parametrize("m", [1, 2, 3, 5, 7])
def test_permutation_walk_takes_the_first_minimum_of_the_enumeration(m):
    """The reference's rule: argmin over ``itertools.permutations`` of the row-order sums."""
    rng = np.random.default_rng(m)
    perms = permutations(m)
    scratch = (
        np.empty(m, dtype=np.int64), np.empty(m, dtype=np.bool_), np.empty(m, dtype=np.int64),
        np.empty(m, dtype=np.int64), np.empty(m + 1),
    )  # fmt: skip
    tied = 0
    for trial in range(60 if m == 7 else 300):
        cost = _random_cost(rng, trial % 4, (m, m))
        totals = cost[np.arange(m)[None, :], perms].sum(axis=-1)
        want = perms[np.argmin(totals)]
        pick = scratch[0]
        permutation_assign(cost, m, perms, pick, *scratch[1:])
        np.testing.assert_array_equal(pick, want)
        tied += np.sum(totals == totals.min()) > 1
    if m >= 3:
        assert tied > 10


def test_permutation_table_is_itertools_order_and_a_placeholder_beyond():
    np.testing.assert_array_equal(permutations(3), list(itertools.permutations(range(3))))
    assert permutations(8).shape == (1, 1)  # shortest paths there
