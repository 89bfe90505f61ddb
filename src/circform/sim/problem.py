"""The simulation loop: sensing, law, actuation, step, record; batched over trials.

One front door, :func:`simulate`. Two integrators:

- ``"rk4"``: the continuous-time closed loop ``x' = F(x, sat(law(sense(x))))`` by classical RK4
  with step ``dt``; the law is evaluated at every stage. This is the system of the theorems.
- ``"sampled"``: sampled-data control as a robot runs it. Every ``control_dt`` seconds the robot
  measures, computes ``omega`` and holds it (zero-order hold); between updates it drives the exact
  circular arc of a unicycle (:func:`circform.dynamics.arc_step`).

Backends: ``"numpy"`` is the reference path. Compiled backends register themselves in
:data:`BACKENDS` under a name and must agree with the reference to 1e-12.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from circform.angles import wrap
from circform.dynamics import OmegaLimit, arc_step, rk4_step, unicycle_rhs
from circform.errors import ConfigError, StateError, require_positive
from circform.graphs import Graph
from circform.laws import Law
from circform.progress import Progress
from circform.sensing import COINCIDENT_DISTANCE, IdealSensor, Sensor
from circform.trajectory import Trajectory

INTEGRATORS = ("rk4", "sampled")

BACKENDS: dict[str, Callable[..., Trajectory | None]] = {}
"""Extra simulation backends: ``name -> run(problem) -> Trajectory | None`` (None: not handled)."""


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
    arena = require_positive("init.arena", arena)
    min_separation = require_positive("init.min_separation", min_separation, allow_zero=True)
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


class Problem:
    """A validated simulation request, handed to a backend."""

    def __init__(
        self,
        x0: np.ndarray,
        graph: Graph,
        law: Law,
        v: float,
        dt: float,
        n_steps: int,
        integrator: str,
        control_every: int,
        omega_max: float,
        actuator: Any,
        sensor: Sensor,
        record_every: int,
        rng: np.random.Generator,
        progress: bool,
        config: dict[str, Any],
    ) -> None:
        self.x0 = x0
        self.graph = graph
        self.law = law
        self.v = v
        self.dt = dt
        self.n_steps = n_steps
        self.integrator = integrator
        self.control_every = control_every
        self.omega_max = omega_max
        self.actuator = actuator
        self.sensor = sensor
        self.record_every = record_every
        self.rng = rng
        self.progress = progress
        self.config = config

    def record_steps(self) -> np.ndarray:
        """Step indices that are recorded: every ``record_every``-th and the last."""
        steps = np.arange(0, self.n_steps + 1, self.record_every)
        if steps[-1] != self.n_steps:
            steps = np.append(steps, self.n_steps)
        return steps


def simulate(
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
    actuator: Any = None,
    sensor: Sensor | None = None,
    record_every: int = 1,
    rng: np.random.Generator | None = None,
    backend: str = "auto",
    progress: bool = False,
    config: dict[str, Any] | None = None,
) -> Trajectory:
    """Simulate ``B`` independent trials of ``N`` unicycles under a bearing law.

    Args:
        x0: ``(B, N, 3)`` (or ``(N, 3)``) initial states ``[px, py, theta]``.
        graph: who sees whom.
        law: the control law (:class:`~circform.laws.BearingOnlyLaw`, ...).
        v: constant forward speed, m/s.
        dt: integration step, s.
        t_final: duration, s (rounded up to a whole number of steps).
        integrator: ``"rk4"`` (continuous loop) or ``"sampled"`` (ZOH + exact arc).
        control_dt: control period for ``"sampled"`` (a multiple of ``dt``; default ``dt``).
        omega_max: actuator limit ``|omega| <= omega_max``, rad/s (for the default actuator).
        actuator: maps commanded ``(v, omega)`` to executed ones (default
            :class:`~circform.dynamics.OmegaLimit` of ``omega_max``; a differential drive may
            lower ``v`` per robot).
        sensor: sensing model (default :class:`~circform.sensing.IdealSensor`).
        record_every: keep every ``record_every``-th step (and the last).
        rng: generator for stochastic sensors (default ``default_rng(0)``).
        backend: ``"auto"`` (the compiled path when it handles the problem, else the
            reference), ``"numpy"`` (reference) or a registered compiled backend (``"numba"``).
        progress: print progress to stderr.
        config: JSON-able description stored in the trajectory.

    Returns:
        A :class:`~circform.trajectory.Trajectory`.
    """
    problem = make_problem(
        x0,
        graph=graph,
        law=law,
        v=v,
        dt=dt,
        t_final=t_final,
        integrator=integrator,
        control_dt=control_dt,
        omega_max=omega_max,
        actuator=actuator,
        sensor=sensor,
        record_every=record_every,
        rng=rng,
        progress=progress,
        config=config,
    )
    if backend == "numpy":
        return run_numpy(problem)
    _load_compiled_backends()
    if backend == "auto":
        for run in BACKENDS.values():
            result = run(problem)
            if result is not None:
                return result
        return run_numpy(problem)
    if backend not in BACKENDS:
        allowed = ", ".join(["numpy", "auto", *BACKENDS])
        raise ConfigError("backend", backend, f"allowed: {allowed}")
    result = BACKENDS[backend](problem)
    if result is None:
        raise ConfigError("backend", backend, "this backend cannot run this configuration")
    return result


def _load_compiled_backends() -> None:
    """Import :mod:`circform.fast` (registers ``"numba"`` in :data:`BACKENDS`) on first need."""
    import circform.fast  # noqa: F401


def make_problem(x0: Any, **kw: Any) -> Problem:
    """Validate the arguments of :func:`simulate` into a :class:`Problem`."""
    graph = kw["graph"]
    if not isinstance(graph, Graph):
        raise ConfigError("graph", type(graph).__name__, "expected a circform.graphs.Graph")
    x = check_states(x0, graph)
    v = require_positive("v", kw["v"])
    dt = require_positive("dt", kw["dt"])
    t_final = require_positive("t_final", kw["t_final"])
    integrator = kw["integrator"]
    if integrator not in INTEGRATORS:
        raise ConfigError("integrator", integrator, f"allowed: {', '.join(INTEGRATORS)}")
    omega_max = kw["omega_max"]
    if not (isinstance(omega_max, int | float) and omega_max > 0):  # NaN fails too
        raise ConfigError("omega_max", omega_max, "must be > 0 rad/s (inf for no limit)")
    omega_max = float(omega_max)
    record_every = kw["record_every"]
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        raise ConfigError("record_every", record_every, "must be an integer >= 1")
    n_steps = max(1, math.ceil(t_final / dt - 1e-9))
    control_dt = kw["control_dt"]
    control_every = 1
    if control_dt is not None:
        control_dt = require_positive("control_dt", control_dt)
        control_every = round(control_dt / dt)
        if control_every < 1 or abs(control_every * dt - control_dt) > 1e-9 * control_dt:
            raise ConfigError("control_dt", control_dt, f"must be a whole multiple of dt = {dt}")
        if integrator == "rk4" and control_every != 1:
            raise ConfigError(
                "control_dt", control_dt, "the rk4 integrator is continuous; use 'sampled'"
            )
    actuator = kw["actuator"] if kw["actuator"] is not None else OmegaLimit(omega_max)
    sensor = kw["sensor"] if kw["sensor"] is not None else IdealSensor()
    if integrator == "rk4" and not getattr(sensor, "stateless", False):
        raise ConfigError(
            "sensor", type(sensor).__name__, "a stateful sensor needs integrator = 'sampled'"
        )
    rng = kw["rng"] if kw["rng"] is not None else np.random.default_rng(0)
    law = kw["law"]
    graph.warn_lost_guarantees(type(law).__name__)
    config = run_description(graph, law, sensor, actuator, kw["config"])
    config["sim"] = {
        "v": v,
        "dt": dt,
        "t_final": n_steps * dt,
        "integrator": integrator,
        "control_dt": control_every * dt,
        "omega_max": omega_max if math.isfinite(omega_max) else None,
        "record_every": record_every,
    }
    return Problem(
        x,
        graph,
        law,
        v,
        dt,
        n_steps,
        integrator,
        control_every,
        omega_max,
        actuator,
        sensor,
        record_every,
        rng,
        bool(kw["progress"]),
        config,
    )


def run_description(
    graph: Graph, law: Law, sensor: Any, actuator: Any, user_config: dict[str, Any] | None
) -> dict[str, Any]:
    """The JSON-able record of what was run, embedded in every Trajectory.

    ``graph``, ``law``, ``sensor``, ``actuation`` and ``sim`` are the resolved parameters; the
    user's config (e.g. a :class:`~circform.config.RunConfig` as a dict) is kept whole under
    ``user_config`` and its ``convergence``, ``analysis``, ``output`` and ``name`` entries are
    copied to the top level, where the analysis reads them.
    """
    describe = getattr(sensor, "describe", None)
    config: dict[str, Any] = {
        "schema": "circform.run/1",
        "graph": graph.describe(),
        "law": law.describe(),
        "sensor": describe() if describe else {"kind": type(sensor).__name__},
        "actuation": actuator.describe(),
    }
    if user_config:
        config["user_config"] = user_config
        for key in ("convergence", "analysis", "output", "name"):
            if key in user_config:
                config[key] = user_config[key]
    return config


def run_numpy(p: Problem) -> Trajectory:
    """The reference loop in plain NumPy."""
    started = time.perf_counter()
    x = p.x0.copy()
    batch, n = x.shape[0], x.shape[1]
    p.sensor.reset(x, p.graph, p.rng, with_range=p.law.needs_range)
    record = p.record_steps()
    t_out = record * p.dt
    xs = np.empty((batch, len(record), n, 3))
    omegas = np.empty((batch, len(record), n))
    visible = np.zeros((batch, len(record), n), dtype=np.int32)
    coincident = np.zeros(batch, dtype=np.int64)
    status = "ok"
    slot = 0
    omega = np.zeros((batch, n))
    speed = np.full((batch, n), p.v)
    u_applied: np.ndarray | None = None
    progress = Progress(p.n_steps, enabled=p.progress, label="simulate")

    def command(t: float, state: np.ndarray, u_prev: np.ndarray | None):
        meas = p.sensor.measure(t, state, u_prev)
        if meas.coincident is not None:
            np.add(coincident, meas.coincident, out=coincident)
        v_act, om = p.actuator.apply(p.v, p.law(meas))
        return v_act, om, meas.n_visible

    def rhs(t: float, state: np.ndarray) -> np.ndarray:
        v_act, om, _ = command(t, state, None)
        return unicycle_rhs(state, om, v_act)

    for k in range(p.n_steps + 1):
        t = k * p.dt
        if p.integrator == "sampled" and k % p.control_every == 0:
            speed, omega, n_vis = command(t, x, u_applied)
        elif p.integrator == "rk4" and k == record[slot]:
            speed, omega, n_vis = command(t, x, None)
        if k == record[slot]:
            xs[:, slot] = x
            omegas[:, slot] = omega
            visible[:, slot] = n_vis
            slot += 1
        if k == p.n_steps:
            break
        if p.integrator == "rk4":
            x = rk4_step(rhs, t, x, p.dt)
            x[..., 2] = wrap(x[..., 2])
        else:
            x = arc_step(x, omega, speed, p.dt)
            u_applied = np.stack([speed, omega], axis=-1)
        if not np.all(np.isfinite(x)):
            status = f"stopped: non-finite state at t = {t + p.dt:.6g} s"
            break
        progress.update(k + 1)
    progress.close()
    if slot < len(record):
        xs, omegas, visible, t_out = xs[:, :slot], omegas[:, :slot], visible[:, :slot], t_out[:slot]
    return Trajectory(
        t=t_out,
        x=xs,
        omega=omegas,
        n_visible=visible,
        coincident_events=coincident,
        config=p.config,
        status=status,
        wall_time_s=time.perf_counter() - started,
    )
