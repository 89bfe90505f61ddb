"""Compiled path (circform.fast, backend "numba") == NumPy reference path (backend "numpy").

Agreement is checked per step (one step from many random states) and over short horizons
(tens of steps). Over long horizons the closed loop is chaotic on its way to balance, so round-off
differences (~1e-16 per operation: the two paths sum the bearing terms in different orders)
legitimately grow and the paths diverge; that is not tested and not a defect.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numba
import numpy as np
import pytest

from circform import graphs
from circform.angles import wrap
from circform.budget import estimate_config
from circform.config import RunConfig
from circform.errors import ConfigError
from circform.fast import backend as fast_backend
from circform.laws import LAWS as LAW_REGISTRY
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw
from circform.laws.base import balancing_term
from circform.laws.registry import fused_variant
from circform.sensing import IdealSensor
from circform.sim import make_problem, random_initial_states, run_numpy, simulate
from circform.sim import problem as problem_module

from .conftest import ROOT

TOL = 1e-12
N = 7
LAWS = {
    "17": BearingOnlyLaw(0.3, 0.1),
    "17cw": BearingOnlyLaw(-0.3, 0.1),
    "21": BearingAvoidanceLaw(0.3, 0.1, 0.05, 1.0),
}
GRAPHS = {
    "complete": graphs.complete(N),
    "ring": graphs.ring(N),
    "directed_ring": graphs.directed_ring(N),
    "edges": graphs.from_edges(N, [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [0, 3], [2, 6]]),
    "directed_edges": graphs.from_edges(
        N, [[0, 1], [1, 2], [2, 0], [3, 4], [4, 5], [5, 6], [6, 3], [0, 6]], directed=True
    ),
}


def assert_same_run(fast, ref, tol=TOL):
    """Same layout and meaning; numbers within ``tol`` (headings compared modulo 2 pi)."""
    assert fast.x.shape == ref.x.shape and fast.omega.shape == ref.omega.shape
    np.testing.assert_array_equal(fast.t, ref.t)
    np.testing.assert_allclose(fast.x[..., :2], ref.x[..., :2], rtol=0, atol=tol)
    np.testing.assert_allclose(wrap(fast.x[..., 2] - ref.x[..., 2]), 0.0, rtol=0, atol=tol)
    assert np.all((fast.x[..., 2] > -np.pi) & (fast.x[..., 2] <= np.pi))
    np.testing.assert_allclose(fast.omega, ref.omega, rtol=tol, atol=tol)
    np.testing.assert_array_equal(fast.n_visible, ref.n_visible)
    assert fast.n_visible.dtype == ref.n_visible.dtype
    np.testing.assert_array_equal(fast.coincident_events, ref.coincident_events)
    assert fast.config == ref.config and fast.status == ref.status


def both(x0, **kw):
    return simulate(x0, backend="numba", **kw), simulate(x0, backend="numpy", **kw)


@pytest.mark.parametrize("batch", [1, 3])
@pytest.mark.parametrize("integrator", ["rk4", "sampled"])
@pytest.mark.parametrize("graph", GRAPHS.values(), ids=GRAPHS.keys())
@pytest.mark.parametrize("law", LAWS.values(), ids=LAWS.keys())
def test_short_horizon_equals_reference(law, graph, integrator, batch):
    x0 = random_initial_states(np.random.default_rng(6), batch, N, arena=3.0, min_separation=0.3)
    kw = dict(graph=graph, law=law, v=0.3, dt=0.05, t_final=1.5, integrator=integrator)
    if integrator == "sampled":
        kw["control_dt"] = 0.1
    fast, ref = both(x0, **kw)
    assert_same_run(fast, ref)


@pytest.mark.parametrize("integrator", ["rk4", "sampled"])
@pytest.mark.parametrize("law", LAWS.values(), ids=LAWS.keys())
def test_omega_limit_and_record_every_equal_reference(law, integrator):
    x0 = random_initial_states(np.random.default_rng(8), 4, 6, arena=1.5, min_separation=0.2)
    kw = dict(graph=graphs.complete(6), law=law, v=0.3, dt=0.05, t_final=2.02)
    fast, ref = both(x0, integrator=integrator, omega_max=0.35, record_every=3, **kw)
    assert_same_run(fast, ref)
    assert np.abs(fast.omega).max() == pytest.approx(0.35)  # the limit was active


@pytest.mark.parametrize("kind", ["complete", "ring", "edges"])
@pytest.mark.parametrize("law", [LAWS["17"], LAWS["21"]], ids=["17", "21"])
def test_one_step_from_many_random_states(law, kind):
    """One step, many random states, a larger swarm (complete: several tiles)."""
    n = 600 if kind == "complete" else 50
    rng = np.random.default_rng(11)
    if kind == "complete":
        graph = graphs.complete(n)
    elif kind == "ring":
        graph = graphs.ring(n)
    else:
        pairs = rng.integers(0, n, size=(4 * n, 2))
        graph = graphs.from_edges(n, pairs[pairs[:, 0] != pairs[:, 1]])
    x0 = random_initial_states(rng, 2, n, arena=10.0)
    for integrator in ("rk4", "sampled"):
        kw = dict(graph=graph, law=law, v=1.0, dt=0.01, t_final=0.01, integrator=integrator)
        fast, ref = both(x0, **kw)
        assert_same_run(fast, ref, tol=TOL * 10 if kind == "complete" else TOL)


def head_on():
    """Two robots driving straight at each other; binary-exact numbers make them meet."""
    return np.array([[[-0.5, 0.0, 0.0], [0.5, 0.0, np.pi]]])


@pytest.mark.parametrize("integrator", ["rk4", "sampled"])
@pytest.mark.parametrize("kind", ["complete", "edges"])
def test_robots_that_meet_are_skipped_and_counted_in_both_paths(integrator, kind):
    n = 2
    graph = graphs.complete(n) if kind == "complete" else graphs.from_edges(n, [[0, 1]])
    law = BearingOnlyLaw(1.0, 1.0)  # cos(beta) = 1 on the line: omega = 0, straight lines
    kw = dict(graph=graph, law=law, v=0.25, dt=0.125, t_final=4.0, integrator=integrator)
    fast, ref = both(head_on(), **kw)
    assert_same_run(fast, ref)
    assert ref.coincident_events[0] > 0  # they met
    met = np.flatnonzero(ref.n_visible[0, :, 0] == 0)
    assert len(met) >= 1 and np.all(ref.omega[0, met] == 1.0)  # unseen: omega = omega0


def problem_of(x0, **kw):
    """A validated problem; its states may then be edited past simulate's own checks."""
    defaults = dict(
        integrator="rk4",
        control_dt=None,
        omega_max=np.inf,
        actuator=None,
        sensor=None,
        record_every=1,
        rng=None,
        progress=False,
        config=None,
    )
    return make_problem(x0, **{**defaults, **kw})


