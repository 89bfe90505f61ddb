"""A validated simulation request: the initial states, who sees whom and every model of the loop.

:func:`make_problem` checks the arguments of :func:`circform.sim.simulate` (keyword-only, each
named: a misspelled keyword is a ``TypeError``) into a frozen :class:`Problem` that the reference
loop (:mod:`circform.sim.reference`) and the compiled backends (:mod:`circform.fast`) run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from circform.angles import wrap
from circform.budget import Limits, check_estimate, estimate_run
from circform.dynamics import Actuator, OmegaLimit
from circform.errors import (
    MAX_MAGNITUDE,
    ConfigError,
    ConfigTypeError,
    StateError,
    as_int,
    require_limit,
    require_positive,
    require_protocol,
)
from circform.graphs import Graph
from circform.laws import Law
from circform.laws.base import check_omega0
from circform.laws.registry import fused_variant
from circform.plants import KinematicUnicycle, Plant
from circform.sensing import COINCIDENT_DISTANCE, IdealSensor, Sensor

INTEGRATORS = ("rk4", "sampled")


def check_states(x0: Any, graph: Graph | None = None, *, field: str = "x0") -> np.ndarray:
    """Validate initial states and return them as a float64 ``(B, N, 3)`` array.

    Accepts ``(N, 3)`` for a single run. Refuses NaN or infinite entries, fewer than two robots,
    a robot count that differs from the graph's, and robots at the same point.
    """
    try:
        x = np.array(x0, dtype=np.float64)
    except (TypeError, ValueError):
        raise StateError(f"{field}: expected an array of numbers of shape (B, N, 3)") from None
    if x.ndim == 2:
        x = x[None]
    if x.ndim != 3 or x.shape[-1] != 3:
        raise StateError(f"{field}: got shape {x.shape}; expected (B, N, 3) or (N, 3)")
    if x.shape[0] < 1:
        raise StateError(f"{field}: got an empty batch; expected B >= 1")
    if x.shape[1] < 2:
        raise StateError(f"{field}: got N = {x.shape[1]} robots; need at least 2")
    bad = ~np.isfinite(x)
    if bad.any():
        b, i, c = np.argwhere(bad)[0]
        raise StateError(
            f"{field}[{b}, {i}, {c}]: got {x[b, i, c]}; every state entry must be finite"
        )
    big = np.abs(x) > MAX_MAGNITUDE
    if big.any():
        b, i, c = np.argwhere(big)[0]
        raise StateError(
            f"{field}[{b}, {i}, {c}]: got {x[b, i, c]}; every state entry must have a magnitude "
            f"of at most {MAX_MAGNITUDE:g} (metres, radians)"
        )
    if graph is not None and x.shape[1] != graph.n:
        raise StateError(f"{field}: got N = {x.shape[1]} robots; the graph has {graph.n}")
    _check_not_coincident(x, field)
    x[..., 2] = wrap(x[..., 2])
    return x


def _check_not_coincident(x: np.ndarray, field: str) -> None:
    # all pairs of many small trials at once; a KD-tree (O(N log N) time, O(N) memory) for a
    # large swarm, so that a ring of a million robots can be validated at all
    batch, n = x.shape[0], x.shape[1]
    if n <= 64:
        step = max(1, 2_000_000 // (n * n))
        for start in range(0, batch, step):
            xy = x[start : start + step, :, :2]
            d = np.linalg.norm(xy[:, :, None, :] - xy[:, None, :, :], axis=-1)
            d[:, np.arange(n), np.arange(n)] = np.inf
            hits = np.argwhere(d < COINCIDENT_DISTANCE)
            if len(hits):
                _refuse_coincident(x, field, start + hits[0, 0], hits[0, 1], hits[0, 2])
        return
    from scipy.spatial import cKDTree

    for b in range(batch):
        xy = x[b, :, :2]
        pairs = np.sort(cKDTree(xy).query_pairs(COINCIDENT_DISTANCE, output_type="ndarray"), 1)
        pairs = pairs[
            np.linalg.norm(xy[pairs[:, 0]] - xy[pairs[:, 1]], axis=-1) < COINCIDENT_DISTANCE
        ]
        if len(pairs):
            i, j = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))][0]
            _refuse_coincident(x, field, b, i, j)


def _refuse_coincident(x: np.ndarray, field: str, b: int, i: int, j: int) -> None:
    raise StateError(
        f"{field}[{b}]: robots {i} and {j} start at the same point "
        f"{x[b, i, :2].tolist()}; bearings between them are undefined"
    )


def random_initial_states(
    rng: np.random.Generator,
    batch: int,
    n: int,
    *,
    arena: float,
    min_separation: float = 0.0,
    max_tries: int = 1000,
) -> np.ndarray:
    """Random poses: positions uniform in ``[-arena/2, arena/2]^2``, headings uniform.

    With ``min_separation > 0`` each trial is redrawn until every pair is at least that far apart
    (robots have a body).

    Returns:
        ``(batch, n, 3)`` states.
    """
    if not isinstance(rng, np.random.Generator):
        raise ConfigTypeError("rng", rng, "expected a numpy.random.Generator (default_rng(seed))")
    batch = as_int("init.batch", batch, minimum=1)
    n = as_int("robots.n", n)
    arena = require_positive("init.arena", arena)
    min_separation = require_positive("init.min_separation", min_separation, allow_zero=True)
    max_tries = as_int("max_tries", max_tries, minimum=1)
    if n < 2:
        raise ConfigError("n", n, "need at least 2 robots")
    out = np.empty((batch, n, 3))
    for b in range(batch):
        for _ in range(max_tries):
            xy = rng.uniform(-arena / 2, arena / 2, size=(n, 2))
            theta = rng.uniform(-np.pi, np.pi, size=n)
            if min_separation == 0.0 or _min_distance(xy) >= min_separation:
                break
        else:
            raise ConfigError(
                "init.min_separation",
                min_separation,
                f"could not place {n} robots this far apart in a {arena} m arena",
            )
        out[b, :, :2] = xy
        out[b, :, 2] = theta
    return out


def _min_distance(xy: np.ndarray) -> float:
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    return float(d.min())


@dataclass(frozen=True, eq=False, kw_only=True)
class Problem:
    """A validated simulation request, handed to a backend (see :func:`make_problem`).

    Attributes:
        x0: ``(B, N, 3)`` initial states, theta wrapped.
        graph: who sees whom.
        law: the control law.
        v: commanded forward speed, m/s.
        dt: step, s.
        n_steps: number of steps (``t_final`` rounded up).
        integrator: ``"rk4"`` or ``"sampled"``.
        control_every: control period in steps (``"sampled"``).
        omega_max: the default actuator's limit, rad/s (``inf``: none).
        actuator: commanded to executed ``(v, omega)``.
        sensor: the sensing model.
        plant: what moves the robots.
        record_every: keep every ``record_every``-th step (and the last).
        rng: generator for stochastic sensors (and plants).
        progress: print progress to stderr.
        config: the JSON-able description stored in the trajectory.
    """

    x0: np.ndarray
    graph: Graph
    law: Law
    v: float
    dt: float
    n_steps: int
    integrator: str
    control_every: int
    omega_max: float
    actuator: Actuator
    sensor: Sensor
    plant: Plant
    record_every: int
    rng: np.random.Generator
    progress: bool
    config: dict[str, Any]

    def record_steps(self) -> np.ndarray:
        """Step indices that are recorded: every ``record_every``-th and the last."""
        steps = np.arange(0, self.n_steps + 1, self.record_every)
        if steps[-1] != self.n_steps:
            steps = np.append(steps, self.n_steps)
        return steps


def make_problem(
    x0: Any,
    *,
    graph: Graph,
    law: Law,
    v: float,
    dt: float,
    t_final: float,
    integrator: str = "rk4",
    control_dt: float | None = None,
    omega_max: float = math.inf,
    actuator: Actuator | None = None,
    sensor: Sensor | None = None,
    plant: Plant | None = None,
    record_every: int = 1,
    rng: np.random.Generator | None = None,
    progress: bool = False,
    config: dict[str, Any] | None = None,
    limits: Limits | None = None,
) -> Problem:
    """Validate the arguments of :func:`circform.sim.simulate` into a :class:`Problem`.

    Wrong types (``law=None``, a string for a number) are a
    :class:`~circform.errors.ConfigTypeError` naming the argument; NumPy scalars are numbers; a
    run beyond ``limits`` (default :meth:`circform.budget.Limits.default`) is refused with its
    estimate before anything is allocated (:mod:`circform.budget`)."""
    if not isinstance(graph, Graph):
        raise ConfigTypeError("graph", type(graph).__name__, "expected a circform.graphs.Graph")
    require_protocol("law", law, LAW_MEMBERS, "a law (circform.laws.Law)")
    if hasattr(law, "omega0"):  # a law built around its own checks (or changed after) too
        check_omega0(law.omega0)
    for name, value, members, what in (
        ("sensor", sensor, ("reset", "measure"), "a sensor (circform.sensing.Sensor)"),
        ("actuator", actuator, ("apply", "describe"), "an actuator (circform.dynamics.Actuator)"),
        ("plant", plant, ("reset", "step", "describe"), "a plant (circform.plants.Plant)"),
    ):
        if value is not None:
            require_protocol(name, value, members, what)
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise ConfigTypeError("rng", rng, "expected a numpy.random.Generator (default_rng(seed))")
    if config is not None and not isinstance(config, dict):
        raise ConfigTypeError("config", config, "expected a dict (JSON-able) or None")
    if limits is not None and not isinstance(limits, Limits):
        raise ConfigTypeError("limits", limits, "expected a circform.budget.Limits or None")
    v = require_positive("v", v)
    dt = require_positive("dt", dt)
    t_final = require_positive("t_final", t_final)
    if integrator not in INTEGRATORS:
        raise ConfigError("integrator", integrator, f"allowed: {', '.join(INTEGRATORS)}")
    omega_max = _limit("omega_max", omega_max)
    record_every = as_int("record_every", record_every, minimum=1)
    control_every = 1
    if control_dt is not None:
        control_every = check_control_dt(control_dt, dt)
        if integrator == "rk4" and control_every != 1:
            raise ConfigError(
                "control_dt", control_dt, "the rk4 integrator is continuous; use 'sampled'"
            )
    compiled = (
        fused_variant(law) is not None
        and (sensor is None or type(sensor) is IdealSensor)
        and (actuator is None or type(actuator) is OmegaLimit)
        and (plant is None or type(plant) is KinematicUnicycle)
    )
    batch = int(np.shape(x0)[0]) if np.ndim(x0) == 3 else 1
    check_estimate(
        estimate_run(
            batch=batch,
            n=graph.n,
            degree=graph.max_degree,
            dt=dt,
            t_final=t_final,
            record_every=record_every,
            integrator=integrator,
            control_every=control_every,
            compiled=compiled,
        ),
        limits,
    )  # before the states are copied or any record exists
    x = check_states(x0, graph)
    n_steps = max(1, math.ceil(t_final / dt - 1e-9))
    actuator = actuator if actuator is not None else OmegaLimit(omega_max)
    sensor = sensor if sensor is not None else IdealSensor()
    plant = plant if plant is not None else KinematicUnicycle()
    check_sampling(integrator, sensor, plant)
    rng = rng if rng is not None else np.random.default_rng(0)
    graph.warn_lost_guarantees(type(law).__name__)
    description = run_description(graph, law, sensor, actuator, config, plant=plant)
    description["sim"] = {
        "v": v,
        "dt": dt,
        "t_final": n_steps * dt,
        "integrator": integrator,
        "control_dt": control_every * dt,
        "omega_max": omega_max if math.isfinite(omega_max) else None,
        "record_every": record_every,
    }
    return Problem(
        x0=x,
        graph=graph,
        law=law,
        v=v,
        dt=dt,
        n_steps=n_steps,
        integrator=integrator,
        control_every=control_every,
        omega_max=omega_max,
        actuator=actuator,
        sensor=sensor,
        plant=plant,
        record_every=record_every,
        rng=rng,
        progress=bool(progress),
        config=description,
    )


def check_control_dt(control_dt: Any, dt: float, *, field: str = "control_dt") -> int:
    """``control_dt / dt`` if ``control_dt`` is a whole multiple (>= 1) of ``dt``, else
    :class:`~circform.errors.ConfigError` naming ``field``."""
    control_dt = require_positive(field, control_dt)
    control_every = round(control_dt / dt)
    if control_every < 1 or abs(control_every * dt - control_dt) > 1e-9 * control_dt:
        raise ConfigError(field, control_dt, f"must be a whole multiple of dt = {dt}")
    return control_every


def check_sampling(integrator: str, sensor: Any, plant: Any) -> None:
    """The continuous ``rk4`` loop takes only a stateless sensor and the kinematic plant."""
    if integrator != "rk4":
        return
    if not getattr(sensor, "stateless", False):
        raise ConfigError(
            "sensor", type(sensor).__name__, "a stateful sensor needs integrator = 'sampled'"
        )
    if not getattr(plant, "stateless_kinematic", False):
        raise ConfigError(
            "plant",
            type(plant).__name__,
            "a plant other than the kinematic unicycle needs "
            "integrator = 'sampled' (it steps under a held command)",
        )


LAW_MEMBERS = ("__call__", "needs_range", "describe")
"""What :func:`make_problem` checks a law has (the :class:`~circform.laws.Law` protocol)."""


def _limit(field: str, value: Any) -> float:
    """A limit ``> 0`` or ``inf`` (no limit), as float; NumPy scalars are numbers."""
    return require_limit(field, value, unit=" rad/s")


def run_description(
    graph: Graph,
    law: Law,
    sensor: Any,
    actuator: Any,
    user_config: dict[str, Any] | None,
    *,
    plant: Any = None,
) -> dict[str, Any]:
    """The JSON-able record of what was run, embedded in every Trajectory.

    ``graph``, ``law``, ``sensor``, ``actuation``, ``plant`` and ``sim`` are the resolved
    parameters; the user's config (e.g. a :class:`~circform.config.RunConfig` as a dict) is kept
    whole under ``user_config`` and its ``convergence``, ``analysis``, ``output`` and ``name``
    entries are copied to the top level, where the analysis reads them.
    """
    describe = getattr(sensor, "describe", None)
    config: dict[str, Any] = {
        "schema": "circform.run/1",
        "graph": graph.describe(),
        "law": law.describe(),
        "sensor": describe() if describe else {"kind": type(sensor).__name__},
        "actuation": actuator.describe(),
        "plant": (plant if plant is not None else KinematicUnicycle()).describe(),
    }
    if user_config:
        config["user_config"] = user_config
        for key in ("convergence", "analysis", "output", "name"):
            if key in user_config:
                config[key] = user_config[key]
    return config
