"""The compiled camera loop equals the reference loop to round-off, noise included."""

from __future__ import annotations

import numpy as np
import pytest

from circform.errors import ConfigError
from circform.graphs import complete, ring
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw, balanced_d0
from circform.laws.bearing_pursuit import BearingPursuitLaw
from circform.sensing.camera import CameraSensor
from circform.sensing.camera_model import CameraModel
from circform.sim import random_initial_states, simulate

N = 5
X0 = random_initial_states(np.random.default_rng(8), 12, N, arena=3.0, min_separation=0.4)
LAWS = {
    "pursuit": BearingPursuitLaw(0.2, 0.5, N, omega_search=1.0),
    "17": BearingOnlyLaw(0.2, 0.08),
    "21": BearingAvoidanceLaw(0.2, 0.08, 0.1, balanced_d0(complete(N), 1.0)),
    "17cw": BearingOnlyLaw(-0.2, 0.08),
}
CAMERAS = {
    "pinhole90": CameraModel(fov_deg=90.0, yaw_deg=36.0, noise_deg=1.0),
    "omni180": CameraModel(fov_deg=180.0, lens="omni", yaw_deg=90.0, noise_deg=1.0),
    "omni360": CameraModel(fov_deg=360.0, lens="omni", detect_half_px=2.0, offset_m=(0.05, 0.0)),
    "clean120": CameraModel(
        fov_deg=120.0, yaw_deg=90.0, centroid_noise_px=0.0, quantum_px=0.0, detect_half_px=0.0
    ),
}


def run(law, cam, backend, *, identity="anonymous", t_final=30.0, control_dt=0.1, x0=X0):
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
        sensor=CameraSensor(cam, identity=identity),
        record_every=5,
        rng=np.random.default_rng(3),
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


def test_block_draws_equal_successive_draws():
    """The compiled path draws a block of evaluations at once: the same numbers."""
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    block = a.normal(0.0, 0.3, (4, 3, 5, 5))
    step = np.stack([b.normal(0.0, 0.3, (3, 5, 5)) for _ in range(4)])
    np.testing.assert_array_equal(block, step)
    np.testing.assert_array_equal(a.random((2, 7)), np.stack([b.random(7) for _ in range(2)]))


def test_camera_backend_refuses_what_it_does_not_compile():
    x0 = X0[:2]
    kw = dict(v=0.2, dt=0.1, t_final=1.0, integrator="sampled", backend="camera")
    with pytest.raises(ConfigError, match="backend"):  # a ring needs identities: not compiled
        simulate(x0, graph=ring(N), law=LAWS["17"], sensor=CameraSensor(identity="marker"), **kw)
    false_cam = CameraModel(false_rate=0.5)
    with pytest.raises(ConfigError, match="backend"):
        simulate(x0, graph=complete(N), law=LAWS["17"], sensor=CameraSensor(false_cam), **kw)
    # "auto" falls back to the reference for these, and picks the compiled path otherwise
    auto = simulate(x0, graph=complete(N), law=LAWS["17"], sensor=CameraSensor(false_cam),
                    **{**kw, "backend": "auto"})  # fmt: skip
    assert auto.x.shape[0] == 2