def test_coincidence_inside_a_large_tiled_swarm():
    """A coincident pair inside a 300-robot complete graph (tiles of 256: the pair spans two).

    simulate refuses coincident initial states, so the pair is put on one point in an already
    validated problem; both move identically, so they stay together for the one step.
    """
    n = 300
    x0 = random_initial_states(np.random.default_rng(2), 1, n, arena=50.0)
    problem = problem_of(
        x0,
        graph=graphs.complete(n),
        law=LAWS["17"],
        v=1.0,
        dt=0.01,
        t_final=0.01,
        integrator="sampled",
    )
    problem.x0[0, 290] = problem.x0[0, 10]
    fast, ref = fast_backend.run(problem), run_numpy(problem)
    assert_same_run(fast, ref, tol=1e-11)
    assert ref.coincident_events[0] == 4  # two evaluations, two slots (10 -> 290, 290 -> 10)
    assert np.all(ref.n_visible[0, :, [10, 290]] == n - 2)
    assert np.all(np.delete(ref.n_visible[0], [10, 290], axis=1) == n - 1)


@pytest.mark.parametrize("kind", ["complete", "ring"])
def test_same_run_whatever_the_thread_count(kind):
    """Bit for bit whatever the thread count, for the parallel driver of one large swarm and for
    the serial one. The two drivers run the same arithmetic in the same order, but are compiled
    separately (LLVM may inline and vectorise a shared kernel differently in each), so between
    them only round-off agreement is asserted; which one runs depends on N, never on threads."""
    n = 700 if kind == "complete" else 3000
    graph = graphs.complete(n) if kind == "complete" else graphs.ring(n)
    x0 = random_initial_states(np.random.default_rng(5), 1, n, arena=30.0)
    kw = dict(graph=graph, law=LAWS["21"], v=1.0, dt=0.01, t_final=0.05)
    problem = problem_of(x0, **kw)
    before = numba.get_num_threads()
    runs = {True: [], False: []}
    try:
        for threads in sorted({1, 2, numba.config.NUMBA_NUM_THREADS}):
            numba.set_num_threads(threads)
            for parallel in (True, False):
                runs[parallel].append(fast_backend.run(problem, parallel=parallel))
    finally:
        numba.set_num_threads(before)
    for driver in runs.values():
        for other in driver[1:]:
            assert other.equals(driver[0])  # bit for bit
    assert_same_run(runs[True][0], runs[False][0], tol=1e-13)
    assert_same_run(runs[True][0], run_numpy(problem), tol=1e-11)


