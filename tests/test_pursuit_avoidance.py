"""Bearing pursuit with collision avoidance: the repulsive turn in closed form, the polygon's
equilibrium and linearisation unchanged, and bodies kept apart in scripted encounters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from circform.analysis.camera_theory import camera_equilibrium
from circform.errors import ConfigError
from circform.graphs import complete
from circform.laws import LAWS
from circform.laws.bearing_pursuit import BearingPursuitLaw
from circform.laws.pursuit_avoidance import PursuitAvoidanceLaw, max_safety_distance
from circform.sensing.camera import CameraSensor
from circform.sensing.camera_model import CameraModel
from circform.sim import simulate

N = 5
V = OMEGA0 = 0.2


def law(**kw) -> PursuitAvoidanceLaw:
    return PursuitAvoidanceLaw(OMEGA0, 0.5, N, **{"safety_m": 1.0, "kappa_c": 2.0, **kw})


def test_registered_and_described():
    assert LAWS.resolve("pursuit_avoidance") is PursuitAvoidanceLaw
    d = law().describe()
    assert d["kind"] == "pursuit_avoidance" and d["safety_m"] == 1.0 and d["kappa_c"] == 2.0
    rebuilt = PursuitAvoidanceLaw(**{k: v for k, v in d.items() if k != "kind"})
    assert rebuilt == law()
    assert law().needs_range is True


def test_nothing_changes_beyond_the_safety_distance():
    rng = np.random.default_rng(3)
    bearing = rng.uniform(-math.pi, math.pi, (200, 4))
    valid = rng.random((200, 4)) < 0.7
    far = rng.uniform(1.0, 5.0, (200, 4))
    plain = BearingPursuitLaw(OMEGA0, 0.5, N).omega(bearing, valid)
    np.testing.assert_array_equal(law().omega(bearing, valid, far), plain)
    # a close robot that is not seen (invalid slot) does not count either
    near = np.where(valid, far, 0.3)
    np.testing.assert_array_equal(law().omega(bearing, valid, near), plain)


@pytest.mark.parametrize(
    "beta_deg, sign",
    [(30.0, -1.0), (0.0, -1.0), (-4.0, -1.0), (-6.0, 1.0), (-60.0, 1.0), (120.0, -1.0)],
)
def test_repulsive_turn_in_closed_form(beta_deg, sign):
    beta, rho = math.radians(beta_deg), 0.4
    pursued = np.radians([[36.0]])  # the pursued robot, far away: pursuit command omega0
    bearing = np.concatenate([pursued, [[beta]]], axis=-1)
    valid = np.ones((1, 2), dtype=bool)
    rng_ = np.array([[3.0, rho]])
    expected = 2.0 * (1 / rho - 1 / 1.0) * 0.5 * (1 + math.cos(beta)) * sign
    plain = BearingPursuitLaw(OMEGA0, 0.5, N).omega(bearing, valid)[0]
    assert law().omega(bearing, valid, rng_)[0] == pytest.approx(plain + expected, rel=1e-12)
    # clockwise circling is the mirror image
    mirror = PursuitAvoidanceLaw(-OMEGA0, 0.5, N, safety_m=1.0, kappa_c=2.0)
    assert mirror.omega(-bearing, valid, rng_)[0] == pytest.approx(-(plain + expected))


def test_needs_ranges_and_checks_its_parameters():
    with pytest.raises(ConfigError, match=r"^range: got None; this law needs ranges"):
        law().omega(np.zeros((1, 2)), np.ones((1, 2), dtype=bool))
    for key, value in (("safety_m", 0.0), ("kappa_c", -1.0), ("split_deg", 120.0)):
        with pytest.raises(ConfigError, match=rf"law\.{key}"):
            law(**{key: value})


def test_safety_distance_below_the_chord_is_required_by_a_run_config():
    from circform.config import load_config
    from tests.test_camera_configs import EXAMPLES

    assert max_safety_distance(N, 1.0) == pytest.approx(2 * math.sin(math.pi / 5))
    raw = load_config(EXAMPLES / "fov90_avoid.toml").to_dict()
    raw["law"]["safety_m"] = 1.2  # the pentagon's chord is 1.176 m
    from circform.config import RunConfig

    with pytest.raises(ConfigError, match=r"law\.safety_m.*1\.176"):
        RunConfig.from_dict(raw).make_law()


@pytest.mark.parametrize("fov, yaw", [(90.0, 54.0), (60.0, 39.0), (120.0, 69.0)])
def test_polygon_equilibrium_and_linearisation_are_the_pursuit_laws(fov, yaw):
    cam = CameraModel(fov_deg=fov, yaw_deg=yaw)
    safe = camera_equilibrium(law(safety_m=1.1, kappa_c=10.0), cam, N, v=V)
    plain = camera_equilibrium(BearingPursuitLaw(OMEGA0, 0.5, N), cam, N, v=V)
    assert safe.residual < 1e-12 and safe.verdict == "stable"
    np.testing.assert_allclose(safe.eigenvalues, plain.eigenvalues, atol=1e-9)
    assert safe.decay_rate == pytest.approx(0.1000, abs=5e-4)


def test_safety_distance_beyond_the_chord_breaks_the_equilibrium():
    cam = CameraModel(fov_deg=90.0, yaw_deg=54.0)
    eq = camera_equilibrium(law(safety_m=1.5, kappa_c=10.0), cam, N, v=V)
    assert eq.residual > 1e-3 and eq.verdict == "none"


def _run(make_law, x0: np.ndarray, camera: CameraModel, dt: float, t_final: float, every: int):
    """A reference-path camera run of ``make_law`` on the complete graph."""
    return simulate(
        x0,
        graph=complete(x0.shape[1]),
        law=make_law,
        v=V,
        dt=dt,
        t_final=t_final,
        integrator="sampled",
        control_dt=dt,
        omega_max=1.5,
        sensor=CameraSensor(camera),
        record_every=every,
        rng=np.random.default_rng(0),
        backend="numpy",
    )


def _closest_approach(make_law, x0: np.ndarray, camera: CameraModel) -> float:
    traj = _run(make_law, x0, camera, 0.05, 15.0, 1)
    xy = traj.x[..., :2]
    return float(np.linalg.norm(xy[:, :, 0] - xy[:, :, 1], axis=-1).min())


@pytest.mark.parametrize("lateral", [0.0, 0.1, -0.1])
def test_head_on_encounter_keeps_bodies_apart(lateral):
    """Two robots driving at each other (3 m apart, 0.4 m/s closing): pursuit alone touches
    (< 0.3 m); with the repulsive turn both turn right and pass left to left, 0.42 m apart
    (measured)."""
    x0 = np.array([[[-1.5, 0.0, 0.0], [1.5, lateral, math.pi]]])
    cam = CameraModel(fov_deg=90.0, yaw_deg=0.0, body_radius_m=0.15)
    # n = 2 robots with pursuit set to steer nowhere in particular: target pi/2 is abeam
    plain = BearingPursuitLaw(1e-9, 1e-9, 2)
    safe = PursuitAvoidanceLaw(1e-9, 1e-9, 2, safety_m=1.0, kappa_c=2.0)
    assert _closest_approach(plain, x0, cam) < 0.3
    assert _closest_approach(safe, x0, cam) > 0.35  # bodies 0.3 m apart touch


# -- the pursuit error's branch cut (error = "wrap" | "arc") ----------------------------------


@pytest.mark.parametrize("omega0", [OMEGA0, -OMEGA0])
def test_arc_error_in_closed_form(omega0):
    """``"arc"``: the error counter-clockwise from the cut (-90 deg), in [-126, 234) deg; it equals
    the wrapped error except for a robot between pi/N - pi (-144 deg) and the cut, where it is
    the wrapped one plus 360 deg (turn left, the long way round). Mirrored for omega0 < 0."""
    s = math.copysign(1.0, omega0)
    deg = np.arange(-179.5, 180.0, 1.0)
    wrapped = BearingPursuitLaw(omega0, 0.5, N)
    arc = BearingPursuitLaw(omega0, 0.5, N, error="arc")
    b = np.radians(s * deg)
    expected = s * np.radians(np.mod(deg + 90.0, 360.0) - 90.0 - 36.0)
    np.testing.assert_allclose(arc.bearing_error(b), expected, atol=1e-12)
    differ = (deg > -144.0) & (deg < -90.0)
    np.testing.assert_allclose(wrapped.bearing_error(b)[~differ], expected[~differ], atol=1e-12)
    np.testing.assert_allclose(
        wrapped.bearing_error(b)[differ] + s * 2 * math.pi, expected[differ], atol=1e-12
    )
    # through the law: one robot seen at -125 deg (a 270 deg lens at yaw 99 sees it, at its
    # edge -126): "wrap" turns right (out of view), "arc" left (saturating past omega_max)
    one = np.radians([[s * -125.0]])
    seen = np.ones((1, 1), dtype=bool)
    assert s * wrapped.omega(one, seen)[0] == pytest.approx(0.2 + 0.5 * math.radians(-161.0))
    assert s * arc.omega(one, seen)[0] == pytest.approx(0.2 + 0.5 * math.radians(199.0))
    safe = PursuitAvoidanceLaw(omega0, 0.5, N, error="arc")
    assert safe.pursuit.error == "arc" and safe.describe()["error"] == "arc"
    assert s * safe.omega(one, seen, np.array([[3.0]]))[0] == pytest.approx(
        0.2 + 0.5 * math.radians(199.0)
    )


def test_error_is_checked_and_read_from_a_config():
    with pytest.raises(ConfigError, match=r"law\.error.*allowed: wrap, arc"):
        BearingPursuitLaw(OMEGA0, 0.5, N, error="short")
    with pytest.raises(ConfigError, match=r"law\.error"):
        law(error="long")
    from circform.config import RunConfig, load_config
    from tests.test_camera_configs import EXAMPLES

    cfg = load_config(EXAMPLES / "fov270_avoid.toml")
    assert cfg.make_law().error == "arc" and cfg.make_law().pursuit.error == "arc"
    raw = cfg.to_dict()
    raw["law"]["error"] = 3
    with pytest.raises(ConfigError, match=r"law\.error"):
        RunConfig.from_dict(raw).make_law()


@pytest.mark.parametrize("fov, yaw", [(90.0, 54.0), (270.0, 99.0), (330.0, 99.0)])
def test_arc_error_keeps_the_equilibrium_and_linearisation(fov, yaw):
    cam = CameraModel(fov_deg=fov, lens="pinhole" if fov <= 150 else "omni", yaw_deg=yaw)
    arc = camera_equilibrium(law(safety_m=0.85, kappa_c=10.0, error="arc"), cam, N, v=V)
    plain = camera_equilibrium(BearingPursuitLaw(OMEGA0, 0.5, N), cam, N, v=V)
    assert arc.residual < 1e-12 and arc.verdict == "stable"
    np.testing.assert_allclose(arc.eigenvalues, plain.eigenvalues, atol=1e-9)
    assert arc.decay_rate == pytest.approx(0.1000, abs=5e-4)


def test_wrapped_error_locks_at_the_wide_lens_and_the_arc_error_does_not():
    """Three random starts that did not balance in the 200-seed study at 270 deg (trials 10, 20,
    35 of bench/camera_fov.py), here with a noise-free camera (no random draws): with the wrapped
    error the group moves off synchronised (|p| > 0.9 at 200 s) while one robot chatters at its
    image edge, seeing nobody in a large share of the samples; with "arc" all balance."""
    from circform.analysis.metrics import ConvergenceCriteria, convergence
    from circform.sim import random_initial_states

    x0 = random_initial_states(np.random.default_rng(2026), 200, N, arena=3.0, min_separation=0.4)
    x0 = x0[[10, 20, 35]]
    cam = CameraModel(
        fov_deg=270.0,
        lens="omni",
        yaw_deg=99.0,
        body_radius_m=0.15,
        centroid_noise_px=0.0,
        quantum_px=0.0,
        detect_half_px=0.0,
        width_noise_px=0.0,
    )
    out = {}
    for error in ("wrap", "arc"):
        safe = law(safety_m=0.85, kappa_c=10.0, omega_search=1.0, error=error)
        traj = _run(safe, x0, cam, 0.1, 200.0, 10)
        conv = convergence(
            traj.t, traj.x, v=V, omega0=OMEGA0, criteria=ConvergenceCriteria(0.05, 0.1, 10.0)
        )
        out[error] = (traj, conv)
    traj, conv = out["wrap"]
    assert not conv["converged"].any()
    assert (conv["order_parameter"][:, -50:] > 0.9).all()
    blind = (traj.n_visible[:, -50:] == 0).mean(axis=1).max(axis=-1)
    assert (blind > 0.3).all(), blind  # one robot per trial sees nobody often: the edge chatter
    traj, conv = out["arc"]
    assert conv["converged"].all(), conv["order_parameter"][:, -1]
    assert (traj.n_visible[:, -50:] > 0).all()


def test_compiled_camera_path_runs_the_arc_error_and_auto_picks_it():
    from circform.fast.camera_loop import unsupported
    from circform.sim import make_problem, random_initial_states

    x0 = random_initial_states(np.random.default_rng(8), 2, N, arena=3.0, min_separation=0.4)
    arc = BearingPursuitLaw(OMEGA0, 0.5, N, omega_search=1.0, error="arc")
    kw = dict(graph=complete(N), v=V, dt=0.1, t_final=5.0, integrator="sampled")
    kw["sensor"] = CameraSensor(CameraModel(fov_deg=270.0, lens="omni", yaw_deg=99.0))
    assert unsupported(make_problem(x0, law=arc, **kw)) is None
    auto = simulate(x0, law=arc, backend="auto", rng=np.random.default_rng(1), **kw)
    fast = simulate(x0, law=arc, backend="camera", rng=np.random.default_rng(1), **kw)
    ref = simulate(x0, law=arc, backend="numpy", rng=np.random.default_rng(1), **kw)
    np.testing.assert_array_equal(auto.x, fast.x)  # "auto" ran the compiled path
    np.testing.assert_allclose(fast.x, ref.x, rtol=0, atol=1e-9)
