"""The bearing pursuit law: its equilibrium, its linearisation, and the linearisation checked
against simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from circform.analysis.camera_theory import (
    camera_equilibrium,
    ideal_camera,
    stability_threshold,
)
from circform.analysis.metrics import center_spread
from circform.analysis.ring_theory import balanced_circle_state
from circform.errors import ConfigError
from circform.graphs import complete
from circform.laws import BearingOnlyLaw
from circform.laws.bearing_pursuit import BearingPursuitLaw
from circform.sensing.camera import CameraSensor
from circform.sensing.camera_model import CameraModel
from circform.sim import simulate

N = 5
V = OMEGA0 = 0.2


def test_pursues_the_first_robot_counter_clockwise_from_the_cut():
    law = BearingPursuitLaw(OMEGA0, 0.5, N)
    bearing = np.radians([[100.0, 36.0, -120.0, 0.0]])
    valid = np.array([[True, True, True, False]])
    # from -90 deg counter-clockwise: 36 comes first (-120 lies behind the cut)
    assert law.omega(bearing, valid)[0] == pytest.approx(OMEGA0)
    valid[0, 1] = False
    assert law.omega(bearing, valid)[0] == pytest.approx(OMEGA0 + 0.5 * math.radians(64.0))
    # nobody seen: the search turn
    search = BearingPursuitLaw(OMEGA0, 0.5, N, omega_search=1.0)
    assert search.omega(bearing, np.zeros_like(valid))[0] == 1.0
    # clockwise circling is the mirror image
    mirror = BearingPursuitLaw(-OMEGA0, 0.5, N)
    assert mirror.omega(-bearing, valid)[0] == pytest.approx(-law.omega(bearing, valid)[0])


def test_polygon_is_an_equilibrium_for_every_field_of_view_that_holds_pi_over_n():
    law = BearingPursuitLaw(OMEGA0, 0.5, N)
    x = balanced_circle_state(N, 1, v=V, omega0=OMEGA0)[None]
    for fov, lens in ((60.0, "pinhole"), (90.0, "pinhole"), (180.0, "omni"), (360.0, "omni")):
        cam = ideal_camera(CameraModel(fov_deg=fov, lens=lens, yaw_deg=36.0))
        sensor = CameraSensor(cam)
        sensor.reset(x, complete(N), np.random.default_rng(0), with_range=False)
        np.testing.assert_allclose(law(sensor.measure(0.0, x, None)), OMEGA0, atol=1e-12)


@pytest.mark.parametrize("kappa, verdict", [(0.03, "unstable"), (0.15, "stable"), (1.0, "stable")])
def test_linearisation_verdicts(kappa, verdict):
    cam = CameraModel(fov_deg=90.0, yaw_deg=36.0)
    eq = camera_equilibrium(BearingPursuitLaw(OMEGA0, kappa, N), cam, N, v=V)
    assert eq.residual < 1e-12
    assert eq.verdict == verdict
    assert eq.visible == 2 and eq.margin_deg == pytest.approx(9.0)
    # the three symmetry modes: rotation (0) and translation of the circle (+-i omega0)
    ev = eq.eigenvalues
    for target in (0.0, 1j * OMEGA0, -1j * OMEGA0):
        assert np.min(np.abs(ev - target)) < 1e-6


def test_stability_threshold_of_the_gain():
    cam = CameraModel(fov_deg=90.0, yaw_deg=36.0)
    k_c = stability_threshold(
        lambda k: BearingPursuitLaw(OMEGA0, k, N), cam, N, v=V, lo=0.01, hi=0.5, iters=14
    )
    assert 0.07 < k_c < 0.085
    # the threshold does not depend on the camera once pi/N is seen and nothing else is
    wide = CameraModel(fov_deg=60.0, yaw_deg=36.0)
    assert camera_equilibrium(BearingPursuitLaw(OMEGA0, k_c * 1.05, N), wide, N, v=V).verdict == (
        "stable"
    )


@pytest.mark.parametrize("kappa", [0.15, 1.0])
def test_decay_rate_of_the_linearisation_matches_simulation(kappa):
    """Centre spread near the polygon decays at the slowest eigenvalue's rate (sampled at 20 Hz,
    close to the continuous loop the linearisation describes)."""
    cam = ideal_camera(CameraModel(fov_deg=90.0, yaw_deg=36.0))
    law = BearingPursuitLaw(OMEGA0, kappa, N)
    predicted = camera_equilibrium(law, cam, N, v=V).decay_rate
    x0 = balanced_circle_state(N, 1, v=V, omega0=OMEGA0)[None]
    x0 = x0 + np.random.default_rng(0).normal(0.0, 1e-3, x0.shape)
    traj = simulate(
        x0,
        graph=complete(N),
        law=law,
        v=V,
        dt=0.05,
        t_final=180.0,
        integrator="sampled",
        sensor=CameraSensor(cam),
        record_every=20,
        backend="camera",  # the compiled loop (equal to the reference, tests/test_camera_fast.py)
    )
    spread = center_spread(traj.x, V, OMEGA0)[0]
    i1, i2 = np.searchsorted(traj.t, [80.0, 180.0])
    measured = -np.log(spread[i2] / spread[i1]) / (traj.t[i2] - traj.t[i1])
    assert measured == pytest.approx(predicted, rel=0.05)


def test_law17_facing_in_keeps_the_polygon_an_equilibrium():
    """The issue's measured step: a camera yawed +90 deg sees a set symmetric about 90 deg."""
    for fov, lens in ((90.0, "pinhole"), (120.0, "pinhole"), (180.0, "omni")):
        cam = CameraModel(fov_deg=fov, lens=lens, yaw_deg=90.0)
        eq = camera_equilibrium(BearingOnlyLaw(OMEGA0, 0.08), cam, N, v=V)
        assert eq.residual < 1e-12 and eq.verdict == "stable"
    # facing forward it is not even an equilibrium
    ahead = camera_equilibrium(BearingOnlyLaw(OMEGA0, 0.08), CameraModel(fov_deg=90.0), N, v=V)
    assert ahead.residual > 1e-3 and ahead.verdict == "none"


def test_bad_parameters_name_the_field():
    with pytest.raises(ConfigError, match="law.n"):
        BearingPursuitLaw(OMEGA0, 0.5, 1)
    with pytest.raises(ConfigError, match="law.omega0"):
        BearingPursuitLaw(0.0, 0.5, 5)
    with pytest.raises(ConfigError, match="law.kappa"):
        BearingPursuitLaw(OMEGA0, -1.0, 5)
