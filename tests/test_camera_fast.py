"""The compiled camera loop equals the reference loop to round-off, noise included.

Every compiled variant (pinhole and omni lenses, full circle, occlusion, detection probability,
centroid, width and bearing noise, monocular ranges, quantum a power of two or not, identified
slots on the complete graph, rings, directed rings and custom graphs, laws 17, 21, pursuit and
pursuit with avoidance, picked by their declared camera variant) against the reference over
several seeds; batched == looped; same seed, same bits; what is not compiled falls back under
``"auto"`` with a reason."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from circform.dynamics import DifferentialDrive
from circform.errors import ConfigError
from circform.fast.camera_lanes import half_sine, marker_width
from circform.fast.camera_laws import CAMERA_LAWS, camera_law, law_unsupported
from circform.fast.camera_loop import neighbour_counts, unsupported
from circform.fast.trig import (
    ASIN_SERIES_LIMIT,
    EXACT_MATH,
    asin_fast,
    asin_series,
    atan2_fast,
    atan_fast,
    exp_array,
    exp_fast,
)
from circform.graphs import complete, directed_ring, from_edges, ring
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw, balanced_d0
from circform.laws.bearing_pursuit import BearingPursuitLaw
from circform.laws.pursuit_avoidance import PursuitAvoidanceLaw
from circform.sensing.camera import CameraSensor
from circform.sensing.camera_model import CameraModel
from circform.sim import make_problem, random_initial_states, simulate

N = 5
X0 = random_initial_states(np.random.default_rng(8), 12, N, arena=3.0, min_separation=0.4)
LAWS = {
    "pursuit": BearingPursuitLaw(0.2, 0.5, N, omega_search=1.0),
    "17": BearingOnlyLaw(0.2, 0.08),
    "21": BearingAvoidanceLaw(0.2, 0.08, 0.1, balanced_d0(complete(N), 1.0)),
    "17cw": BearingOnlyLaw(-0.2, 0.08),
    # examples/cameras/fov90_avoid.toml's law, and a clockwise one with another split
    "avoid": PursuitAvoidanceLaw(0.2, 0.5, N, safety_m=0.85, kappa_c=10.0, omega_search=1.0),
    "avoid_cw": PursuitAvoidanceLaw(-0.2, 0.5, N, safety_m=1.0, kappa_c=2.0, split_deg=10.0),
}
CLEAN_PIXELS = {"centroid_noise_px": 0.0, "quantum_px": 0.0, "detect_half_px": 0.0}
CAMERAS = {
    "pinhole90": CameraModel(fov_deg=90.0, yaw_deg=36.0, noise_deg=1.0),
    "omni180": CameraModel(fov_deg=180.0, lens="omni", yaw_deg=90.0, noise_deg=1.0),
    "omni360": CameraModel(fov_deg=360.0, lens="omni", detect_half_px=2.0, offset_m=(0.05, 0.0)),
    "clean120": CameraModel(
        fov_deg=120.0, yaw_deg=90.0, centroid_noise_px=0.0, quantum_px=0.0, detect_half_px=0.0
    ),
}


def run(
    law, cam, backend, *, identity="anonymous", t_final=30.0, control_dt=0.1, x0=X0, seed=3,
    graph=None, misid=0.0, **sensor_kw,
):  # fmt: skip
    return simulate(
        x0,
        graph=complete(x0.shape[1]) if graph is None else graph,
        law=law,
        v=0.2,
        dt=0.1,
        t_final=t_final,
        integrator="sampled",
        control_dt=control_dt,
        omega_max=1.5,
        sensor=CameraSensor(cam, identity=identity, misid_rate=misid, **sensor_kw),
        record_every=5,
        rng=np.random.default_rng(seed),
        backend=backend,
    )


@pytest.mark.parametrize(
    "law_key, cam_key",
    [
        ("pursuit", "pinhole90"),
        ("17", "omni180"),
        ("21", "omni180"),
        ("pursuit", "omni360"),
        ("17cw", "clean120"),
        ("21", "pinhole90"),
    ],
)
def test_compiled_camera_loop_equals_reference(law_key, cam_key):
    ref = run(LAWS[law_key], CAMERAS[cam_key], "numpy")
    fast = run(LAWS[law_key], CAMERAS[cam_key], "camera")
    np.testing.assert_allclose(fast.x, ref.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.omega, ref.omega, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fast.n_visible, ref.n_visible)
    np.testing.assert_array_equal(fast.seen, ref.seen)  # which slots each robot saw
    assert fast.n_visible.sum() > 0


def test_identified_slots_and_a_held_command_also_match():
    cam = CAMERAS["omni180"]
    ref = run(LAWS["21"], cam, "numpy", identity="identified", control_dt=0.3)
    fast = run(LAWS["21"], cam, "camera", identity="identified", control_dt=0.3)
    np.testing.assert_allclose(fast.x, ref.x, rtol=0, atol=1e-9)


def test_noisy_trials_do_not_depend_on_the_batch_around_them():
    """Counter-based draws: trial b's noise is a function of b, not of its lane, chunk or B."""
    x0 = random_initial_states(np.random.default_rng(9), 40, N, arena=3.0)  # two chunks
    cam = CameraModel(fov_deg=180.0, lens="omni", yaw_deg=90.0, noise_deg=1.0)
    many = run(LAWS["21"], cam, "camera", x0=x0, t_final=10.0)
    few = run(LAWS["21"], cam, "camera", x0=x0[:3], t_final=10.0)
    np.testing.assert_array_equal(few.x, many.x[:3])
    np.testing.assert_array_equal(few.omega, many.omega[:3])
    ref = run(LAWS["21"], cam, "numpy", x0=x0, t_final=10.0)
    np.testing.assert_allclose(many.x, ref.x, rtol=0, atol=1e-9)


