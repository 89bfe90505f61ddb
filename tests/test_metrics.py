import numpy as np
import pytest

from circform import graphs
from circform.analysis.metrics import (
    ConvergenceCriteria,
    center_spread,
    circle_centers,
    convergence,
    lyapunov_w,
    min_pairwise_distance,
    order_parameter,
    potential_energy,
    ring_polygon,
    ring_s,
)
from circform.errors import ConfigError


def polygon_state(n, d, radius=1.0, omega0=1.0):
    """Robots on one circle of the given radius at phases 2 pi d i / n, moving CCW."""
    psi = 2 * np.pi * d * np.arange(n) / n
    pos = radius * np.stack([np.cos(psi), np.sin(psi)], axis=-1)
    theta = psi + np.pi / 2 * np.sign(omega0)
    return np.column_stack([pos, theta])


def test_order_parameter_and_lyapunov():
    assert order_parameter(np.zeros(5)) == pytest.approx(1.0)
    assert order_parameter(polygon_state(5, 1)[:, 2]) == pytest.approx(0.0, abs=1e-15)
    theta = np.array([0.0, np.pi / 2])
    assert lyapunov_w(theta) == pytest.approx(2 / 2 * 0.5)  # |p|^2 = 1/2


def test_ring_s_is_maximal_at_the_antipodal_line():
    g = graphs.ring(6)
    values = {d: ring_s(polygon_state(6, d)[:, 2], g) for d in range(1, 6)}
    assert max(values, key=values.get) == 3
    assert values[3] == pytest.approx(6 * 2.0)  # every edge antipodal: 1 - cos(pi) = 2


def test_centres_of_a_balanced_circle_coincide():
    x = polygon_state(7, 1, radius=2.0, omega0=0.5) + np.array([3.0, -1.0, 0.0])
    np.testing.assert_allclose(circle_centers(x, 1.0, 0.5), np.tile([3.0, -1.0], (7, 1)))
    assert center_spread(x, 1.0, 0.5) == pytest.approx(0.0, abs=1e-12)
    assert center_spread(x, 1.0, 0.25) == pytest.approx(2.0)


def test_potential_energy_and_distance_closed_form():
    x = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    # the pair counts once from each side: 2 (d0/2 + log 2)
    assert potential_energy(x, graphs.complete(2), 1.0) == pytest.approx(2 * (0.5 + np.log(2)))
    assert min_pairwise_distance(polygon_state(4, 1)) == pytest.approx(np.sqrt(2))


@pytest.mark.parametrize("n, d", [(5, 2), (5, 3), (6, 3), (7, 4), (9, 4)])
def test_ring_polygon_identifies_d(n, d):
    got_d, phi0 = ring_polygon(polygon_state(n, d)[:, 2])
    assert got_d == d and phi0 == pytest.approx(2 * np.pi * d / n)
    noisy = polygon_state(n, d)[:, 2] + np.random.default_rng(0).normal(0, 0.1, n)
    assert ring_polygon(noisy) == (None, None)


def test_convergence_time_and_dwell():
    t = np.arange(0, 50.0, 1.0)
    balanced = polygon_state(5, 1)
    start = balanced.copy()
    start[:, 2] = 0.0
    x = np.where((t >= 20.0)[:, None, None], balanced, start)[None]
    out = convergence(t, x, v=1.0, omega0=1.0, criteria=ConvergenceCriteria(0.01, 0.01, 10.0))
    assert out["converged"][0] and out["convergence_time_s"][0] == 20.0
    out = convergence(t, x, v=1.0, omega0=1.0, criteria=ConvergenceCriteria(0.01, 0.01, 40.0))
    assert not out["converged"][0] and np.isnan(out["convergence_time_s"][0])
    with pytest.raises(ConfigError, match="dwell_s"):
        ConvergenceCriteria(dwell_s=-1.0)
