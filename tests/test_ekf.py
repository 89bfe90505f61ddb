"""The per-robot EKF of Section V: consistency (NEES within chi-square bounds), accuracy well
below the raw tracking noise, linearisation against Monte Carlo, tracker timing."""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import chi2

from circform.angles import wrap
from circform.dynamics import arc_step
from circform.graphs import complete
from circform.sensing import TrackingSensor, ekf

B, N, DT = 4, 5, 0.1


def drive(sensor: TrackingSensor, steps: int, seed: int = 5):
    """Drive B x N robots on wavy circles, calling the sensor every step like the simulator.

    Returns per-step estimation errors, NEES values and raw tracking errors, ``(T, B, N, ...)``.
    """
    rng = np.random.default_rng(1)
    x = np.zeros((B, N, 3))
    x[..., 0] = np.arange(N)
    x[..., 2] = rng.uniform(-3, 3, (B, N))
    sensor.reset(x, complete(N), np.random.default_rng(seed), with_range=False)
    u = None
    errors, nees, raw = [], [], []
    for k in range(steps):
        sensor.measure(k * DT, x, u)
        e = sensor.mean - x
        e[..., 2] = wrap(e[..., 2])
        r = sensor.tracked - x
        r[..., 2] = wrap(r[..., 2])
        errors.append(e)
        raw.append(r)
        nees.append(ekf.nees(e, sensor.cov))
        omega = 0.2 + 0.4 * np.sin(0.01 * k + np.arange(N)) * np.ones((B, N))
        v = np.full((B, N), 0.2)
        x = arc_step(x, omega, v, DT)
        u = np.stack([v, omega], axis=-1)
    return np.array(errors), np.array(nees), np.array(raw)


def test_nees_within_chi_square_bounds_on_a_long_run():
    steps = 3000
    _, nees, _ = drive(TrackingSensor(), steps)
    nees = nees[20:]  # past the start-up
    m = B * N  # independent robots per step: their NEES sum is chi-square with 3 m dof
    lo, hi = chi2.ppf([0.025, 0.975], 3 * m) / m
    inside = ((nees.mean(axis=(1, 2)) >= lo) & (nees.mean(axis=(1, 2)) <= hi)).mean()
    assert inside >= 0.9, inside  # 95% expected for a consistent filter
    # the time average over the whole run: 3 (the state dimension) within a few percent
    assert abs(nees.mean() - 3.0) < 0.3, nees.mean()


def test_estimate_is_well_below_the_raw_tracking_noise():
    errors, _, raw = drive(TrackingSensor(), 1500)
    errors, raw = errors[20:], raw[20:]
    pos_rms = np.sqrt((errors[..., :2] ** 2).mean())
    head_rms = np.sqrt((errors[..., 2] ** 2).mean())
    assert abs(np.sqrt((raw[..., :2] ** 2).mean()) - 0.02) < 0.001  # the tracker is as stated
    assert abs(np.degrees(np.sqrt((raw[..., 2] ** 2).mean())) - 5.0) < 0.25
    assert pos_rms < 0.4 * 0.02, pos_rms
    assert head_rms < 0.4 * math.radians(5.0), np.degrees(head_rms)


def test_without_the_ekf_the_robot_uses_its_raw_tracked_pose():
    sensor = TrackingSensor(use_ekf=False)
    x = np.zeros((1, 2, 3))
    x[0, 1, 0] = 1.0
    sensor.reset(x, complete(2), np.random.default_rng(3), with_range=True)
    meas = sensor.measure(0.0, x, None)
    z = sensor.tracked[0]
    expected = wrap(math.atan2(z[1, 1] - z[0, 1], z[1, 0] - z[0, 0]) - z[0, 2])
    assert abs(meas.bearing[0, 0, 0] - expected) < 1e-15
    assert abs(meas.range[0, 0, 0] - math.hypot(*(z[1, :2] - z[0, :2]))) < 1e-15


def test_bearings_use_own_estimate_and_neighbours_tracked_positions():
    sensor = TrackingSensor()
    drive(sensor, 30)
    x = sensor.tracked.copy()  # any state: the bearings must come from mean and tracked only
    meas = sensor.measure(30 * DT, x, np.zeros((B, N, 2)))
    own, other = sensor.mean[0, 0], sensor.tracked[0, 1]
    expected = wrap(math.atan2(other[1] - own[1], other[0] - own[0]) - own[2])
    assert abs(meas.bearing[0, 0, 0] - expected) < 1e-12