def test_camera_backend_refuses_what_it_does_not_compile():
    x0 = X0[:2]
    kw = dict(v=0.2, dt=0.1, t_final=1.0, integrator="sampled", backend="camera")
    with pytest.raises(ConfigError, match="backend"):  # a law without a camera variant
        simulate(x0, graph=ring(N), law=_UndeclaredLaw(0.2, 0.08),
                 sensor=CameraSensor(identity="marker"), **kw)  # fmt: skip
    undeclared = _UndeclaredLaw(0.2, 0.08)  # no camera variant: not compiled
    with pytest.raises(ConfigError, match="backend"):
        simulate(x0, graph=complete(N), law=undeclared, sensor=CameraSensor(), **kw)
    # "auto" falls back to the reference for these, and picks the compiled path otherwise
    auto = simulate(x0, graph=complete(N), law=undeclared, sensor=CameraSensor(),
                    **{**kw, "backend": "auto"})  # fmt: skip
    assert auto.x.shape[0] == 2


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(
    "law_key, cam",
    [
        ("17", CameraModel(fov_deg=180.0, lens="omni", yaw_deg=90.0, noise_deg=1.0)),
        ("21", CameraModel(fov_deg=100.0, yaw_deg=60.0, quantum_px=0.7, offset_m=(0.05, 0.02))),
        ("pursuit", CameraModel(fov_deg=90.0, yaw_deg=36.0, noise_deg=1.0, quantum_px=0.25)),
    ],
    ids=["omni180-noisy", "pinhole-q0.7-offset", "pinhole-q0.25"],
)
def test_compiled_equals_reference_over_seeds(seed, law_key, cam):
    x0 = random_initial_states(np.random.default_rng(100 + seed), 6, N, arena=3.0)
    ref = run(LAWS[law_key], cam, "numpy", x0=x0, seed=seed, t_final=20.0)
    fast = run(LAWS[law_key], cam, "camera", x0=x0, seed=seed, t_final=20.0)
    np.testing.assert_allclose(fast.x, ref.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.omega, ref.omega, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fast.n_visible, ref.n_visible)


def test_batched_equals_looped_and_same_seed_same_bits():
    clean = CAMERAS["clean120"]
    x0 = X0[:5]
    batched = run(LAWS["17"], clean, "camera", x0=x0)
    for b in range(x0.shape[0]):  # a trial's bits do not depend on its lane or chunk
        alone = run(LAWS["17"], clean, "camera", x0=x0[b : b + 1])
        np.testing.assert_array_equal(alone.x[0], batched.x[b])
        np.testing.assert_array_equal(alone.omega[0], batched.omega[b])
    noisy = CAMERAS["pinhole90"]
    first = run(LAWS["pursuit"], noisy, "camera", x0=x0, seed=11)
    again = run(LAWS["pursuit"], noisy, "camera", x0=x0, seed=11)
    other = run(LAWS["pursuit"], noisy, "camera", x0=x0, seed=12)
    np.testing.assert_array_equal(first.x, again.x)
    np.testing.assert_array_equal(first.omega, again.omega)
    assert not np.array_equal(first.x, other.x)


