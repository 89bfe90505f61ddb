import numpy as np
import pytest

from circform import graphs
from circform.config import RunConfig, run_config
from circform.errors import ConfigError, StateError
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw
from circform.sim import random_initial_states, simulate
from circform.trajectory import Trajectory

from .conftest import PAPER

LAWS = [BearingOnlyLaw(0.3, 0.1), BearingAvoidanceLaw(0.3, 0.1, 0.05, 1.0)]


@pytest.mark.parametrize("law", LAWS, ids=["17", "21"])
@pytest.mark.parametrize("integrator", ["rk4", "sampled"])
@pytest.mark.parametrize("graph", [graphs.complete(5), graphs.ring(5), graphs.directed_ring(5)])
def test_batched_equals_one_at_a_time(law, integrator, graph):
    x0 = random_initial_states(np.random.default_rng(4), 3, 5, arena=3.0)
    kw = dict(graph=graph, law=law, v=0.3, dt=0.1, t_final=20.0, integrator=integrator)
    batched = simulate(x0, **kw)
    for b in range(3):
        single = simulate(x0[b : b + 1], **kw)
        np.testing.assert_allclose(batched.x[b], single.x[0], rtol=0, atol=1e-13)
        np.testing.assert_allclose(batched.omega[b], single.omega[0], rtol=0, atol=1e-13)


def test_same_seed_same_run_and_save_load(tmp_path):
    cfg = RunConfig.from_toml(PAPER / "fig8.toml").with_overrides({"sim.t_final": 20.0})
    a, b = run_config(cfg), run_config(cfg)
    assert a.equals(b)
    other = run_config(cfg.with_overrides({"init.seed": 1}))
    assert not np.array_equal(a.x, other.x)
    path = a.save(tmp_path / "t.npz")
    loaded = Trajectory.load(path)
    assert loaded.equals(a)
    assert loaded.config["law"]["kind"] == "bearing_avoidance"
    assert loaded.summary() == {**a.summary(), "wall_time_s": loaded.summary()["wall_time_s"]}


def test_record_every_keeps_last_sample_and_commands():
    x0 = random_initial_states(np.random.default_rng(1), 1, 4, arena=2.0)
    kw = dict(graph=graphs.complete(4), law=LAWS[0], v=0.3, dt=0.1, t_final=1.05)
    full = simulate(x0, **kw)
    thin = simulate(x0, record_every=4, **kw)
    assert full.t[-1] == pytest.approx(1.1)  # rounded up to whole steps
    np.testing.assert_allclose(thin.t, [0.0, 0.4, 0.8, 1.1])
    np.testing.assert_array_equal(thin.x, full.x[:, [0, 4, 8, 11]])
    np.testing.assert_array_equal(thin.omega, full.omega[:, [0, 4, 8, 11]])
    assert np.all(full.n_visible == 3)


def test_omega_limit_is_respected():
    x0 = random_initial_states(np.random.default_rng(2), 4, 6, arena=1.0)
    traj = simulate(
        x0,
        graph=graphs.complete(6),
        law=BearingAvoidanceLaw(0.2, 0.5, 1.0, 1.0),
        v=0.2,
        dt=0.1,
        t_final=10.0,
        integrator="sampled",
        omega_max=1.5,
    )
    assert np.abs(traj.omega).max() <= 1.5
    assert np.abs(traj.omega).max() == pytest.approx(1.5)  # the limit was active


def _sim(x0, **over):
    kw = dict(graph=graphs.complete(3), law=LAWS[0], v=0.2, dt=0.1, t_final=1.0)
    kw.update(over)
    return simulate(x0, **kw)


GOOD = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]


@pytest.mark.parametrize(
    "x0, over, error, match",
    [
        ([[0.0, 0.0, 0.0]], {"graph": graphs.complete(2)}, StateError, "at least 2"),
        ([[0, 0, 0], [1, np.nan, 0], [0, 1, 0]], {}, StateError, r"x0\[0, 1, 1\]"),
        ([[0, 0, 0], [1, 0, np.inf], [0, 1, 0]], {}, StateError, "finite"),
        ([[0, 0, 0], [1, 1, 0], [1, 1, 2]], {}, StateError, "same point"),
        (GOOD, {"graph": graphs.complete(4)}, StateError, "graph has 4"),
        (GOOD, {"dt": 0.0}, ConfigError, "dt"),
        (GOOD, {"dt": -0.1}, ConfigError, "dt"),
        (GOOD, {"t_final": float("nan")}, ConfigError, "t_final"),
        (GOOD, {"v": -1.0}, ConfigError, "v"),
        (GOOD, {"omega_max": 0.0}, ConfigError, "omega_max"),
        (GOOD, {"integrator": "euler"}, ConfigError, "allowed: rk4, sampled"),
        (GOOD, {"integrator": "sampled", "control_dt": 0.15}, ConfigError, "multiple"),
        (GOOD, {"record_every": 0}, ConfigError, "record_every"),
        (GOOD, {"backend": "cuda"}, ConfigError, "backend"),
        ([[0.0, 0.0], [1.0, 1.0]], {}, StateError, "shape"),
    ],
)
def test_bad_input_raises_clear_errors(x0, over, error, match):
    with pytest.raises(error, match=match):
        _sim(x0, **over)


def test_random_initial_states_respect_separation_and_seed():
    a = random_initial_states(np.random.default_rng(5), 10, 5, arena=3.0, min_separation=0.4)
    b = random_initial_states(np.random.default_rng(5), 10, 5, arena=3.0, min_separation=0.4)
    np.testing.assert_array_equal(a, b)
    d = np.linalg.norm(a[:, :, None, :2] - a[:, None, :, :2], axis=-1)
    d[:, np.arange(5), np.arange(5)] = np.inf
    assert d.min() >= 0.4 and np.abs(a[..., :2]).max() <= 1.5
    with pytest.raises(ConfigError, match="min_separation"):
        random_initial_states(np.random.default_rng(0), 1, 50, arena=1.0, min_separation=0.5)