def test_batched_trials_equal_single_trials_bit_for_bit():
    x0 = random_initial_states(np.random.default_rng(9), 20, 5, arena=3.0)
    kw = dict(graph=graphs.complete(5), law=LAWS["21"], v=0.3, dt=0.1, t_final=3.0)
    batched = simulate(x0, backend="numba", **kw)
    for b in (0, 7, 19):
        single = simulate(x0[b : b + 1], backend="numba", **kw)
        np.testing.assert_array_equal(batched.x[b], single.x[0])


class NotIdeal(IdealSensor):
    """A sensor the compiled path does not know (same numbers as the ideal one)."""


def test_auto_falls_back_to_reference_and_numba_refuses_what_it_cannot_run():
    x0 = random_initial_states(np.random.default_rng(1), 1, 4, arena=2.0)
    kw = dict(graph=graphs.complete(4), law=LAWS["17"], v=0.3, dt=0.1, t_final=1.0)
    auto = simulate(x0, sensor=NotIdeal(), **kw)
    ref = simulate(x0, sensor=NotIdeal(), backend="numpy", **kw)
    assert np.array_equal(auto.x, ref.x)  # the reference ran, bit for bit
    with pytest.raises(ConfigError, match="backend"):
        simulate(x0, sensor=NotIdeal(), backend="numba", **kw)
    problem = problem_of(x0, sensor=NotIdeal(), **kw)
    assert "NotIdeal" in fast_backend.unsupported(problem)


@dataclass(frozen=True)
class SpacedBalancing:
    """A user's own law (21), written apart from circform's: compiled only once declared."""

    omega0: float
    kappa: float
    kappa_s: float
    d0: float
    needs_range = True

    def omega(self, bearing, valid, range=None):
        mu = np.where(valid, 1.0 / np.where(valid, range, 1.0) - self.d0 / range**2, 0.0)
        spacing = self.kappa_s * (mu * np.sin(bearing)).sum(axis=-1)
        return self.omega0 + balancing_term(bearing, valid, self.omega0, self.kappa) + spacing

    def __call__(self, meas):
        return self.omega(meas.bearing, meas.valid, meas.range)

    def describe(self):
        return {"kind": "tests.test_fast_path:SpacedBalancing", **dataclasses.asdict(self)}


@pytest.fixture
def declared(monkeypatch):
    """``register(name, cls, **meta)`` into circform's law registry for this test only."""
    monkeypatch.setattr(LAW_REGISTRY, "_entries", dict(LAW_REGISTRY._entries))
    return LAW_REGISTRY.register


def test_a_law_is_compiled_by_its_declared_variant_not_by_its_type(declared):
    x0 = random_initial_states(np.random.default_rng(12), 3, N, arena=3.0, min_separation=0.3)
    kw = dict(graph=GRAPHS["edges"], v=0.3, dt=0.05, t_final=1.5, integrator="sampled")
    mine = SpacedBalancing(0.3, 0.1, 0.05, 1.0)
    problem = problem_of(x0, law=mine, **kw)
    assert "no fused kernel declared" in fast_backend.unsupported(problem)
    with pytest.raises(ConfigError, match="backend"):
        simulate(x0, law=mine, backend="numba", **kw)
    declared("spaced_balancing", SpacedBalancing, fused="balancing_spacing")
    assert fused_variant(mine) == "balancing_spacing"
    assert fast_backend.unsupported(problem) is None
    fast, ref = both(x0, law=mine, **kw)
    assert_same_run(fast, ref)  # the fused kernel computes this law: 1e-12 of its own loop
    builtin = simulate(x0, law=LAWS["21"], backend="numba", **kw)
    np.testing.assert_array_equal(fast.x, builtin.x)  # same variant, same parameters: same bits
    np.testing.assert_array_equal(fast.omega, builtin.omega)


