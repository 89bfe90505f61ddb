"""Near a marginal ring polygon the centre spread decays as ds/dt = -c s^3 (so s ~ t^(-1/2))."""

import numpy as np
import pytest

from circform.errors import ConfigError
from circform.studies.marginal_decay import marginal_decay, marginal_polygons


def test_marginal_polygons_of_the_even_rings():
    """The unicycle loop's linearisation is marginal at {4/1}, {6/2}, {8/3}, {10/4}, and at no
    polygon of an odd ring (README, 'Stability of the ring polygons')."""
    assert [marginal_polygons(n) for n in (4, 6, 8, 10)] == [[1], [2], [3], [4]]
    assert all(marginal_polygons(n) == [] for n in (3, 5, 7, 9))
    with pytest.raises(ConfigError, match="no marginal polygon"):
        marginal_decay(5, seeds=[0], t_final=10.0)


def test_short_case_exponent_is_cubic():
    """{4/1}, 4 seeded starts, 4000 s: the pooled exponent m of ds/dt = -c s^m is 3 (the law
    whose solution falls as t^(-1/2)), and every start gives the same constant 2c."""
    result = marginal_decay(4, seeds=range(4), t_final=4000.0)
    assert result.d == 1 and len(result.kept) == 4  # the headings stay locked at {4/1}
    assert result.m == pytest.approx(3.0, abs=0.1)
    lo, median, hi = result.two_c()
    assert median > 0 and (hi - lo) / median < 0.01
    for trial in result.kept:
        assert trial.linear_residual < 0.02  # s^-2 is a straight line in t over the window
        assert trial.spread_end_m < trial.spread_start_m
        # the law, integrated over the window, gives the final spread
        span = result.t_final - result.fit_from_s
        predicted = (trial.spread_start_m**-2 + trial.two_c * span) ** -0.5
        assert trial.spread_end_m == pytest.approx(predicted, rel=0.02)
    # far from the asymptote the apparent power of s ~ t^-a is well below 1/2
    assert all(0 < t.apparent_power < 0.5 for t in result.kept)
    assert np.all(np.diff(result.spread[:, result.t >= result.fit_from_s], axis=1).mean(axis=1) < 0)


def test_time_to_tolerance_follows_the_law():
    result = marginal_decay(4, seeds=[0], t_final=400.0)
    trial = result.trials[0]
    t = trial.time_to(0.02, result.t_final)
    assert t == pytest.approx(400.0 + (0.02**-2 - trial.spread_end_m**-2) / trial.two_c)
    assert trial.time_to(1.0, result.t_final) == 0.0  # already within 1 m
