"""Antipodal critical points of the complete graph are equilibria of (3) and are left (Thm 3.3)."""

import pytest

from circform.analysis.critical_points import (
    antipodal_configuration,
    antipodal_critical_points,
    critical_w,
    perturb_critical_point,
)
from circform.analysis.metrics import lyapunov_w
from circform.errors import ConfigError
from circform.studies.critical_points import perturb_critical_point_unicycles

CASES = [(n, m) for n in range(3, 9) for m, _ in antipodal_critical_points(n)]


def test_enumeration():
    assert [m for m, _ in antipodal_critical_points(7)] == [1, 2, 3]
    assert [m for m, _ in antipodal_critical_points(6)] == [1, 2]
    theta = antipodal_configuration(5, 2)
    assert lyapunov_w(theta) == pytest.approx(critical_w(5, 2)) == pytest.approx(0.1)


@pytest.mark.parametrize(("n", "m"), CASES)
def test_every_antipodal_point_is_left(n, m):
    run = perturb_critical_point(n, m, epsilon=1e-3, t_final=20.0, dt=0.02, seed=n * 10 + m)
    assert run.rhs_at_critical < 1e-12  # an equilibrium of (3)
    assert run.w[0] == pytest.approx(run.w_critical, abs=1e-2)
    assert run.w_monotone  # eq. (6)
    assert run.left
    assert run.w[-1] < 1e-6  # and reaches the balanced set p = 0
    assert run.distance[0] <= 1e-3 + 1e-12


def test_tiny_perturbation_is_left_too():
    # (3) is discontinuous at coincident z: a cluster splits at rate ~kappa whatever its size
    run = perturb_critical_point(6, 1, epsilon=1e-6, t_final=10.0, dt=0.02, seed=1)
    assert run.left and run.w_monotone


def test_bad_m():
    with pytest.raises(ConfigError, match="m"):
        antipodal_configuration(6, 3)
    with pytest.raises(ConfigError, match="m"):
        antipodal_configuration(6, 0)


@pytest.mark.parametrize(("n", "m"), [(4, 1), (5, 2), (6, 1), (7, 3)])
def test_unicycles_under_bearing_law_leave_the_antipodal_point(n, m):
    run = perturb_critical_point_unicycles(n, m, epsilon=1e-3, t_final=120.0, dt=0.1, seed=m)
    assert run.w[0] == pytest.approx(run.w_critical, abs=1e-4)
    assert run.left
    assert run.w[-1] < 1e-4  # balanced: |p| ~ 0
    # w(z) falls overall, but not monotonically: (6) holds for (3), not for (17) on unicycles
    assert run.w[len(run.w) // 2] < 0.5 * run.w_critical
