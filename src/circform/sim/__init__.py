"""The simulation: one front door, :func:`simulate`, over a validated :class:`Problem`.

| module | holds |
|---|---|
| :mod:`~circform.sim.problem` | :class:`Problem`, :func:`make_problem`, initial states |
| :mod:`~circform.sim.reference` | :func:`run_numpy`, the reference loop (any plant) |
| :mod:`~circform.sim.observe` | :class:`Sample`, the observer seam (watching a run as it goes) |

Backends are registered in :data:`BACKENDS` by ``"module:attr"`` and imported on first use:
``"numpy"`` is the reference; ``"numba"`` (:mod:`circform.fast`) is the compiled path for the
kinematic plant and must agree with the reference to 1e-12. A backend is
``run(problem) -> Trajectory | None`` (None: it does not handle this problem); ``meta``
``auto=True`` makes ``backend="auto"`` try it before the reference; ``observe=True`` says it
takes ``observer=`` (:mod:`circform.sim.observe`).
"""

from __future__ import annotations

import inspect
from typing import Any

from circform import stop
from circform.errors import ConfigError
from circform.registry import Registry
from circform.sim.observe import Observer, Sample, replay
from circform.sim.problem import (
    INTEGRATORS,
    Problem,
    check_states,
    make_problem,
    random_initial_states,
    run_description,
)
from circform.sim.reference import run_numpy
from circform.trajectory import Trajectory

BACKENDS = Registry("sim.backend")
"""Simulation backends by name: ``run(problem) -> Trajectory | None``."""
BACKENDS.register("numpy", "circform.sim.reference:run_numpy", observe=True)
BACKENDS.register("numba", "circform.fast:run", auto=True, observe=True)
BACKENDS.register("camera", "circform.fast.camera_loop:run_camera", auto=True)


def simulate(
    x0: Any, *, backend: str = "auto", observer: Observer | None = None, **problem: Any
) -> Trajectory:
    """Simulate ``B`` independent trials of ``N`` unicycles under a bearing law.

    The keyword arguments but ``backend`` and ``observer`` are those of :func:`make_problem` (the
    problem is validated there; an unknown keyword is a ``TypeError`` naming it), then
    :func:`run_problem`.

    Args:
        x0: ``(B, N, 3)`` (or ``(N, 3)``) initial states ``[px, py, theta]``.
        graph: who sees whom.
        law: the control law (:class:`~circform.laws.BearingOnlyLaw`, ...).
        v: constant forward speed, m/s.
        dt: integration step, s.
        t_final: duration, s (rounded up to a whole number of steps).
        integrator: ``"rk4"`` (continuous loop) or ``"sampled"`` (ZOH + plant steps).
        control_dt: control period for ``"sampled"`` (a multiple of ``dt``; default ``dt``).
        omega_max: actuator limit ``|omega| <= omega_max``, rad/s (for the default actuator).
        actuator: maps commanded ``(v, omega)`` to executed ones (default
            :class:`~circform.dynamics.OmegaLimit` of ``omega_max``; a differential drive may
            lower ``v`` per robot).
        sensor: sensing model (default :class:`~circform.sensing.IdealSensor`).
        plant: what moves the robots (default the kinematic unicycle,
            :class:`~circform.plants.KinematicUnicycle`); any other plant needs ``"sampled"``
            and runs on the reference path.
        record_every: keep every ``record_every``-th step (and the last).
        rng: generator for stochastic sensors and plants (default ``default_rng(0)``).
        backend: ``"auto"`` (the compiled path when it handles the problem, else the
            reference), ``"numpy"`` (reference) or a name registered in :data:`BACKENDS`.
        progress: print progress to stderr.
        config: JSON-able description stored in the trajectory.
        limits: the largest run allowed (memory, time); default
            :meth:`circform.budget.Limits.default`. A run estimated beyond it is refused before
            anything is allocated (see docs/FILES.md, "Size limits").
        observer: called with each recorded :class:`~circform.sim.observe.Sample` while the
            run goes (:mod:`circform.sim.observe`); the run's numbers are the same with and
            without it.

    Returns:
        A :class:`~circform.trajectory.Trajectory`.
    """
    return run_problem(make_problem(x0, **problem), backend=backend, observer=observer)


_own = [inspect.signature(simulate).parameters[name] for name in ("backend", "observer")]
simulate.__signature__ = inspect.signature(make_problem).replace(  # type: ignore[attr-defined]
    parameters=[*inspect.signature(make_problem).parameters.values(), *_own],
    return_annotation=Trajectory,
)  # help() and IDEs show every keyword
del _own


def run_problem(
    problem: Problem, *, backend: str = "auto", observer: Observer | None = None
) -> Trajectory:
    """Run a validated :class:`Problem` on ``backend`` (see :func:`simulate`).

    An ``observer`` with a ``start`` method is first handed the run's description (the
    ``config`` the trajectory will carry), then every sample. With an observer, ``"auto"`` takes
    only backends that can be observed (registered ``observe=True``), so the samples arrive while
    the run goes; a backend named explicitly that cannot be observed replays its samples after."""
    start = getattr(observer, "start", None)
    if start is not None:
        start(problem.config)
    if backend == "auto":
        for name in BACKENDS:
            meta = BACKENDS.meta(name)
            # watched runs go while they are watched: skip a backend that would only replay
            if meta.get("auto") and (observer is None or meta.get("observe")):
                result = _run_on(name, problem, observer)
                if result is not None:
                    return result
        return run_numpy(problem, observer=observer)
    if backend not in BACKENDS:
        allowed = ", ".join(["auto", *BACKENDS.names()])
        raise ConfigError("backend", backend, f"allowed: {allowed}")
    result = _run_on(backend, problem, observer)
    if result is None:
        raise ConfigError("backend", backend, "this backend cannot run this configuration")
    return result


def _run_on(name: str, problem: Problem, observer: Observer | None) -> Trajectory | None:
    """Backend ``name`` on ``problem``; the observer is passed to a backend registered with
    ``observe=True`` (and to the reference), else handed the samples after the run."""
    run = BACKENDS.resolve(name)
    stop.check()  # a stop requested before (its exception lost on the way) starts no run
    if observer is None:
        result = run(problem)
    elif BACKENDS.meta(name).get("observe"):
        result = run(problem, observer=observer)
    else:
        result = run(problem)
        if result is not None:
            replay(result, observer)
    stop.check()  # nor is a run that ended while a stop was requested handed on as complete
    return result


__all__ = [
    "BACKENDS",
    "INTEGRATORS",
    "Observer",
    "Problem",
    "Sample",
    "check_states",
    "make_problem",
    "random_initial_states",
    "run_description",
    "run_numpy",
    "run_problem",
    "simulate",
]