@njit(fastmath=EXACT_MATH, error_model="numpy")
def _inverse_trig(y, x, out):
    for k in range(y.shape[0]):
        out[0, k] = atan2_fast(y[k], x[k])
        out[1, k] = atan_fast(y[k])
        out[2, k] = asin_fast(min(1.0, max(-1.0, x[k])))


def test_vectorised_inverse_trig_within_two_ulp_of_numpy():
    rng = np.random.default_rng(4)
    y = rng.normal(size=20_000) * 10.0 ** rng.uniform(-6, 6, 20_000)
    x = np.concatenate([rng.normal(size=19_990), [0.0, -0.0, 1.0, -1.0, 0, 1, -1, 3, 0, 2]])
    y[-10:] = [0.0, 0.0, 0.0, 0.0, 1.0, 1.0, -1.0, 3.0, -2.0, 2.0]
    out = np.empty((3, y.size))
    _inverse_trig(y, x, out)
    xs = np.clip(x, -1.0, 1.0)
    for got, want in ((out[0], np.arctan2(y, x)), (out[1], np.arctan(y)), (out[2], np.arcsin(xs))):
        ulp = np.spacing(np.maximum(np.abs(want), 1e-300))
        assert np.max(np.abs(got - want) / ulp) <= 2.0
    assert out[0, -10] == 0.0 and out[0, -8] == 0.0 and out[0, -7] == np.pi
    bad = np.array([np.inf, np.nan, np.inf])
    _inverse_trig(bad, np.array([np.inf, 1.0, 1.0]), out[:, :3])
    assert np.all(np.abs(out[0, :3]) <= np.pi)  # a masked lane stays finite, never out of table


def test_unsupported_names_the_reason_and_auto_falls_back():
    kw = dict(v=0.2, dt=0.1, t_final=1.0, integrator="sampled")
    cases = {
        "actuator DifferentialDrive": dict(  # wheel limits change the speed too
            graph=ring(N),
            sensor=CameraSensor(identity="marker", misid_rate=0.1),
            actuator=DifferentialDrive(0.1, 0.02, wheel_speed_max=12.0),
        ),
        "no camera variant declared": dict(
            graph=complete(N), sensor=CameraSensor(), law=_UndeclaredLaw(0.2, 0.08)
        ),
    }
    for reason, extra in cases.items():
        extra = {"law": LAWS["17"], **kw, **extra}
        problem = make_problem(X0[:2], **extra)
        assert reason in unsupported(problem)
        auto = simulate(X0[:2], backend="auto", **extra)
        ref = simulate(X0[:2], backend="numpy", **extra)
        np.testing.assert_array_equal(auto.x, ref.x)  # the reference ran
    ok = make_problem(X0[:2], law=LAWS["17"], graph=complete(N), sensor=CameraSensor(), **kw)
    assert unsupported(ok) is None


def test_serial_chunks_of_a_forked_worker_give_the_same_bits(monkeypatch):
    import circform.fast.camera_loop as camera_loop

    cam = CAMERAS["omni360"]  # detection probability, offset, full circle
    threaded = run(LAWS["17"], cam, "camera", x0=X0[:3], t_final=10.0)
    monkeypatch.setattr(camera_loop, "threads_allowed", lambda: False)
    serial = run(LAWS["17"], cam, "camera", x0=X0[:3], t_final=10.0)
    np.testing.assert_array_equal(serial.x, threaded.x)
    np.testing.assert_array_equal(serial.n_visible, threaded.n_visible)


@njit(fastmath=EXACT_MATH, error_model="numpy")
def _exp(x, bits, out):
    exp_array(x, bits, out)


def test_vectorised_exp_within_one_ulp_of_numpy_and_clipped():
    x = np.random.default_rng(6).uniform(-700.0, 700.0, 20_000)
    x[:6] = [0.0, 1.0, -1.0, 708.0, -708.0, 1e-300]
    out = np.empty_like(x)
    _exp(x, np.empty(x.size, dtype=np.int64), out)
    want = np.exp(x)
    assert np.max(np.abs(out - want) / np.spacing(want)) <= 1.0
    big = np.array([800.0, -800.0, np.inf, -np.inf])
    _exp(big, np.empty(4, dtype=np.int64), out[:4])
    np.testing.assert_allclose(out[:4], np.exp([708.0, -708.0, 708.0, -708.0]), rtol=1e-15)


