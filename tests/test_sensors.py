"""Sensing models: zero noise == ideal, seeded streams, noise statistics, delay, config keys."""

from __future__ import annotations

import math

import numpy as np
import pytest

from circform.config import RunConfig
from circform.errors import ConfigError
from circform.graphs import complete, ring
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw, balanced_d0
from circform.sensing import (
    SENSORS,
    BearingSensor,
    DelayedSensor,
    IdealSensor,
    TrackingSensor,
    relative_geometry,
)
from circform.sim import random_initial_states, simulate

N = 5
GRAPH = complete(N)
AVOID = BearingAvoidanceLaw(0.2, 0.08, 0.1, balanced_d0(GRAPH, 1.0))
X0 = random_initial_states(np.random.default_rng(4), 3, N, arena=3.0, min_separation=0.4)


def run(sensor, *, law=AVOID, seed=0, t_final=30.0, graph=GRAPH, x0=X0, control_dt=0.1):
    return simulate(
        x0,
        graph=graph,
        law=law,
        v=0.2,
        dt=0.1,
        t_final=t_final,
        integrator="sampled",
        control_dt=control_dt,
        sensor=sensor,
        rng=np.random.default_rng(seed),
        backend="numpy",  # bit-for-bit comparisons between sensors: all on the reference path
    )


ZERO_NOISE_MODELS = {
    "bearing defaults": lambda: BearingSensor(),
    "bearing explicit zeros": lambda: BearingSensor(noise_deg=0.0, dropout=0.0, fov_deg=360.0),
    "tracking + ekf": lambda: TrackingSensor(
        position_std_m=0.0, heading_std_deg=0.0, odometry_std_mps=0.0
    ),
    "tracking raw": lambda: TrackingSensor(
        position_std_m=0.0, heading_std_deg=0.0, odometry_std_mps=0.0, use_ekf=False
    ),
    "delay 0": lambda: DelayedSensor(BearingSensor(), 0.0),
}


@pytest.mark.parametrize("name", list(ZERO_NOISE_MODELS))
@pytest.mark.parametrize("law", [AVOID, BearingOnlyLaw(0.2, 0.08)], ids=["law21", "law17"])
@pytest.mark.parametrize("control_dt", [0.1, 0.3])
def test_zero_noise_gives_the_ideal_trajectory(name, law, control_dt):
    ideal = run(IdealSensor(), law=law, control_dt=control_dt)
    other = run(ZERO_NOISE_MODELS[name](), law=law, control_dt=control_dt)
    np.testing.assert_array_equal(other.x, ideal.x)
    np.testing.assert_array_equal(other.omega, ideal.omega)
    np.testing.assert_array_equal(other.n_visible, ideal.n_visible)


NOISY_MODELS = {
    "bearing": lambda: BearingSensor(noise_deg=5.0, dropout=0.2, range_noise_m=0.02),
    "bearing fov": lambda: BearingSensor(noise_deg=2.0, fov_deg=200.0, max_range_m=2.5),
    "tracking": lambda: TrackingSensor(),
    "tracking delayed": lambda: DelayedSensor(TrackingSensor(use_ekf=False), 0.3),
}


@pytest.mark.parametrize("name", list(NOISY_MODELS))
def test_same_seed_same_noisy_run_other_seed_other_run(name):
    a = run(NOISY_MODELS[name](), seed=7, t_final=10.0)
    b = run(NOISY_MODELS[name](), seed=7, t_final=10.0)
    c = run(NOISY_MODELS[name](), seed=8, t_final=10.0)
    np.testing.assert_array_equal(a.x, b.x)
    assert np.abs(a.x - c.x).max() > 1e-6


def test_reset_restarts_the_streams():
    sensor = BearingSensor(noise_deg=3.0, dropout=0.1)
    a = run(sensor, seed=2, t_final=5.0)
    b = run(sensor, seed=2, t_final=5.0)
    np.testing.assert_array_equal(a.x, b.x)


def test_streams_per_purpose_dropout_leaves_the_noise_unchanged():
    x = X0[:1]
    plain, dropped = BearingSensor(noise_deg=4.0), BearingSensor(noise_deg=4.0, dropout=0.5)
    plain.reset(x, GRAPH, np.random.default_rng(9), with_range=False)
    dropped.reset(x, GRAPH, np.random.default_rng(9), with_range=False)
    a, b = plain.measure(0.0, x), dropped.measure(0.0, x)
    assert 0 < b.valid.sum() < a.valid.sum()
    np.testing.assert_array_equal(a.bearing[b.valid], b.bearing[b.valid])


def test_bearing_noise_has_the_stated_spread():
    x = np.repeat(X0[:1], 400, axis=0)
    sensor = BearingSensor(noise_deg=3.0, range_noise_m=0.05)
    sensor.reset(x, GRAPH, np.random.default_rng(1), with_range=True)
    meas = sensor.measure(0.0, x)
    true_bearing, true_dist, _, _ = relative_geometry(x, GRAPH.neighbor_table())
    err = np.angle(np.exp(1j * (meas.bearing - true_bearing)))
    # 8000 samples: the sample sd is within ~1.6% (1 sigma) of the truth
    assert abs(np.degrees(err.std()) / 3.0 - 1.0) < 0.06
    assert abs(np.degrees(err.mean())) < 0.15
    assert abs((meas.range - true_dist).std() / 0.05 - 1.0) < 0.06


