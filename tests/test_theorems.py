"""The paper's theorems as properties over many seeded runs (theory units: v = 1, omega0 = 1)."""

import dataclasses

import numpy as np
import pytest

from circform import graphs
from circform.analysis.metrics import center_spread, order_parameter, ring_polygon
from circform.laws import BearingOnlyLaw
from circform.sim import random_initial_states, simulate


@pytest.mark.parametrize("n", range(2, 13))
def test_theorem_3_3_complete_graph_balances(n):
    """Thm 3.3: on the complete graph, law (17) balances from (almost) every start."""
    x0 = random_initial_states(np.random.default_rng(1000 + n), 20, n, arena=4.0)
    traj = simulate(
        x0,
        graph=graphs.complete(n),
        law=BearingOnlyLaw(omega0=1.0, kappa=0.3),
        v=1.0,
        dt=0.1,
        t_final=150.0,
        record_every=1500,
    )
    final = traj.x[:, -1]
    assert np.all(order_parameter(final[..., 2]) < 1e-3)
    assert np.all(center_spread(final, 1.0, 1.0) < 1e-3)


@pytest.mark.parametrize("n", range(3, 10))
def test_theorem_3_5_ring_converges_to_stable_polygons(n):
    """Thm 3.5: every converged ring run ends in {n/d} with phi0 = 2 pi d/n in (pi/2, 3 pi/2).

    Converged: |p| < 1e-3 and centres within 2 cm (radius 1 m); the centres of larger rings
    close slowly, hence the longer horizon. Runs that do not converge (the theorem is local; a
    ring can also settle in split formations) are not counted, but most must converge.
    """
    x0 = random_initial_states(np.random.default_rng(2000 + n), 12, n, arena=4.0)
    traj = simulate(
        x0,
        graph=graphs.ring(n),
        law=BearingOnlyLaw(omega0=1.0, kappa=0.3),
        v=1.0,
        dt=0.1,
        t_final=100.0 * n,
        record_every=1000 * n,
    )
    final = traj.x[:, -1]
    converged = (order_parameter(final[..., 2]) < 1e-3) & (center_spread(final, 1.0, 1.0) < 2e-2)
    assert converged.mean() >= 0.5  # the property below must not hold vacuously
    for b in np.flatnonzero(converged):
        d, phi0 = ring_polygon(final[b, :, 2], tol=1e-3)
        assert d is not None
        assert np.pi / 2 < phi0 < 3 * np.pi / 2
        assert phi0 == pytest.approx(2 * np.pi * d / n, abs=1e-3)


@dataclasses.dataclass(frozen=True)
class PrintedSignLaw:
    """Law (17) fed the bearing of eq. (16) exactly as printed: atan2(y_i - y_j, x_i - x_j)."""

    inner: BearingOnlyLaw
    needs_range = False

    def __call__(self, meas):
        return self.inner.omega(meas.bearing + np.pi, meas.valid)

    def describe(self):
        return {**self.inner.describe(), "kind": "bearing_only"}


def _spread_after(law, omega0, t_final=200.0):
    x0 = random_initial_states(np.random.default_rng(7), 8, 5, arena=4.0)
    traj = simulate(
        x0,
        graph=graphs.complete(5),
        law=law,
        v=1.0,
        dt=0.1,
        t_final=t_final,
        record_every=2000,
    )
    final = traj.x[:, -1]
    return order_parameter(final[..., 2]), center_spread(final, 1.0, omega0)


def test_bearing_convention_evidence():
    """The README's evidence: with omega0 > 0 our convention balances; the printed one does not
    (centres drift apart); with omega0 < 0 the sgn(omega0) term makes clockwise circles balance."""
    p, spread = _spread_after(BearingOnlyLaw(1.0, 0.3), 1.0)
    assert np.all(p < 1e-3) and np.all(spread < 1e-3)
    p, spread = _spread_after(PrintedSignLaw(BearingOnlyLaw(1.0, 0.3)), 1.0)
    assert np.all(spread > 10.0)
    p, spread = _spread_after(BearingOnlyLaw(-1.0, 0.3), -1.0)
    assert np.all(p < 1e-3) and np.all(spread < 1e-3)
