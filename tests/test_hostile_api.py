"""Hostile Python API calls, by class: a law called directly, metrics, trajectories, rebuild,
simulate. Each refusal is a circform error (a ``ValueError``/``TypeError`` subclass) naming the
argument and the value; never a NaN, a raw NumPy error or an ``AttributeError``."""

from __future__ import annotations

import math

import numpy as np
import pytest

import circform
from circform import graphs
from circform.analysis import metrics
from circform.errors import CircformError, ConfigError, ConfigTypeError, StateError
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw
from circform.laws.base import BaseLaw
from circform.laws.bearing_pursuit import BearingPursuitLaw
from circform.laws.pursuit_avoidance import PursuitAvoidanceLaw
from circform.rebuild import rebuild_models
from circform.sensing import IdealSensor, Measurements

LAWS = {
    "law17": BearingOnlyLaw(omega0=0.2, kappa=0.1),
    "law21": BearingAvoidanceLaw(omega0=0.2, kappa=0.1, kappa_s=0.1, d0=1.0),
    "pursuit": BearingPursuitLaw(omega0=0.2, kappa=0.5, n=4),
    "pursuit_avoidance": PursuitAvoidanceLaw(omega0=0.2, kappa=0.5, n=4, safety_m=1.2),
}
BEARING = np.array([0.3, 1.2, -2.0])
VALID = np.array([True, True, True])
RANGE = np.array([1.0, 1.5, 2.0])


@pytest.mark.parametrize("name", LAWS)
@pytest.mark.parametrize(
    ("bearing", "valid", "rng", "field", "shown"),
    [
        ([0.3, np.nan, 1.0], VALID, RANGE, "bearing", "nan"),
        ([0.3, np.inf, 1.0], VALID, RANGE, "bearing", "inf"),
        ([-np.inf, 0.0, 1.0], VALID, RANGE, "bearing", "-inf"),
        (["a", "b", "c"], VALID, RANGE, "bearing", "'a'"),
        (None, VALID, RANGE, "bearing", "None"),
        (np.array([1j, 0, 0]), VALID, RANGE, "bearing", "complex128"),
        (np.array([0.1, "x", None], dtype=object), VALID, RANGE, "bearing", "object"),
        (0.5, True, 1.0, "bearing", "0.5"),
        (BEARING, [True, False], RANGE, "valid", "(2,)"),
        (BEARING, [0.5, 0.5, 0.5], RANGE, "valid", "float64"),
        (BEARING, None, RANGE, "valid", "None"),
    ],
)
def test_a_direct_law_call_refuses_bad_measurements(name, bearing, valid, rng, field, shown):
    law = LAWS[name]
    with pytest.raises(CircformError) as info:
        law.omega(bearing if bearing is None else np.asarray(bearing), valid, rng)
    message = str(info.value)
    assert message.startswith(f"{field}:") and shown in message, message


@pytest.mark.parametrize("name", LAWS)
def test_a_direct_law_call_ignores_what_invalid_slots_hold(name):
    """NaN in a slot marked invalid is no measurement: the rate equals the one without it."""
    law = LAWS[name]
    bearing = np.array([0.3, np.nan, 1.0])
    valid = np.array([True, False, True])
    rng = np.array([1.0, np.nan, 2.0])
    w = law.omega(bearing, valid, rng)
    clean = law.omega(np.array([0.3, 0.0, 1.0]), valid, np.array([1.0, 1.0, 2.0]))
    assert np.isfinite(w) and w == clean


@pytest.mark.parametrize(
    ("rng", "shown"),
    [([1.0, np.nan, 2.0], "nan"), ([1.0, 0.0, 2.0], "0.0"), ([1.0, -1.0, 2.0], "-1.0")],
)
def test_law21_refuses_bad_ranges_in_valid_slots(rng, shown):
    with pytest.raises(StateError, match=rf"^range: got {shown}"):
        LAWS["law21"].omega(BEARING, VALID, np.asarray(rng))


