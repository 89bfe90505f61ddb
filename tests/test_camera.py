"""Camera sensor models: closed-form views, the pixel noise derivation, identities."""

from __future__ import annotations

import math

import numpy as np
import pytest

from circform.errors import ConfigError
from circform.graphs import complete, ring
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw, balanced_d0
from circform.sensing.camera import CameraSensor
from circform.sensing.camera_model import CameraModel
from circform.sensing.camera_view import camera_view
from circform.sim import random_initial_states

IDEAL = {
    "centroid_noise_px": 0.0,
    "quantum_px": 0.0,
    "detect_half_px": 0.0,
    "width_noise_px": 0.0,
}


def poses(*rows: tuple[float, float, float]) -> np.ndarray:
    return np.asarray(rows, dtype=float)[None]


def test_robot_exactly_behind_another_is_not_seen():
    cam = CameraModel(fov_deg=90.0, body_radius_m=0.15)
    # observer at 0 facing +x; robot 1 at 1 m, robot 2 exactly behind it at 2 m, robot 3 off-line
    x = poses((0, 0, 0), (1, 0, 0.3), (2, 0, 1.0), (2, 0.5, 0))
    view = camera_view(x, cam)
    assert view.in_view[0, 0, 1:].all()
    assert view.visible[0, 0].tolist() == [False, True, False, True]
    # the line of sight to robot 3 misses robot 1's disc: distance 0.5/sqrt(4.25)*1 = 0.2425 m
    cam_thick = CameraModel(fov_deg=90.0, body_radius_m=0.25)
    assert not camera_view(x, cam_thick).visible[0, 0, 3]
    # a robot behind the target does not hide it; without occlusion everything in view is seen
    assert camera_view(x, CameraModel(fov_deg=90.0, occlusion=False)).visible[0, 0, 1:].all()


def test_field_of_view_boundary_with_yaw():
    half = math.radians(45.0)
    yaw = math.radians(36.0)
    cam = CameraModel(fov_deg=90.0, yaw_deg=36.0, occlusion=False)
    angles = [yaw + half, yaw - half, yaw + half + 1e-6, yaw - half - 1e-6, yaw]
    rows = [(0.0, 0.0, 0.0)] + [(3 * math.cos(a), 3 * math.sin(a), 0.0) for a in angles]
    view = camera_view(poses(*rows), cam)
    assert view.visible[0, 0, 1:].tolist() == [True, True, False, False, True]
    np.testing.assert_allclose(view.bearing[0, 0, 1:], angles, atol=1e-12)
    np.testing.assert_allclose(view.angle[0, 0, 5], 0.0, atol=1e-12)


def test_mounting_offset_moves_the_viewpoint():
    cam = CameraModel(fov_deg=90.0, offset_m=(0.1, 0.0), occlusion=False)
    view = camera_view(poses((0, 0, math.pi / 2), (0, 1.1, 0)), cam)
    assert view.rho[0, 0, 1] == pytest.approx(1.0)
    assert view.bearing[0, 0, 1] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(
    "lens, fov, angle_deg",
    [
        ("pinhole", 90.0, 0.0),
        ("pinhole", 90.0, 35.0),
        ("pinhole", 60.0, 20.0),
        ("omni", 360.0, 100.0),
    ],
)
@pytest.mark.parametrize("sigma_px", [0.0, 0.3, 1.5])
def test_pixel_model_bearing_noise_matches_its_derivation(lens, fov, angle_deg, sigma_px):
    cam = CameraModel(fov_deg=fov, lens=lens, resolution_px=320, centroid_noise_px=sigma_px)
    rng = np.random.default_rng(11)
    m = 40000
    a = math.radians(angle_deg)
    # targets spread over a few pixels about angle a (uniform sub-pixel phase)
    du = rng.uniform(-2.0, 2.0, m)
    u = cam.project(a) + du
    true = cam.unproject(u)
    measured = cam.unproject(cam.quantise(u + rng.normal(0.0, sigma_px, m) if sigma_px else u))
    err = measured - true
    derived = float(cam.bearing_noise_std(a))
    assert np.std(err) == pytest.approx(derived, rel=0.10)
    assert abs(np.mean(err)) < 0.1 * derived


def test_sensor_bearing_noise_over_moving_targets_matches_derivation():
    cam = CameraModel(
        fov_deg=90.0, resolution_px=160, centroid_noise_px=0.4, noise_deg=0.2, detect_half_px=0.0
    )
    sensor = CameraSensor(cam, identity="identified")
    b = 4000
    rng = np.random.default_rng(3)
    r = rng.uniform(1.0, 3.0, b)
    a = rng.uniform(-0.2, 0.2, b)
    x = np.zeros((b, 2, 3))
    x[:, 1, 0], x[:, 1, 1] = r * np.cos(a), r * np.sin(a)
    sensor.reset(x, complete(2), np.random.default_rng(0), with_range=False)
    meas = sensor.measure(0.0, x, None)
    assert meas.valid[:, 0, 0].all()
    err = meas.bearing[:, 0, 0] - a
    derived = np.sqrt(np.mean(cam.bearing_noise_std(a) ** 2))
    assert np.std(err) == pytest.approx(derived, rel=0.10)