def test_delay_hands_out_the_measurement_of_delay_seconds_ago():
    rng = np.random.default_rng(0)
    states = [X0[:1] + 0.05 * k for k in range(12)]
    inner, delayed = IdealSensor(), DelayedSensor(IdealSensor(), 0.25)
    inner.reset(states[0], GRAPH, rng, with_range=True)
    delayed.reset(states[0], GRAPH, rng, with_range=True)
    for k, x in enumerate(states):
        got = delayed.measure(0.1 * k, x, None)
        if k < 3:  # 0.25 s rounds up to 3 control periods; nothing has arrived yet
            assert not got.valid.any() and np.all(np.isinf(got.range))
        else:
            want = inner.measure(0.1 * (k - 3), states[k - 3], None)
            np.testing.assert_array_equal(got.bearing, want.bearing)
            np.testing.assert_array_equal(got.range, want.range)


def test_delay_slows_but_does_not_break_fig8():
    ideal = run(IdealSensor(), t_final=30.0)
    late = run(DelayedSensor(IdealSensor(), 0.5), t_final=30.0)
    assert late.n_visible[:, :5].sum() == 0  # the first 0.5 s: no measurement yet
    assert np.abs(late.x - ideal.x).max() > 1e-3
    assert late.n_visible[:, 10:].min() == N - 1


def test_n_visible_records_the_field_of_view():
    traj = run(BearingSensor(fov_deg=120.0), t_final=5.0)
    table = GRAPH.neighbor_table()
    for s in range(0, len(traj.t), 7):
        bearing, dist, valid, _ = relative_geometry(traj.x[:, s], table)
        expected = (valid & (np.abs(bearing) <= math.radians(60.0) + 1e-9)).sum(axis=-1)
        np.testing.assert_array_equal(traj.n_visible[:, s], expected)
    assert traj.n_visible.min() < N - 1


def test_noisy_sensors_are_refused_by_rk4_stateless_fov_is_allowed():
    kw = dict(graph=GRAPH, law=AVOID, v=0.2, dt=0.1, t_final=1.0, integrator="rk4")
    for sensor in (BearingSensor(noise_deg=1.0), TrackingSensor(), DelayedSensor(IdealSensor(), 1)):
        with pytest.raises(ConfigError, match="sampled"):
            simulate(X0, sensor=sensor, **kw)
    traj = simulate(X0, sensor=BearingSensor(fov_deg=180.0), **kw)
    assert traj.status == "ok"


def test_directed_visibility_on_a_ring_graph_uses_graph_slots_only():
    graph = ring(N)
    traj = run(BearingSensor(fov_deg=360.0, max_range_m=100.0), graph=graph, t_final=3.0)
    assert traj.n_visible.max() == 2


BASE = {
    "robots": {"n": 5, "v": 0.2},
    "law": {"kind": "bearing_only", "omega0": 0.2, "kappa": 0.08},
    "sim": {"integrator": "sampled", "t_final": 10.0},
}


@pytest.mark.parametrize(
    ("sensing", "kind"),
    [
        ({"kind": "ideal", "delay_s": 0.2}, DelayedSensor),
        ({"kind": "ideal"}, IdealSensor),
        ({"kind": "bearing", "noise_deg": 2.0, "fov_deg": 180.0, "dropout": 0.1}, BearingSensor),
        ({"kind": "tracking", "ekf": False, "tracking_rate_hz": 5.0}, TrackingSensor),
        ({"kind": "tracking", "delay_s": 0.1}, DelayedSensor),
    ],
)
def test_config_builds_each_kind(sensing, kind):
    cfg = RunConfig.from_dict({**BASE, "sensing": sensing})
    sensor = cfg.make_sensor()
    assert isinstance(sensor, kind)
    described = sensor.describe()
    assert described["kind"] == sensing["kind"]
    for key, value in sensing.items():
        if key != "kind":
            assert described["ekf" if key == "ekf" else key] == value


@pytest.mark.parametrize(
    ("sensing", "field"),
    [
        ({"kind": "bearing", "noise": 1.0}, "sensing.noise"),
        ({"kind": "ideal", "noise_deg": 1.0}, "sensing.noise_deg"),
        ({"kind": "tracking", "fov_deg": 90.0}, "sensing.fov_deg"),
        ({"kind": "tracking", "ekf": "yes"}, "sensing.ekf"),
        ({"kind": "bearing", "delay_s": -0.1}, "sensing.delay_s"),
        ({"kind": "tracking", "tracking_rate_hz": 0}, "sensing.tracking_rate_hz"),
        ({"kind": "sonar"}, "sensing.kind"),
    ],
)
def test_config_errors_name_the_key(sensing, field):
    with pytest.raises(ConfigError, match=field):
        RunConfig.from_dict({**BASE, "sensing": sensing}).make_sensor()


def test_every_registered_sensor_rejects_unknown_keys():
    cfg = RunConfig.from_dict(BASE)
    assert SENSORS.names() == ("ideal", "bearing", "tracking", "camera")
    for kind in SENSORS.names():
        with pytest.raises(ConfigError, match="sensing.bogus"):
            SENSORS.build({"kind": kind, "bogus": 1}, cfg)
