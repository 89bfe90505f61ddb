"""The observer seam of `simulate`: every recorded sample, in order, while the run goes; the same
bits with and without an observer, on the reference loop and on the compiled path (which then
runs in spans, each continuing exactly where the last stopped)."""

from __future__ import annotations

import numpy as np
import pytest

from circform import graphs
from circform.fast import backend as fast_backend
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw
from circform.sensing import BearingSensor
from circform.sim import Sample, make_problem, random_initial_states, run_numpy, simulate
from circform.sim.observe import replay


def assert_same_bits(a, b) -> None:
    for name in ("t", "x", "omega", "speed", "n_visible", "coincident_events"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert getattr(a, name).dtype == getattr(b, name).dtype, name
    assert (a.seen is None) == (b.seen is None)
    if a.seen is not None:
        np.testing.assert_array_equal(a.seen, b.seen)
    assert a.status == b.status and a.config == b.config


class Recorder:
    """An observer that keeps copies of what it was shown."""

    def __init__(self) -> None:
        self.samples: list[Sample] = []

    def __call__(self, s: Sample) -> None:
        assert not s.x.flags.writeable  # a view the observer cannot change
        self.samples.append(
            Sample(s.index, s.t, s.x.copy(), s.omega.copy(), s.n_visible.copy(),
                   None if s.seen is None else s.seen.copy())
        )  # fmt: skip


def assert_saw_the_run(recorder: Recorder, traj) -> None:
    assert [s.index for s in recorder.samples] == list(range(len(traj.t)))
    for s in recorder.samples:
        assert s.t == traj.t[s.index]
        np.testing.assert_array_equal(s.x, traj.x[:, s.index])
        np.testing.assert_array_equal(s.omega, traj.omega[:, s.index])
        np.testing.assert_array_equal(s.n_visible, traj.n_visible[:, s.index])
        if traj.seen is not None:
            np.testing.assert_array_equal(s.seen, traj.seen[:, s.index])


def x0_of(batch: int, n: int, seed: int = 3) -> np.ndarray:
    return random_initial_states(np.random.default_rng(seed), batch, n, arena=3.0)


def head_on() -> np.ndarray:
    """Two robots driving straight at each other; binary-exact numbers make them meet (and the
    law counts the coincidence)."""
    return np.array([[[-0.5, 0.0, 0.0], [0.5, 0.0, np.pi]]])


CASES = {
    # name: (x0, simulate keywords)
    "rk4_ring_lanes": (x0_of(3, 5), dict(graph=graphs.ring(5), integrator="rk4")),
    "sampled_complete_avoid": (
        x0_of(2, 6),
        dict(
            graph=graphs.complete(6),
            integrator="sampled",
            control_dt=0.06,
            record_every=2,
            law=BearingAvoidanceLaw(0.3, 0.1, 0.05, 1.0),
            omega_max=0.5,
        ),
    ),  # fmt: skip
    "rk4_meeting": (
        head_on(),
        dict(graph=graphs.complete(2), law=BearingOnlyLaw(1.0, 1.0), v=0.25, dt=0.125),
    ),
    "sampled_meeting": (
        head_on(),
        dict(
            graph=graphs.complete(2),
            law=BearingOnlyLaw(1.0, 1.0),
            v=0.25,
            dt=0.125,
            integrator="sampled",
            control_dt=0.25,
        ),
    ),  # fmt: skip
    "serial_swarm": (x0_of(2, 20), dict(graph=graphs.complete(20), record_every=3)),
}


def kwargs_of(name: str) -> tuple[np.ndarray, dict]:
    x0, kw = CASES[name]
    defaults = dict(law=BearingOnlyLaw(0.3, 0.1), v=0.1, dt=0.02, t_final=7.77)
    return x0, {**defaults, **kw}


@pytest.mark.parametrize("span", [1, 7, 10_000])
@pytest.mark.parametrize("name", sorted(CASES))
def test_compiled_run_with_an_observer_is_the_same_bits(name, span, monkeypatch):
    x0, kw = kwargs_of(name)
    plain = simulate(x0, backend="numba", **kw)
    monkeypatch.setattr(fast_backend, "OBSERVE_SPAN_STEPS", span)
    recorder = Recorder()
    observed = simulate(x0, backend="numba", observer=recorder, **kw)
    assert_same_bits(observed, plain)
    assert_saw_the_run(recorder, plain)
    if "meeting" in name:
        assert plain.coincident_events[0] > 0  # the boundary's coincidences are counted once


def test_compiled_parallel_driver_with_an_observer_is_the_same_bits(monkeypatch):
    x0, kw = kwargs_of("serial_swarm")
    problem = make_problem(x0, **kw)
    plain = fast_backend.run(problem, parallel=True)
    monkeypatch.setattr(fast_backend, "OBSERVE_SPAN_STEPS", 5)
    recorder = Recorder()
    observed = fast_backend.run(make_problem(x0, **kw), parallel=True, observer=recorder)
    assert_same_bits(observed, plain)
    assert_saw_the_run(recorder, plain)


@pytest.mark.parametrize("integrator", ["rk4", "sampled"])
def test_reference_run_with_an_observer_is_the_same_bits(integrator):
    """A limited, noisy sensor (its draws, what each robot saw) on the reference loop."""
    x0 = x0_of(2, 5)
    kw = dict(
        graph=graphs.complete(5), law=BearingOnlyLaw(0.3, 0.1), v=0.1, dt=0.05, t_final=4.0,
        integrator=integrator, record_every=3,
    )  # fmt: skip
    sensor = (
        BearingSensor(fov_deg=120.0)
        if integrator == "rk4"
        else BearingSensor(noise_deg=2.0, fov_deg=120.0, dropout=0.2)
    )
    plain = simulate(x0, sensor=sensor, rng=np.random.default_rng(5), **kw)
    recorder = Recorder()
    observed = simulate(x0, sensor=sensor, rng=np.random.default_rng(5), observer=recorder, **kw)
    assert plain.seen is not None
    assert_same_bits(observed, plain)
    assert_saw_the_run(recorder, plain)
    # the visible slots of a sample unpack to the trajectory's record
    seen, _ = plain.visibility(1)
    table = graphs.complete(5).neighbor_table()
    np.testing.assert_array_equal(recorder.samples[-1].visible(1, table.shape[1]), seen[-1])


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_the_observer_sees_a_sample_before_the_next_is_computed(backend, monkeypatch):
    """While the run goes: stopping in the observer at sample k stops the simulator there.

    The observer raises at sample 3; a compiled span is at most 4 steps here (one record per
    step), so the run never gets past step 3 + 4."""
    monkeypatch.setattr(fast_backend, "OBSERVE_SPAN_STEPS", 4)
    x0, kw = kwargs_of("rk4_ring_lanes")
    problem = make_problem(x0, **kw)
    steps: list[int] = []
    original = problem.sensor.measure

    def counting(t, x, u):  # every evaluation of the reference loop passes here
        steps.append(round(t / problem.dt))
        return original(t, x, u)

    class Stop(Exception):
        pass

    def observer(s: Sample) -> None:
        if s.index == 3:
            raise Stop

    if backend == "numpy":
        problem.sensor.measure = counting
        with pytest.raises(Stop):
            run_numpy(problem, observer=observer)
        assert max(steps) == 3  # nothing after the sample that stopped it was computed
    else:
        span = fast_backend._Kernel.span
        computed = []

        def counted(self, x0, n_steps, rec, out):
            computed.append(n_steps)
            return span(self, x0, n_steps, rec, out)

        monkeypatch.setattr(fast_backend._Kernel, "span", counted)
        shown: list[int] = []
        with pytest.raises(Stop):
            fast_backend.run(problem, observer=lambda s: (shown.append(s.index), observer(s)))
        assert shown == [0, 1, 2, 3]
        assert sum(computed) == 4 < problem.n_steps  # one span of 4 steps, then it stopped


def test_replay_hands_a_finished_run_to_an_observer():
    x0, kw = kwargs_of("rk4_ring_lanes")
    traj = simulate(x0, **kw)
    recorder = Recorder()
    replay(traj, recorder)
    assert_saw_the_run(recorder, traj)


def test_auto_with_an_observer_takes_an_observable_backend(monkeypatch):
    """A camera config (under "auto" the compiled camera path, which cannot be observed) is
    watched on the reference loop: every sample reaches the observer as it is recorded, and the
    run is the reference's, bit for bit."""
    from pathlib import Path

    from circform.config import load_config
    from circform.fast import camera_loop
    from circform.sim import make_problem, run_problem

    root = Path(__file__).resolve().parents[1]
    cfg = load_config(root / "examples" / "cameras" / "fov180_complete.toml")

    def problem():  # a fresh one per run: the camera's noise streams are part of it
        kwargs = {**cfg.simulate_kwargs(), "t_final": 3.0}
        kwargs.pop("backend", None)
        return make_problem(cfg.initial_states(), **kwargs)

    assert camera_loop.unsupported(problem()) is None  # "auto" alone picks the camera path
    from circform.sim import BACKENDS

    called = []
    real = BACKENDS.resolve("camera")
    entry = BACKENDS._entries["camera"]  # the loaded entry "auto" calls
    monkeypatch.setattr(entry, "loaded", lambda *a, **k: called.append(1) or real(*a, **k))
    recorder = Recorder()
    traj = run_problem(problem(), observer=recorder)
    assert called == []
    assert_saw_the_run(recorder, traj)
    assert_same_bits(traj, run_problem(problem(), backend="numpy"))
    run_problem(problem())  # without an observer "auto" still takes the camera path
    assert called == [1]
