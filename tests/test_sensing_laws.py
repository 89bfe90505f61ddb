import numpy as np
import pytest

from circform import graphs
from circform.errors import ConfigError, StateError
from circform.laws import (
    BearingAvoidanceLaw,
    BearingOnlyLaw,
    balanced_d0,
    potential,
    potential_gradient_norm,
)
from circform.rotating import rotating_frame_law
from circform.sensing import bearings_from_positions, ideal_measurements


def test_bearing_convention_closed_form():
    # robot 0 at the origin heading +x; robot 1 straight to its left, robot 2 behind it
    x = np.array([[[0.0, 0.0, 0.0], [0.0, 1.0, 0.5], [-2.0, 0.0, 0.0]]])
    m = ideal_measurements(x, graphs.complete(3), with_range=True)
    # slots of robot 0 are robots 1 and 2
    np.testing.assert_allclose(m.bearing[0, 0], [np.pi / 2, np.pi])
    np.testing.assert_allclose(m.range[0, 0], [1.0, 2.0])
    # robot 1 (heading 0.5 rad) sees robot 0 straight down: -pi/2 - 0.5
    np.testing.assert_allclose(m.bearing[0, 1, 0], -np.pi / 2 - 0.5)
    assert m.valid.all()


def test_bearings_from_positions_matches_ideal_sensor():
    rng = np.random.default_rng(3)
    x = rng.uniform(-2, 2, (1, 4, 3))
    m = ideal_measurements(x, graphs.complete(4), with_range=True)
    bearing, rho, valid = bearings_from_positions(x[0, 0], x[0, 1:, :2])
    np.testing.assert_allclose(bearing, m.bearing[0, 0], atol=1e-15)
    np.testing.assert_allclose(rho, m.range[0, 0], atol=1e-15)
    assert valid.all()


def test_coincident_robots_have_no_bearing_and_are_counted():
    x = np.array([[[1.0, 1.0, 0.0], [1.0, 1.0, -0.2], [3.0, 1.0, 0.0]]])
    m = ideal_measurements(x, graphs.complete(3), with_range=True)
    assert not m.valid[0, 0, 0] and not m.valid[0, 1, 0]
    assert m.valid[0, 0, 1] and m.valid[0, 2].all()
    assert m.coincident.tolist() == [2]  # the pair, seen from both sides
    assert np.isfinite(m.bearing).all() and m.bearing[0, 0, 0] == 0.0
    assert m.range[0, 0, 0] == np.inf
    law = BearingAvoidanceLaw(0.2, 0.1, 0.1, 1.0)
    omega = law(m)
    assert np.isfinite(omega).all()
    # robot 0 sees only robot 2 (straight ahead, cos = 1, sin = 0)
    np.testing.assert_allclose(omega[0, 0], 0.2 - 0.1 * 1.0)


def test_bearing_only_law_closed_form():
    law = BearingOnlyLaw(omega0=0.5, kappa=0.2)
    bearing = np.array([0.0, np.pi / 3, np.pi])
    valid = np.array([True, True, False])
    np.testing.assert_allclose(law.omega(bearing, valid), 0.5 - 0.2 * (1.0 + 0.5))
    # clockwise circling flips the balancing sign (mirror symmetry)
    np.testing.assert_allclose(BearingOnlyLaw(-0.5, 0.2).omega(bearing, valid), -0.5 + 0.2 * 1.5)
    # mirror image: negate bearings and omega0 -> negated omega
    np.testing.assert_allclose(
        BearingOnlyLaw(-0.5, 0.2).omega(-bearing, valid), -law.omega(bearing, valid)
    )


def test_avoidance_term_repels_and_attracts():
    d0 = 1.0
    assert potential_gradient_norm(0.5, d0) < 0 < potential_gradient_norm(2.0, d0)
    assert potential_gradient_norm(d0, d0) == 0.0
    rho = np.linspace(0.2, 5, 200)
    assert rho[np.argmin(potential(rho, d0))] == pytest.approx(d0, abs=0.03)
    law = BearingAvoidanceLaw(omega0=0.2, kappa=1e-9, kappa_s=0.5, d0=d0)
    left = np.array([np.pi / 2])
    # close neighbour on the left: turn right (omega below omega0); far: turn left
    assert law.omega(left, np.array([True]), np.array([0.5]))[()] < 0.2
    assert law.omega(left, np.array([True]), np.array([2.0]))[()] > 0.2
    with pytest.raises(ConfigError, match="ranges"):
        law.omega(left, np.array([True]))


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: BearingOnlyLaw(0.2, -0.1), "law.kappa"),
        (lambda: BearingOnlyLaw(0.2, 0.0), "law.kappa"),
        (lambda: BearingOnlyLaw(0.0, 0.1), "law.omega0"),
        (lambda: BearingOnlyLaw(float("nan"), 0.1), "law.omega0"),
        (lambda: BearingAvoidanceLaw(0.2, 0.1, -1.0, 1.0), "law.kappa_s"),
        (lambda: BearingAvoidanceLaw(0.2, 0.1, 0.1, 0.0), "law.d0"),
    ],
)
def test_bad_gains_raise(make, field):
    with pytest.raises(ConfigError, match=field):
        make()


def test_rotating_frame_law_vanishes_at_splay_and_balances():
    n = 6
    psi = 2 * np.pi * np.arange(n) / n
    z = np.stack([np.cos(psi), np.sin(psi)], axis=-1)[None]
    np.testing.assert_allclose(rotating_frame_law(z, 1.0, graphs.complete(n)), 0.0, atol=1e-12)
    # two robots close on the circle push apart: the one ahead speeds up
    psi = np.array([0.0, 0.1])
    z = np.stack([np.cos(psi), np.sin(psi)], axis=-1)[None]
    u = rotating_frame_law(z, 1.0, graphs.complete(2))
    assert u[0, 1] > 0 > u[0, 0]


@pytest.mark.parametrize("n", [3, 5, 8])
def test_balanced_d0_zeroes_radial_force(n):
    radius = 1.7
    g = graphs.complete(n)
    d0 = balanced_d0(g, radius)
    psi = 2 * np.pi * np.arange(n) / n
    pos = radius * np.stack([np.cos(psi), np.sin(psi)], axis=-1)
    diff = pos[1:] - pos[0]
    rho = np.linalg.norm(diff, axis=1)
    force = (potential_gradient_norm(rho, d0)[:, None] * diff / rho[:, None]).sum(axis=0)
    np.testing.assert_allclose(force, 0.0, atol=1e-12)
    ring = graphs.ring(5)
    assert balanced_d0(ring, 1.0, d=2) == pytest.approx(2 * np.sin(2 * np.pi / 5))


def test_bearings_from_positions_rejects_nan():
    with pytest.raises(StateError, match="pose"):
        bearings_from_positions([0.0, np.nan, 0.0], [[1.0, 1.0]])