def test_monocular_range_noise_matches_derivation():
    cam = CameraModel(
        fov_deg=90.0,
        resolution_px=640,
        width_noise_px=0.5,
        **{k: v for k, v in IDEAL.items() if k != "width_noise_px"},
    )
    sensor = CameraSensor(cam, identity="identified")
    b = 20000
    x = np.zeros((b, 2, 3))
    x[:, 1, 0] = 2.0
    sensor.reset(x, complete(2), np.random.default_rng(0), with_range=True)
    rho = sensor.measure(0.0, x, None).range[:, 0, 0]
    assert np.std(rho) == pytest.approx(float(cam.range_noise_std(0.0, 2.0)), rel=0.10)
    assert np.median(rho) == pytest.approx(2.0, rel=0.01)
    # without width noise the range is exact
    exact = CameraSensor(CameraModel(**IDEAL), identity="identified")
    exact.reset(x[:2], complete(2), np.random.default_rng(0), with_range=True)
    np.testing.assert_allclose(exact.measure(0.0, x[:2], None).range[:, 0, 0], 2.0, rtol=1e-12)


def test_detection_probability_falls_with_marker_size():
    cam = CameraModel(fov_deg=90.0, resolution_px=320, detect_half_px=3.0, detect_slope_px=0.5)
    sensor = CameraSensor(cam, identity="identified")
    b = 20000
    rows = []
    for dist in (1.0, 2.67, 4.0, 16.0):
        x = np.zeros((b, 2, 3))
        x[:, 1, 0] = dist
        sensor.reset(x, complete(2), np.random.default_rng(1), with_range=False)
        rate = sensor.measure(0.0, x, None).valid[:, 0, 0].mean()
        expected = float(cam.detection_probability(cam.marker_width_px(0.0, dist)))
        assert rate == pytest.approx(expected, abs=0.015)
        rows.append(rate)
    assert rows == sorted(rows, reverse=True) and rows[0] > 0.99 and rows[-1] < 0.01


def test_false_detections_per_image():
    cam = CameraModel(fov_deg=90.0, false_rate=0.5, max_false=3)
    sensor = CameraSensor(cam, identity="anonymous")
    b = 20000
    x = np.zeros((b, 2, 3))
    x[:, 1, 0] = -3.0  # behind: never seen, every detection is false
    sensor.reset(x, complete(2), np.random.default_rng(2), with_range=False)
    meas = sensor.measure(0.0, x, None)
    counts = meas.valid[:, 0].sum(axis=-1)
    assert meas.valid.shape[-1] == 1 + 3
    assert counts.mean() == pytest.approx(0.5, rel=0.05)  # P(>3) is 0.2%: the cap hardly binds
    assert np.all(np.abs(meas.bearing[:, 0][meas.valid[:, 0]]) <= math.radians(45.0) + 1e-9)


@pytest.mark.parametrize("law_kind", ["17", "21"])
def test_anonymous_detections_give_the_identified_command_on_the_complete_graph(law_kind):
    n = 5
    graph = complete(n)
    law = (
        BearingOnlyLaw(0.2, 0.08)
        if law_kind == "17"
        else BearingAvoidanceLaw(0.2, 0.08, 0.1, balanced_d0(graph, 1.0))
    )
    x = random_initial_states(np.random.default_rng(5), 64, n, arena=3.0, min_separation=0.4)
    cam = CameraModel(fov_deg=180.0, lens="omni", yaw_deg=90.0, noise_deg=1.0)
    commands = []
    for identity in ("anonymous", "identified"):
        sensor = CameraSensor(cam, identity=identity)
        sensor.reset(x, graph, np.random.default_rng(9), with_range=law.needs_range)
        meas = sensor.measure(0.0, x, None)
        commands.append(law(meas))
        assert meas.n_visible.sum() > 0
    np.testing.assert_allclose(commands[0], commands[1], rtol=0, atol=1e-12)


def test_anonymous_detections_refuse_a_ring():
    sensor = CameraSensor(CameraModel(), identity="anonymous")
    x = random_initial_states(np.random.default_rng(0), 1, 5, arena=3.0)
    with pytest.raises(ConfigError, match="sensing.identity.*complete"):
        sensor.reset(x, ring(5), np.random.default_rng(0), with_range=False)


