"""The compiled camera loop equals the reference loop to round-off, noise included.

Every compiled variant (pinhole and omni lenses, full circle, occlusion, detection probability,
centroid, width and bearing noise, monocular ranges, quantum a power of two or not, identified
slots, laws 17, 21 and pursuit) against the reference over several seeds; batched == looped;
same seed, same bits; what is not compiled falls back under ``"auto"`` with a reason."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from circform.errors import ConfigError
from circform.fast.camera_loop import unsupported
from circform.fast.trig import EXACT_MATH, asin_fast, atan2_fast, atan_fast, exp_array
from circform.graphs import complete, ring
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw, balanced_d0
from circform.laws.bearing_pursuit import BearingPursuitLaw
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
    law,
    cam,
    backend,
    *,
    identity="anonymous",
    t_final=30.0,
    control_dt=0.1,
    x0=X0,
    seed=3,
    misid=0.0,
):
    return simulate(
        x0,
        graph=complete(N),
        law=law,
        v=0.2,
        dt=0.1,
        t_final=t_final,
        integrator="sampled",
        control_dt=control_dt,
        omega_max=1.5,
        sensor=CameraSensor(cam, identity=identity, misid_rate=misid),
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
    with pytest.raises(ConfigError, match="backend"):  # a ring needs identities: not compiled
        simulate(x0, graph=ring(N), law=LAWS["17"], sensor=CameraSensor(identity="marker"), **kw)
    tracks = CameraSensor(identity="associate")
    with pytest.raises(ConfigError, match="backend"):
        simulate(x0, graph=complete(N), law=LAWS["17"], sensor=tracks, **kw)
    # "auto" falls back to the reference for these, and picks the compiled path otherwise
    auto = simulate(x0, graph=complete(N), law=LAWS["17"], sensor=tracks,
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
        "identity 'associate'": dict(graph=complete(N), sensor=CameraSensor(identity="associate")),
        "graph 'ring'": dict(graph=ring(N), sensor=CameraSensor(identity="identified")),
    }
    for reason, extra in cases.items():
        problem = make_problem(X0[:2], law=LAWS["17"], **kw, **extra)
        assert reason in unsupported(problem)
        auto = simulate(X0[:2], law=LAWS["17"], backend="auto", **kw, **extra)
        ref = simulate(X0[:2], law=LAWS["17"], backend="numpy", **kw, **extra)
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