@pytest.mark.parametrize("name", LAWS)
def test_a_direct_call_equals_the_simulator_core(name):
    """The checked call, the simulator's ``law(meas)`` and the unchecked core: the same bits."""
    rng = np.random.default_rng(5)
    b = rng.uniform(-np.pi, np.pi, (4, 6, 5))
    v = rng.random((4, 6, 5)) < 0.7
    r = rng.uniform(0.2, 3.0, (4, 6, 5))
    law = LAWS[name]
    assert isinstance(law, BaseLaw)
    core = law._omega(b, v, r)
    assert core.shape == (4, 6) and np.all(np.isfinite(core))
    assert np.array_equal(law.omega(b, v, r), core)
    meas = Measurements(b, v, r if law.needs_range else None, np.zeros((6, 5), dtype=np.int64))
    if law.needs_range:
        assert np.array_equal(law(meas), core)
    else:
        assert np.array_equal(law.omega(b, v), core) and np.array_equal(law(meas), core)


@pytest.mark.parametrize("name", [n for n in LAWS if LAWS[n].needs_range])
def test_a_law_that_needs_ranges_refuses_none_and_a_wrong_shape(name):
    with pytest.raises(ConfigError, match=r"^range: got None"):
        LAWS[name].omega(BEARING, VALID)
    with pytest.raises(ConfigError, match=r"^range: got 'shape \(2,\)'"):
        LAWS[name].omega(BEARING, VALID, np.array([1.0, 2.0]))


def test_pursuit_avoidance_takes_a_detection_without_a_usable_range_as_no_repulsion():
    """A camera detection whose monocular range is missing (inf, NaN, <= 0) still steers the
    pursuit but adds no repulsive turn: the rate equals the one with that robot far away."""
    law = LAWS["pursuit_avoidance"]
    near = law.omega(BEARING, VALID, np.array([1.0, 0.5, 2.0]))
    far = law.omega(BEARING, VALID, np.array([1.0, 1e9, 2.0]))
    assert near != far  # the robot at 0.5 m repels
    for missing in (np.inf, np.nan, 0.0, -1.0):
        w = law.omega(BEARING, VALID, np.array([1.0, missing, 2.0]))
        assert np.isfinite(w) and w == far


@pytest.mark.parametrize(
    ("build", "field", "shown"),
    [
        (lambda: BearingOnlyLaw(omega0=1e308, kappa=0.1), "law.omega0", "1e+308"),
        (lambda: BearingOnlyLaw(omega0=0.2, kappa=1e308), "law.kappa", "1e+308"),
        (lambda: BearingOnlyLaw(omega0=1e-320, kappa=0.1), "law.omega0", "1e-320"),
        (
            lambda: BearingAvoidanceLaw(omega0=0.2, kappa=0.1, kappa_s=0.1, d0=1e308),
            "law.d0",
            "1e+308",
        ),
        (lambda: circform.balanced_d0(graphs.ring(5), 1.0, 0), "law.polygon_d", "0"),
        (lambda: circform.balanced_d0(graphs.ring(5), 1.0, 5), "law.polygon_d", "5"),
        (lambda: circform.balanced_d0(None, 1.0, 1), "graph", "NoneType"),
        (lambda: graphs.from_adjacency([["a"]]), "graph.adjacency", "'a'"),
        (lambda: graphs.from_edges(3, []), "graph.edges", "[]"),
    ],
)
def test_constructors_refuse_by_name(build, field, shown):
    with pytest.raises(ConfigError) as info:
        build()
    assert info.value.field == field and shown in str(info.value)


def _x0():
    return circform.random_initial_states(
        np.random.default_rng(0), 1, 5, arena=3.0, min_separation=0.4
    )


SIM = dict(graph=graphs.ring(5), v=0.2, dt=0.1, t_final=0.5, integrator="sampled", backend="numpy")


def test_simulate_refuses_a_class_for_an_instance_and_huge_states():
    law = LAWS["law17"]
    with pytest.raises(ConfigTypeError, match=r"^sensor: .*call it: IdealSensor\(\)"):
        circform.simulate(_x0(), law=law, sensor=IdealSensor, **SIM)
    with pytest.raises(StateError, match=r"^x0\[0, 2, 0\]: got 1e\+300"):
        x0 = _x0()
        x0[0, 2, 0] = 1e300
        circform.simulate(x0, law=law, **SIM)