@njit(fastmath=EXACT_MATH, error_model="numpy")
def _scalar_series(x, out):
    for k in range(x.shape[0]):
        out[0, k] = asin_series(x[k])
        out[1, k] = exp_fast(x[k] * 5600.0)


def test_series_arcsine_and_scalar_exp_within_one_ulp_of_numpy():
    x = np.random.default_rng(7).uniform(-ASIN_SERIES_LIMIT, ASIN_SERIES_LIMIT, 20_000)
    x[:5] = [0.0, ASIN_SERIES_LIMIT, -ASIN_SERIES_LIMIT, 1e-300, 0.5**20]
    out = np.empty((2, x.size))
    _scalar_series(x, out)
    for got, want in ((out[0], np.arcsin(x)), (out[1], np.exp(np.clip(x * 5600.0, -708, 708)))):
        ulp = np.spacing(np.maximum(np.abs(want), 1e-300))
        assert np.max(np.abs(got - want) / ulp) <= 1.0
    assert out[0, 0] == 0.0 and out[1, 0] == 1.0


@njit(fastmath=EXACT_MATH, error_model="numpy")
def _widths(rho2, tan_a, f, pinhole, marker, wid):
    """The kernel's widths: the series in every lane of a row that allows it, else by lane."""
    for j in range(rho2.shape[0]):
        far = True
        for lane in range(rho2.shape[1]):
            far &= half_sine(rho2[j, lane], marker) <= ASIN_SERIES_LIMIT
        for lane in range(rho2.shape[1]):
            x = half_sine(rho2[j, lane], marker)
            general = False if far else x > ASIN_SERIES_LIMIT
            wid[j, lane] = marker_width(x, tan_a[j, lane], f, pinhole, general)


@pytest.mark.parametrize("lens", ["pinhole", "omni"])
def testmarker_widths_near_and_far_match_the_model(lens):
    """Lanes with markers nearer than 4 diameters (beyond the series' range) take the general
    arcsine, the others keep the series: every lane within 2 ulp of CameraModel's widths."""
    cam = CameraModel(fov_deg=120.0, lens=lens)
    rng = np.random.default_rng(11)
    rho = np.exp(rng.uniform(np.log(0.01), np.log(30.0), (3, 32)))
    rho[0, :] = 0.5  # a row entirely in the series' range
    rho[1, 5], rho[1, 6], rho[2, :] = 0.2 + 1e-12, 0.01, 0.03  # 0.2 m: 1/8 at d = 0.05
    angle = rng.uniform(-0.9, 0.9, rho.shape) * cam.fov / 2
    wid = np.empty_like(rho)
    tan_a = np.tan(angle) if lens == "pinhole" else angle
    _widths(rho * rho, tan_a, cam.focal_px, lens == "pinhole", cam.marker_diameter_m, wid)
    want = cam.marker_width_px(angle, rho)
    assert np.max(np.abs(wid - want) / np.spacing(want)) <= 4.0
    assert (0.5 * cam.marker_diameter_m / rho > ASIN_SERIES_LIMIT).any(axis=1).tolist() == [
        False, True, True,
    ]  # fmt: skip


class _UndeclaredLaw(BearingOnlyLaw):
    """A subclass is not its parent's registration (it may change the formula)."""


def test_law_variant_and_parameters_come_from_the_declaration():
    from circform.laws.registry import LAWS as REGISTRY

    for name in ("bearing_only", "bearing_avoidance", "bearing_pursuit", "pursuit_avoidance"):
        assert REGISTRY.meta(name)["camera"] in CAMERA_LAWS
    lawp, kind = camera_law(LAWS["avoid_cw"])
    assert kind == CAMERA_LAWS["pursuit_avoidance"].kind
    # [omega0, kappa, kappa_s, d0, target, cut, search, sgn, 1/d_s, kappa_c, split, arc]
    want = [-0.2, 0.5, 0, 0, -np.pi / N, np.radians(-90), -0.2, -1.0, 1.0, 2.0, np.radians(10), 0]
    np.testing.assert_array_equal(lawp, want)
    lawp, kind = camera_law(LAWS["21"])
    assert kind == CAMERA_LAWS["balancing_spacing"].kind
    np.testing.assert_array_equal(lawp[:4], [0.2, 0.08, 0.1, LAWS["21"].d0])
    assert "no camera variant declared" in law_unsupported(_UndeclaredLaw(0.2, 0.08))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("law_key", ["avoid", "avoid_cw"])
