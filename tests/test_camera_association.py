"""The Kalman associator's parts: the joint assignment is optimal, ambiguity holds tracks, bad
keys name the field."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from circform.errors import ConfigError
from circform.sensing import camera_association as ca
from circform.sensing.camera import CameraSensor


def _reference_total(cost: np.ndarray, miss: float) -> float:
    """SciPy's optimum of one ``(K, D)`` problem, a track left out costing ``miss``."""
    k, d = cost.shape
    pad = np.zeros((k + d, k + d))
    pad[:k, :d] = cost
    pad[:k, d:] = miss
    rows, cols = linear_sum_assignment(pad)
    return float(pad[rows, cols].sum())


def _total(cost: np.ndarray, pick: np.ndarray, miss: float) -> float:
    return float(sum(cost[r, c] if c >= 0 else miss for r, c in enumerate(pick)))


@pytest.mark.parametrize("k, d", [(5, 5), (5, 7), (4, 3)])
def test_joint_assignment_is_optimal(k, d, monkeypatch):
    rng = np.random.default_rng(k * 10 + d)
    miss = 16.0
    cost = np.minimum(rng.exponential(8.0, (3, 4, k, d)), miss)
    picks = ca._assign(cost, miss)
    for b in range(3):
        for n in range(4):
            p = picks[b, n]
            used = p[p >= 0]
            assert len(set(used.tolist())) == len(used)  # a detection at most once
            assert _total(cost[b, n], p, miss) == pytest.approx(
                _reference_total(cost[b, n], miss), abs=1e-9
            )
    # the SciPy path (large problems) gives the same totals
    monkeypatch.setattr(ca, "MAX_PERMUTATION_SIZE", 2)
    big = ca._assign(cost, miss)
    for b in range(3):
        for n in range(4):
            assert _total(cost[b, n], big[b, n], miss) == pytest.approx(
                _total(cost[b, n], picks[b, n], miss), abs=1e-9
            )


def test_ambiguous_pairs_are_held():
    miss = 16.0
    # two tracks, two detections: exchanging them costs 1 more (ambiguous) or 18 more (clear)
    close = np.array([[[[1.0, 1.5], [1.5, 1.0]]]])
    clear = np.array([[[[1.0, 10.0], [10.0, 1.0]]]])
    pick = np.array([[[0, 1]]])
    assert ca._ambiguous(close, pick, miss, 4.0).tolist() == [[[True, True]]]
    assert ca._ambiguous(clear, pick, miss, 4.0).tolist() == [[[False, False]]]
    # one detection that two tracks explain almost equally well (a robot hidden behind another)
    one = np.array([[[[1.0], [2.0]]]])
    assert ca._ambiguous(one, np.array([[[0, -1]]]), miss, 4.0).tolist() == [[[True, True]]]
    far = np.array([[[[1.0], [miss]]]])
    assert ca._ambiguous(far, np.array([[[0, -1]]]), miss, 4.0).tolist() == [[[False, False]]]


def test_association_keys_name_the_field():
    with pytest.raises(ConfigError, match=r"sensing\.association"):
        CameraSensor(identity="associate", association="telepathy")
    with pytest.raises(ConfigError, match=r"sensing\.gate_sigma"):
        CameraSensor(identity="associate", gate_sigma=0.0)
    with pytest.raises(ConfigError, match=r"sensing\.ambiguity"):
        CameraSensor(identity="associate", ambiguity=-1.0)
    assert CameraSensor(identity="associate").describe()["association"] == "kalman"