def test_marker_ids_misidentified_at_their_rate():
    n = 5
    cam = CameraModel(fov_deg=360.0, lens="omni", occlusion=False, **IDEAL)
    sensor = CameraSensor(cam, identity="marker", misid_rate=0.2)
    x = random_initial_states(np.random.default_rng(6), 4000, n, arena=3.0, min_separation=0.4)
    graph = complete(n)
    sensor.reset(x, graph, np.random.default_rng(1), with_range=False)
    truth = CameraSensor(cam, identity="identified")
    truth.reset(x, graph, np.random.default_rng(1), with_range=False)
    meas, ref = sensor.measure(0.0, x, None), truth.measure(0.0, x, None)
    read = sensor._read_markers(np.broadcast_to(np.arange(n), (4000, n, n)))
    off = ~np.eye(n, dtype=bool)
    wrong = read[:, off] != np.arange(n)[None, None].repeat(n, 1)[:, off]
    assert wrong.mean() == pytest.approx(0.2, abs=0.01)
    assert np.all(read[:, np.arange(n), np.arange(n)] >= 0)
    assert np.all(read[:, off] != np.nonzero(off)[0][None])  # never the observer's own code
    # a slot keeps the right bearing where its marker was read right and nobody else claimed it
    agree = meas.valid & ref.valid & np.isclose(meas.bearing, ref.bearing)
    assert 0.6 < agree.mean() / ref.valid.mean() < 0.9


def crossing_states(t: np.ndarray) -> np.ndarray:
    """Observer 0 drives along +x at 0.2 m/s; ring neighbours 1 and 4 cross its view."""
    x = np.zeros((len(t), 5, 3))
    x[:, 0, 0] = 0.2 * t
    x[:, 1, 0], x[:, 1, 1], x[:, 1, 2] = 2.0 + 0.2 * t, -1.2 + 0.2 * t, math.pi / 2
    x[:, 4, 0], x[:, 4, 1], x[:, 4, 2] = 3.5 + 0.2 * t, 1.2 - 0.2 * t, -math.pi / 2
    x[:, 2, :2] = (-5.0, 4.0)
    x[:, 3, :2] = (-5.0, -4.0)
    return x


@pytest.mark.parametrize(
    "association, noisy", [("kalman", True), ("greedy", True), ("kalman", False)]
)
def test_association_keeps_identities_through_a_scripted_crossing(association, noisy):
    t = np.arange(0.0, 12.0, 0.1)
    states = crossing_states(t)
    cam = CameraModel(fov_deg=120.0, noise_deg=0.5, width_noise_px=0.3)
    if not noisy:  # a noise-free camera: no centroid, width or quantisation error
        cam = CameraModel(fov_deg=120.0, centroid_noise_px=0.0, quantum_px=0.0, width_noise_px=0.0)
    sensor = CameraSensor(cam, identity="associate", association=association, speed_mps=0.2)
    sensor.reset(states[:1], ring(5), np.random.default_rng(3), with_range=False)
    table = ring(5).neighbor_table()[0]  # [1, 4]
    errors, seen, swapped = [], 0, 0
    u = np.zeros((1, 5, 2))
    u[..., 0] = 0.2
    for k, tk in enumerate(t):
        x = states[k : k + 1]
        meas = sensor.measure(float(tk), x, None if k == 0 else u)
        view = camera_view(x, CameraModel(fov_deg=120.0, occlusion=False))
        for slot, j in enumerate(table):
            if meas.valid[0, 0, slot]:
                seen += 1
                err = abs(meas.bearing[0, 0, slot] - view.bearing[0, 0, j])
                other = abs(meas.bearing[0, 0, slot] - view.bearing[0, 0, table[1 - slot]])
                errors.append(err)
                swapped += int(err > 0.1 and other < err)
    # the two bearings cross (one hides the other) and separate again
    b1 = camera_view(states, cam).bearing[:, 0, 1] - camera_view(states, cam).bearing[:, 0, 4]
    assert b1[0] < 0 < b1[-1]
    assert seen > 150 and swapped == 0
    assert max(errors) < math.radians(5.0)


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="sensing.fov_deg"):
        CameraModel(fov_deg=200.0)
    with pytest.raises(ConfigError, match="sensing.lens"):
        CameraModel(lens="fisheye")
    with pytest.raises(ConfigError, match="sensing.resolution_px"):
        CameraModel(resolution_px=10.5)
    with pytest.raises(ConfigError, match="sensing.identity"):
        CameraSensor(identity="psychic")
    with pytest.raises(ConfigError, match="sensing.misid_rate"):
        CameraSensor(identity="anonymous", misid_rate=0.1)