def test_simulate_rechecks_a_law_changed_after_construction():
    law = BearingOnlyLaw(omega0=0.2, kappa=0.1)
    object.__setattr__(law, "omega0", 1e308)
    with pytest.raises(ConfigError, match=r"^law.omega0: got 1e\+308"):
        circform.simulate(_x0(), law=law, **SIM)


GOOD = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 2.0]])


@pytest.mark.parametrize(
    ("call", "error", "pattern"),
    [
        (lambda: metrics.center_spread(GOOD, 0.2, 0.0), ConfigError, r"^omega0: got 0.0"),
        (lambda: metrics.circle_centers(GOOD, 0.2, math.inf), ConfigError, r"^omega0: got inf"),
        (
            lambda: metrics.potential_energy(np.zeros((3, 3)), graphs.complete(3), 1.0),
            StateError,
            r"^x: robots 0 and 1 are at the same point",
        ),
        (
            lambda: metrics.potential_energy(GOOD, graphs.complete(4), 1.0),
            StateError,
            r"^x: got 3 robots; the graph has 4",
        ),
        (lambda: metrics.min_pairwise_distance(GOOD[:1]), StateError, r"^x: got shape \(1, 3\)"),
        (lambda: metrics.min_pairwise_distance(np.zeros(3)), StateError, r"^x: got shape \(3,\)"),
        (
            lambda: metrics.ring_polygon(np.array([0.0, 2.0, 4.0]), tol=math.nan),
            ConfigError,
            r"^tol: got nan",
        ),
        (lambda: metrics.order_parameter(np.array([])), StateError, r"^theta: got shape \(0,\)"),
    ],
)
def test_metrics_refuse_by_name(call, error, pattern):
    with pytest.raises(error, match=pattern):
        call()


@pytest.fixture(scope="module")
def traj():
    return circform.simulate(_x0(), law=LAWS["law17"], **SIM)


@pytest.mark.parametrize(
    ("call", "pattern"),
    [
        (lambda t: t.trial(5), r"^trial: got 5; must be in 0..0"),
        (lambda t: t.trial(-1), r"^trial: got -1; must be an integer >= 0"),
        (lambda t: t.trial(1.0), r"^trial: got 1.0; expected an integer"),
        (lambda t: t.visibility(9), r"^trial: got 9"),
        (lambda t: t.to_pandas(trial=9), r"^trial: got 9"),
        (lambda t: t.plot_paths(trial=9), r"^trial: got 9"),
        (lambda t: t.summary(dwell_s=-1.0), r"^convergence.dwell_s: got -1.0"),
        (lambda t: t.summary(frob=1.0), r"^frob: got 1.0; allowed: order_parameter_tol"),
    ],
)
def test_trajectory_views_refuse_by_name(traj, call, pattern):
    with pytest.raises(ConfigError, match=pattern):
        call(traj)


def test_summary_options_replace_the_runs_criteria(traj):
    loose = traj.summary(order_parameter_tol=0.99, center_spread_tol_m=100.0, dwell_s=0.0)
    strict = traj.summary()
    assert loose["converged"] is True and strict["converged"] is False


def test_save_refuses_a_folder_a_path_under_a_file_and_a_device(traj, tmp_path):
    (tmp_path / "afile").write_text("x")
    with pytest.raises(ConfigError, match="is a folder"):
        traj.save(tmp_path)
    with pytest.raises(ConfigError, match="afile is a file, not a folder"):
        traj.save(tmp_path / "afile" / "t.npz")
    fifo = tmp_path / "fifo.npz"
    import os

    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="is not a regular file"):
        traj.save(fifo)
    assert fifo.is_fifo()  # never replaced by a regular file


@pytest.mark.parametrize(
    ("description", "pattern"),
    [
        ({}, r"^description: got 'no graph, law, sensor, actuation'"),
        ([1, 2], r"^description: got 'list'"),
    ],
)
def test_rebuild_refuses_what_is_no_run_config(description, pattern):
    with pytest.raises(ConfigError, match=pattern):
        rebuild_models(description)