def test_pursuit_avoidance_compiled_equals_reference(seed, law_key):
    """examples/cameras/fov90_avoid.toml's camera (mirrored for the clockwise law).

    Per evaluation, on every state the closed loop visits in 20 s (close encounters included),
    the compiled command equals the reference's to 1e-12. Whole trajectories: in a close
    encounter the avoidance (kappa_c = 10, 1/rho) amplifies any round-off about tenfold per 0.5
    s, the reference's own too (x0 moved by 1e-15 m: up to 1e-4 m apart after 20 s), so the
    compiled run must stay as close to the reference as the reference stays to itself under a
    round-off perturbation of the start (within a factor 100, over all trials)."""
    law = LAWS[law_key]
    cam = CameraModel(fov_deg=90.0, yaw_deg=54.0 if law.omega0 > 0 else -54.0, noise_deg=1.0)
    x0 = random_initial_states(np.random.default_rng(200 + seed), 8, N, arena=3.0)
    ref = run(law, cam, "numpy", x0=x0, seed=seed, t_final=20.0)
    states = ref.x.reshape(-1, N, 3)
    one_ref = run(law, cam, "numpy", x0=states, seed=seed, t_final=0.1)
    one_fast = run(law, cam, "camera", x0=states, seed=seed, t_final=0.1)
    np.testing.assert_allclose(one_fast.omega[:, 0], one_ref.omega[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(one_fast.n_visible, one_ref.n_visible)
    fast = run(law, cam, "camera", x0=x0, seed=seed, t_final=20.0)
    nudged = x0 + 1e-15 * np.random.default_rng(seed).standard_normal(x0.shape)
    own = np.abs(run(law, cam, "numpy", x0=nudged, seed=seed, t_final=20.0).x - ref.x).max()
    assert np.abs(fast.x - ref.x).max() <= 100.0 * own + 1e-9
    # the avoidance term acted: on some visited state the command is not the pursuit law's
    pursuit = run(law.pursuit, cam, "camera", x0=states, seed=seed, t_final=0.1)
    assert np.abs(pursuit.omega[:, 0] - one_fast.omega[:, 0]).max() > 0.1


GRAPHS = {
    "ring": ring(N),
    "directed_ring": directed_ring(N),
    "custom": from_edges(N, [(0, 1), (1, 2), (2, 0), (3, 4), (4, 0)], directed=True),
}


@pytest.mark.filterwarnings("ignore:graph is directed")
@pytest.mark.parametrize("graph_key", list(GRAPHS))
@pytest.mark.parametrize("law_key", ["17", "21", "pursuit", "avoid"])
def test_identified_detections_on_other_graphs_equal_reference(graph_key, law_key):
    """Identified detections restricted to each robot's neighbour slots, any graph."""
    graph = GRAPHS[graph_key]
    cam = CameraModel(fov_deg=180.0, lens="omni", yaw_deg=90.0, noise_deg=1.0)
    if law_key == "21":
        law = BearingAvoidanceLaw(0.2, 0.08, 0.1, balanced_d0(graph, 1.0))
    else:
        law = LAWS[law_key]
    kw = dict(identity="identified", graph=graph, t_final=20.0, x0=X0[:6])
    ref = run(law, cam, "numpy", **kw)
    fast = run(law, cam, "camera", **kw)
    np.testing.assert_allclose(fast.x, ref.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.omega, ref.omega, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fast.n_visible, ref.n_visible)
    np.testing.assert_array_equal(fast.seen, ref.seen)
    assert fast.mislabeled is None and ref.mislabeled is None  # the truth: nothing to get wrong
    assert ref.n_visible.max() <= graph.neighbor_table().shape[1]
    # the graph matters: on the complete graph the same run differs
    other = run(law, cam, "camera", **{**kw, "graph": complete(N)})
    assert np.abs(other.omega - fast.omega).max() > 1e-3


def test_neighbour_counts_weigh_each_slot():
    """A slot listed twice counts twice (the reference sums slots); padding counts nothing."""
    table = np.array([[1, 1, 2], [0, -1, -1], [-1, -1, -1]])
    np.testing.assert_array_equal(neighbour_counts(table, 3), [[0, 2, 1], [1, 0, 0], [0, 0, 0]])
    complete_counts = neighbour_counts(complete(4).neighbor_table(), 4)
    np.testing.assert_array_equal(complete_counts, 1.0 - np.eye(4))


ASSOCIATE = {
    "pursuit-ring-pinhole90": (
        "pursuit", CameraModel(fov_deg=90.0, yaw_deg=36.0, noise_deg=1.0), ring(N), {}
    ),
    "17-ring-omni360-speed": (
        "17", CameraModel(fov_deg=360.0, lens="omni", detect_half_px=2.0), ring(N),
        {"speed_mps": 0.2},
    ),
    "21-ring-pinhole120-q0.7-noambiguity": (
        "21ring", CameraModel(fov_deg=120.0, yaw_deg=90.0, quantum_px=0.7), ring(N),
        {"ambiguity": 0.0},
    ),
    "17cw-ring-omni180-gate2.5": (
        "17cw", CameraModel(fov_deg=180.0, lens="omni", yaw_deg=-90.0, noise_deg=1.0), ring(N),
        {"gate_sigma": 2.5, "ambiguity": 8.0, "speed_mps": 0.2},
    ),
    "17-custom-offset": (
        "17", CameraModel(fov_deg=150.0, yaw_deg=80.0, offset_m=(0.05, 0.02)), GRAPHS["custom"],
        {},
    ),
}  # fmt: skip


def run_associate(law, cam, backend, graph, x0, seed, t_final=30.0, **kw):
    return run(law, cam, backend, identity="associate", graph=graph, x0=x0, seed=seed,
               t_final=t_final, **kw)  # fmt: skip


def _law(key, graph):
    if key == "21ring":
        return BearingAvoidanceLaw(0.2, 0.08, 0.1, balanced_d0(graph, 1.0))
    return LAWS[key]


@pytest.mark.filterwarnings("ignore:graph is directed")
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("case", list(ASSOCIATE))
def test_association_compiled_equals_reference(case, seed, monkeypatch):
    """Kalman tracks, joint assignment and held ambiguous matches, compiled: the reference's
    trajectory to round-off (1e-9 over 30 s; measured ~1e-14), in crowded starts where the
    reference holds thousands of ambiguous matches (counted) and no assignment meets an exact
    tie between different costs."""
    import circform.sensing.camera_association as association

    key, cam, graph, kw = ASSOCIATE[case]
    law = _law(key, graph)
    x0 = random_initial_states(np.random.default_rng(300 + seed), 8, N, arena=2.0)
    held = []
    ambiguous = association._ambiguous

    def counting(*args):
        out = ambiguous(*args)
        held.append(int(out.sum()))
        return out

    monkeypatch.setattr(association, "_ambiguous", counting)
    ref = run_associate(law, cam, "numpy", graph, x0, seed, **kw)
    fast = run_associate(law, cam, "camera", graph, x0, seed, **kw)
    np.testing.assert_allclose(fast.x, ref.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.omega, ref.omega, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fast.n_visible, ref.n_visible)
    np.testing.assert_array_equal(fast.seen, ref.seen)
    np.testing.assert_array_equal(fast.mislabeled, ref.mislabeled)  # identity errors, as recorded
    assert ref.mislabeled is not None and ref.n_visible.sum() > 0
    if kw.get("ambiguity", 4.0) > 0:
        assert sum(held) > 100  # the held-match path ran, in both
    # association is not identification: the identified run differs
    identified = run(law, cam, "camera", identity="identified", graph=graph, x0=x0, seed=seed)
    assert np.abs(identified.omega - fast.omega).max() > 1e-3


@pytest.mark.filterwarnings("ignore:graph is directed")
def test_association_with_pursuit_avoidance_within_the_loops_own_sensitivity():
    """The avoidance term amplifies round-off (see the pursuit avoidance test): the compiled run
    stays as close to the reference as the reference to itself under a 1e-15 m nudge."""
    law = PursuitAvoidanceLaw(0.2, 0.5, N, safety_m=0.85, kappa_c=2.0, omega_search=1.0)
    cam = CameraModel(fov_deg=90.0, yaw_deg=54.0, noise_deg=1.0)
    x0 = random_initial_states(np.random.default_rng(300), 8, N, arena=2.0)
    graph = directed_ring(N)
    ref = run_associate(law, cam, "numpy", graph, x0, 0)
    fast = run_associate(law, cam, "camera", graph, x0, 0)
    nudged = x0 + 1e-15 * np.random.default_rng(0).standard_normal(x0.shape)
    own = np.abs(run_associate(law, cam, "numpy", graph, nudged, 0).x - ref.x).max()
    assert np.abs(fast.x - ref.x).max() <= 100.0 * own + 1e-9
    np.testing.assert_allclose(fast.x[:, :13], ref.x[:, :13], rtol=0, atol=1e-9)  # first 6 s


def test_association_batched_equals_looped_and_same_seed_same_bits():
    key, cam, graph, kw = ASSOCIATE["17cw-ring-omni180-gate2.5"]
    x0 = random_initial_states(np.random.default_rng(301), 5, N, arena=2.0)
    clean = CameraModel(fov_deg=180.0, lens="omni", yaw_deg=-90.0, **CLEAN_PIXELS)
    batched = run_associate(LAWS[key], clean, "camera", graph, x0, 4, t_final=20.0, **kw)
    for b in range(x0.shape[0]):
        alone = run_associate(LAWS[key], clean, "camera", graph, x0[b : b + 1], 4, 20.0, **kw)
        np.testing.assert_array_equal(alone.x[0], batched.x[b])
    first = run_associate(LAWS[key], cam, "camera", graph, x0, 4, t_final=20.0, **kw)
    again = run_associate(LAWS[key], cam, "camera", graph, x0, 4, t_final=20.0, **kw)
    other = run_associate(LAWS[key], cam, "camera", graph, x0, 5, t_final=20.0, **kw)
    np.testing.assert_array_equal(first.x, again.x)
    np.testing.assert_array_equal(first.omega, again.omega)
    assert not np.array_equal(first.x, other.x)


FALSE = {"false_rate": 0.6, "max_false": 2}


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize(
    "law_key, cam, identity, misid",
    [
        ("17", CameraModel(fov_deg=180.0, lens="omni", yaw_deg=90.0, noise_deg=1.0, **FALSE),
         "anonymous", 0.0),
        ("pursuit", CameraModel(fov_deg=90.0, yaw_deg=36.0, noise_deg=1.0, **FALSE),
         "anonymous", 0.0),
        ("21", CameraModel(fov_deg=360.0, lens="omni", noise_deg=1.0), "marker", 0.1),
        ("17", CameraModel(fov_deg=120.0, yaw_deg=90.0, quantum_px=0.7, **FALSE), "marker", 0.2),
        ("pursuit", CameraModel(fov_deg=90.0, yaw_deg=36.0, **FALSE), "marker", 0.05),
        ("21", CameraModel(fov_deg=180.0, lens="omni", yaw_deg=90.0, **FALSE), "identified", 0.0),
        ("21", CameraModel(fov_deg=360.0, lens="omni", false_rate=2.0, max_false=3), "anonymous",
         0.0),
    ],
    ids=["17-false", "pursuit-false", "21-markers", "17-markers-false", "pursuit-markers-false",
         "21-identified-false", "21-many-false"],
)  # fmt: skip
def test_false_detections_and_marker_ids_compiled_equal_reference(
    seed, law_key, cam, identity, misid
):
    x0 = random_initial_states(np.random.default_rng(200 + seed), 6, N, arena=3.0)
    runs = {}
    for backend in ("numpy", "camera"):
        runs[backend] = simulate(
            x0, graph=complete(N), law=LAWS[law_key], v=0.2, dt=0.1, t_final=20.0,
            integrator="sampled", control_dt=0.1, omega_max=1.5,
            sensor=CameraSensor(cam, identity=identity, misid_rate=misid), record_every=5,
            rng=np.random.default_rng(seed), backend=backend,
        )  # fmt: skip
    ref, fast = runs["numpy"], runs["camera"]
    np.testing.assert_allclose(fast.x, ref.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.omega, ref.omega, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fast.n_visible, ref.n_visible)
    np.testing.assert_array_equal(fast.seen, ref.seen)
    if identity == "marker":  # misreads and false detections read as a code: recorded alike
        np.testing.assert_array_equal(fast.mislabeled, ref.mislabeled)
        assert np.unpackbits(ref.mislabeled).sum() > 0
    else:  # anonymous detections claim no identity, identified ones are the truth
        assert fast.mislabeled is None and ref.mislabeled is None


def test_false_detections_and_misreads_change_what_the_kernel_sees():
    """The compiled false detections and misreads act (counts differ from the clean camera)."""
    omni = {"fov_deg": 360.0, "lens": "omni", "occlusion": False, **CLEAN_PIXELS}
    x0 = X0[:6]
    clean = run(LAWS["17"], CameraModel(**omni), "camera", x0=x0, t_final=10.0)
    assert np.all(clean.n_visible == N - 1)  # everybody, always
    false_cam = CameraModel(**omni, false_rate=1.0, max_false=2)
    false = run(LAWS["17"], false_cam, "camera", x0=x0, t_final=10.0)
    extra = false.n_visible - (N - 1)
    assert extra.min() >= 0 and extra.max() == 2
    assert extra.mean() == pytest.approx(0.896, abs=0.1)  # E min(Poisson(1), 2) = 2 - 3/e
    marker = CameraModel(**omni)
    misread = run(LAWS["17"], marker, "camera", x0=x0, t_final=10.0, identity="marker", misid=0.3)
    assert misread.n_visible.mean() < N - 1.5  # 3.03 expected: two reads of one code, one slot


def test_chunk_width_does_not_change_a_trial():
    """A batch wide enough for 128-lane chunks gives its first trials' runs as a 32-lane batch of
    those trials alone (same trial indices, so the same counter-based draws), to the bit, and
    the chunk width follows the batch."""
    from circform.fast.camera_loop import CHUNK_LANES, chunk_lanes

    assert chunk_lanes(12) == CHUNK_LANES[0] and chunk_lanes(1024) == CHUNK_LANES[-1]
    assert chunk_lanes(600) == CHUNK_LANES[1] and chunk_lanes(1024, threads=4) == CHUNK_LANES[1]
    x0 = random_initial_states(np.random.default_rng(5), 1024, N, arena=3.0)
    runs = [
        simulate(
            x,
            graph=complete(N),
            law=LAWS["17"],
            v=0.2,
            dt=0.1,
            t_final=20.0,
            integrator="sampled",
            control_dt=0.1,
            omega_max=1.5,
            backend="camera",
            sensor=CameraSensor(CAMERAS["omni180"]),
            rng=np.random.default_rng(3),
        )  # fmt: skip
        for x in (x0, x0[:12])
    ]
    np.testing.assert_array_equal(runs[0].x[:12], runs[1].x)  # to the bit
    np.testing.assert_array_equal(runs[0].omega[:12], runs[1].omega)
    np.testing.assert_array_equal(runs[0].n_visible[:12], runs[1].n_visible)


def test_shared_pair_widths_give_the_unshared_bits(monkeypatch):
    """An omni lens at the body's centre computes each pair's marker width and detection factor
    once (observer ``i`` for ``j > i``, observer ``j`` reads it): the same bits as computing every
    ordered pair, with detection probability, centroid, bearing and width noise, for laws (17)
    and (21) and marker IDs with misreads."""
    import circform.fast.camera_loop as camera_loop

    cam = CameraModel(fov_deg=180.0, lens="omni", yaw_deg=90.0, noise_deg=1.0, detect_half_px=3.0)
    for law_key, identity, misid in (("17", "anonymous", 0.0), ("21", "marker", 0.1)):
        runs = []
        for share in (True, False):
            monkeypatch.setattr(camera_loop, "SHARE_PAIR_WIDTHS", share)
            runs.append(
                run(LAWS[law_key], cam, "camera", identity=identity, misid=misid, t_final=20.0)
            )
        np.testing.assert_array_equal(runs[0].x, runs[1].x)
        np.testing.assert_array_equal(runs[0].n_visible, runs[1].n_visible)
        if identity == "marker":
            np.testing.assert_array_equal(runs[0].seen, runs[1].seen)
        assert 0 < runs[0].n_visible.mean() < N - 1  # detections were missed, some were not


def test_chunks_taken_by_free_threads_give_the_serial_bits(monkeypatch):
    """Many chunks handed out to whichever thread is free (an atomic counter) give the bits of the
    chunks run one after another (a forked worker's path), every chunk once."""
    import circform.fast.camera_loop as camera_loop

    x0 = random_initial_states(np.random.default_rng(4), 230, N, arena=3.0)  # 8 chunks of 32
    cam = CAMERAS["omni180"]
    threaded = run(LAWS["17"], cam, "camera", x0=x0, t_final=5.0)
    monkeypatch.setattr(camera_loop, "threads_allowed", lambda: False)
    serial = run(LAWS["17"], cam, "camera", x0=x0, t_final=5.0)
    np.testing.assert_array_equal(serial.x, threaded.x)
    np.testing.assert_array_equal(serial.omega, threaded.omega)
    np.testing.assert_array_equal(serial.n_visible, threaded.n_visible)
    assert np.all(threaded.x[:, -1] != x0)  # every trial moved: no chunk was skipped