def test_prediction_covariance_matches_monte_carlo():
    """The linearised F P F^T + G Q G^T against 200k sampled poses and odometry errors."""
    rng = np.random.default_rng(2)
    mean = np.array([0.3, -0.2, 0.7])
    cov = np.diag([0.02, 0.01, 0.05]) ** 2
    u = np.array([0.2, 0.6])
    q = ekf.odometry_covariance(0.01, 0.21)
    dt = 0.5
    pred_mean, pred_cov = ekf.predict(mean, cov, u, dt, q)
    m = 200_000
    xs = rng.multivariate_normal(mean, cov, size=m)
    us = rng.multivariate_normal(u, q, size=m)
    out = arc_step(xs, us[:, 1], us[:, 0], dt)
    d = out - pred_mean
    d[:, 2] = wrap(d[:, 2])
    sample = d.T @ d / m
    np.testing.assert_allclose(np.diag(sample), np.diag(pred_cov), rtol=0.03)
    scale = np.sqrt(np.outer(np.diag(sample), np.diag(sample)))
    np.testing.assert_allclose(sample / scale, pred_cov / scale, atol=0.02)  # correlations


def test_update_weights_prediction_and_measurement_by_their_covariances():
    mean = np.zeros(3)
    cov = np.diag([1e-4, 4e-4, 1e-3])
    r = np.diag([1e-4, 1e-4, 1e-3])
    z = np.array([0.02, 0.02, 0.1])
    new, new_cov = ekf.update(mean, cov, z, r)
    # scalar Kalman gains P/(P+R) per axis (everything diagonal)
    np.testing.assert_allclose(new, [0.01, 0.016, 0.05], rtol=1e-12)
    np.testing.assert_allclose(np.diag(new_cov), [5e-5, 8e-5, 5e-4], rtol=1e-12)
    # the heading innovation is wrapped: a measurement at pi - 0.01 of an estimate at -pi + 0.01
    new, _ = ekf.update(np.array([0, 0, -math.pi + 0.01]), cov, np.array([0, 0, math.pi - 0.01]), r)
    assert abs(wrap(new[2] - (-math.pi))) < 0.011


def test_tracker_frames_at_the_tracking_rate_exact_prediction_between():
    """At 2.5 Hz tracking and 10 Hz calls: a frame every 4th call; with exact odometry and
    tracking the own estimate follows the truth to round-off in between."""
    sensor = TrackingSensor(
        position_std_m=0.0, heading_std_deg=0.0, odometry_std_mps=0.0, tracking_rate_hz=2.5
    )
    x = np.array([[[0.0, 0.0, 0.0], [1.0, 0.5, 1.0]]])
    sensor.reset(x, complete(2), np.random.default_rng(0), with_range=False)
    u, frames = None, []
    for k in range(12):
        sensor.measure(k * DT, x, u)
        np.testing.assert_allclose(sensor.mean, x, atol=1e-12)
        frames.append(sensor.tracked.copy())
        omega = np.array([[0.3, -0.2]])
        v = np.full((1, 2), 0.2)
        x = arc_step(x, omega, v, DT)
        u = np.stack([v, omega], axis=-1)
    changed = [k for k in range(1, 12) if not np.array_equal(frames[k], frames[k - 1])]
    assert changed == [4, 8]


def test_batched_filter_equals_the_filter_run_robot_by_robot():
    rng = np.random.default_rng(8)
    mean = rng.normal(size=(3, 4, 3))
    a = rng.normal(size=(3, 4, 3, 3)) * 0.05
    cov = a @ np.swapaxes(a, -1, -2) + 1e-4 * np.eye(3)
    u = np.stack([rng.uniform(0, 0.3, (3, 4)), rng.uniform(-1, 1, (3, 4))], axis=-1)
    z = mean + rng.normal(size=mean.shape) * 0.02
    q = ekf.odometry_covariance(0.01, 0.21)
    r = ekf.tracker_covariance(0.02, math.radians(5))
    m_b, p_b = ekf.update(*ekf.predict(mean, cov, u, 0.1, q), z, r)
    for b in range(3):
        for i in range(4):
            m_1, p_1 = ekf.update(*ekf.predict(mean[b, i], cov[b, i], u[b, i], 0.1, q), z[b, i], r)
            np.testing.assert_allclose(m_b[b, i], m_1, rtol=0, atol=1e-14)
            np.testing.assert_allclose(p_b[b, i], p_1, rtol=0, atol=1e-16)