def test_a_subclass_or_an_unknown_variant_is_not_compiled(declared):
    class Tuned(BearingOnlyLaw):  # may change the formula: not its parent's registration
        pass

    x0 = random_initial_states(np.random.default_rng(13), 1, 4, arena=2.0, min_separation=0.3)
    kw = dict(graph=graphs.complete(4), v=0.3, dt=0.1, t_final=1.0)
    assert fused_variant(BearingOnlyLaw(0.3, 0.1)) == "balancing"
    assert fused_variant(Tuned(0.3, 0.1)) is None
    assert "no fused kernel declared" in fast_backend.unsupported(
        problem_of(x0, law=Tuned(0.3, 0.1), **kw)
    )
    declared("spaced_typo", SpacedBalancing, fused="balancing_spaceing")
    law = SpacedBalancing(0.3, 0.1, 0.05, 1.0)
    assert "unknown variant 'balancing_spaceing'" in fast_backend.unsupported(
        problem_of(x0, law=law, **kw)
    )
    auto = simulate(x0, law=law, **kw)
    ref = simulate(x0, law=law, backend="numpy", **kw)
    np.testing.assert_array_equal(auto.x, ref.x)  # auto ran the reference


def test_the_size_estimate_assumes_the_compiled_path_only_for_a_fused_law(monkeypatch):
    seen = []
    real = problem_module.estimate_run
    monkeypatch.setattr(
        problem_module, "estimate_run", lambda **kw: seen.append(kw["compiled"]) or real(**kw)
    )
    x0 = random_initial_states(np.random.default_rng(14), 1, 4, arena=2.0, min_separation=0.3)
    kw = dict(graph=graphs.complete(4), v=0.3, dt=0.1, t_final=1.0)
    problem_of(x0, law=LAWS["21"], **kw)
    problem_of(x0, law=SpacedBalancing(0.3, 0.1, 0.05, 1.0), **kw)
    assert seen == [True, False]
    data = RunConfig.from_toml(ROOT / "examples" / "paper" / "fig8.toml").data
    assert estimate_config(data).path == "compiled"
    pursuit = {**data, "law": {"kind": "bearing_pursuit", "omega0": 0.2, "kappa": 0.1}}
    assert estimate_config(pursuit).path == "reference"


@pytest.mark.parametrize("integrator", ["rk4", "sampled"])
@pytest.mark.parametrize("kind", ["ring", "edges"])
def test_parallel_table_driver_equals_reference(kind, integrator):
    """The parallel driver of a neighbour table (the million-robot ring's: ring neighbours by
    arithmetic, the sampled control update fused with its arc) against the reference, forced
    at a size that spans several robot blocks, with control updates held over steps, the omega
    limit, and coincident pairs across the ring's wrap (robots 0 and n - 1) and a block edge."""
    n = 5000
    rng = np.random.default_rng(4)
    if kind == "ring":
        graph = graphs.ring(n)
    else:
        pairs = np.concatenate([rng.integers(0, n, size=(3 * n, 2)), [[0, n - 1], [4095, 4096]]])
        graph = graphs.from_edges(n, pairs[pairs[:, 0] != pairs[:, 1]])
    x0 = random_initial_states(rng, 1, n, arena=40.0)
    problem = problem_of(
        x0, graph=graph, law=LAWS["21"], v=1.0, dt=0.01, t_final=0.05, integrator=integrator,
        control_dt=0.02 if integrator == "sampled" else None, omega_max=0.6,
    )  # fmt: skip
    problem.x0[0, n - 1] = problem.x0[0, 0]
    problem.x0[0, 4096] = problem.x0[0, 4095]
    ref = run_numpy(problem)
    assert ref.coincident_events[0] > 0
    before = numba.get_num_threads()
    runs = []
    try:
        for threads in sorted({1, numba.config.NUMBA_NUM_THREADS}):
            numba.set_num_threads(threads)
            runs.append(fast_backend.run(problem, parallel=True))
    finally:
        numba.set_num_threads(before)
    assert all(other.equals(runs[0]) for other in runs[1:])  # bit for bit
    assert_same_run(runs[0], ref, tol=1e-11)
