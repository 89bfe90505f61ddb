"""Size guards: the memory and time a simulation will take, estimated before anything is allocated.

A run that cannot finish (``robots.n = 1000000`` on the complete graph, ``sim.t_final = 1e9``, a
``sim.dt`` of ``1e-12``) is refused at once with the estimate, the limit and how to raise it,
instead of allocating tens of GiB or running for weeks.

The estimate (:func:`estimate_run`) counts

- memory: the records ``x, omega, speed, n_visible`` (``B T N`` samples of 44 bytes), the record
  schedule, and the working arrays of one evaluation: the reference path holds ``(B, N, K)``
  measurement arrays (about 80 bytes per neighbour slot), the compiled path ``O(B N)``;
- time: evaluations of the law (4 per step for RK4, one per control period for sampled-data
  control) times the pair terms ``B N K`` at an optimistic rate (:data:`PAIR_RATE`) plus a fixed
  cost per evaluation. The rates are faster than this machine measured, so a refused run is
  at least as slow as the message says.

Limits (:class:`Limits`): memory :data:`DEFAULT_MEMORY_FRACTION` of this machine's RAM, time
:data:`DEFAULT_TIME_S`; raised per run with ``sim.memory_limit_gb`` / ``sim.time_limit_s`` in a
config (``--set sim.time_limit_s=1e6``), ``simulate(..., limits=Limits(...))`` in Python, or the
environment variables ``CIRCFORM_MEMORY_LIMIT_GB`` and ``CIRCFORM_TIME_LIMIT_S``;
``inf`` switches a guard off.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from circform.dynamics import ACTUATORS
from circform.errors import ConfigError, as_number
from circform.graphs import GRAPHS
from circform.laws.registry import LAWS
from circform.plants import PLANTS
from circform.sensing import SENSORS

GIB = 1024**3
RECORD_BYTES_PER_ROBOT_SAMPLE = 3 * 8 + 8 + 8 + 4
"""``x`` (3 floats), ``omega``, ``speed`` (floats), ``n_visible`` (int32) per robot and sample."""
REFERENCE_BYTES_PER_SLOT = 80
"""Working memory of the reference path per neighbour slot and trial (measured: 68-69 bytes for
the complete graph at N = 200 and 1000)."""
COMPILED_BYTES_PER_ROBOT = 256
PAIR_RATE = {"reference": 2e7, "compiled": 2e9}
"""Pair terms per second assumed (optimistic: measured 0.6-2e6 and 0.2-2e8 on this machine)."""
EVAL_OVERHEAD_S = {"reference": 30e-6, "compiled": 0.5e-6}
"""Fixed cost of one evaluation of the law over all robots."""
STEP_COST_S = {"reference": (10e-6, 20e-9), "compiled": (0.05e-6, 2e-9)}
"""Cost of one step of the dynamics between evaluations: fixed, and per robot and trial."""
DEFAULT_MEMORY_FRACTION = 0.5
DEFAULT_TIME_S = 24 * 3600.0
"""A single simulation estimated to run longer than a day is refused unless allowed."""


def physical_memory_bytes() -> int:
    """This machine's RAM (``/proc/meminfo`` ``MemTotal``; 8 GiB when unknown)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemTotal:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 8 * GIB


@dataclass(frozen=True)
class Limits:
    """The largest simulation allowed: memory in bytes and time in seconds (``inf``: no limit)."""

    memory_bytes: float
    time_s: float

    @classmethod
    def default(cls, *, memory_gb: float | None = None, time_s: float | None = None) -> Limits:
        """This machine's limits, overridden by the environment, overridden by the arguments."""
        env_memory = os.environ.get("CIRCFORM_MEMORY_LIMIT_GB")
        env_time = os.environ.get("CIRCFORM_TIME_LIMIT_S")
        memory = DEFAULT_MEMORY_FRACTION * physical_memory_bytes()
        time_limit = DEFAULT_TIME_S
        if env_memory is not None:
            memory = _positive_env("CIRCFORM_MEMORY_LIMIT_GB", env_memory) * GIB
        if env_time is not None:
            time_limit = _positive_env("CIRCFORM_TIME_LIMIT_S", env_time)
        if memory_gb is not None:
            memory = _positive("sim.memory_limit_gb", memory_gb) * GIB
        if time_s is not None:
            time_limit = _positive("sim.time_limit_s", time_s)
        return cls(memory, time_limit)


def _positive(field: str, value: object) -> float:
    number = as_number(field, value)
    if not number > 0:
        raise ConfigError(field, value, "must be > 0 (inf for no limit)")
    return number


def _positive_env(name: str, text: str) -> float:
    try:
        number = float(text)
    except ValueError:
        raise ConfigError(name, text, "expected a number (inf for no limit)") from None
    return _positive(name, number)


@dataclass(frozen=True)
class Estimate:
    """What a simulation will take: bytes, seconds and the counts behind them."""

    memory_bytes: float
    time_s: float
    steps: int
    samples: int
    evaluations: float
    pair_terms: float
    path: str

    def describe(self) -> str:
        return (
            f"about {format_bytes(self.memory_bytes)} and {format_seconds(self.time_s)} "
            f"({format_count(self.steps)} steps, {format_count(self.samples)} recorded samples, "
            f"{self.pair_terms:.3g} pair terms per evaluation, {self.path} path)"
        )


def format_count(n: float) -> str:
    """``1,234,567`` up to 10^15, ``1.23e+20`` beyond."""
    return f"{int(n):,}" if n < 1e15 else f"{n:.3g}"


def format_bytes(n: float) -> str:
    for unit, size in (("TiB", 1024**4), ("GiB", GIB), ("MiB", 1024**2), ("KiB", 1024)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def format_seconds(s: float) -> str:
    if not math.isfinite(s):
        return "forever"
    for unit, size, limit in (("days", 86400.0, 2 * 86400.0), ("h", 3600.0, 3600.0),
                              ("min", 60.0, 60.0)):  # fmt: skip
        if s >= limit:
            return f"{s / size:.3g} {unit}"
    return f"{s:.3g} s"


def estimate_run(
    *,
    batch: int,
    n: int,
    degree: float,
    dt: float,
    t_final: float,
    record_every: int = 1,
    integrator: str = "sampled",
    control_every: int = 1,
    compiled: bool = False,
) -> Estimate:
    """The memory and time of one :func:`circform.sim.simulate` call (see the module docstring).

    Args:
        batch, n: trials and robots.
        degree: neighbour slots per robot ``K`` (``n - 1`` for the complete graph).
        dt, t_final: step and horizon, s.
        record_every: records every this many steps (and the last).
        integrator, control_every: evaluations per step: 4 (rk4) or ``1 / control_every``.
        compiled: the compiled path runs it (no ``(B, N, K)`` arrays, faster pair terms).
    """
    steps_float = max(1.0, math.ceil(min(t_final / dt, 1e300) - 1e-9))
    steps = int(steps_float)
    samples = steps // max(record_every, 1) + 2
    path = "compiled" if compiled else "reference"
    records = float(batch) * samples * n * RECORD_BYTES_PER_ROBOT_SAMPLE + 8.0 * samples
    slots = float(batch) * n * max(degree, 1.0)
    working = (
        float(batch) * n * COMPILED_BYTES_PER_ROBOT
        if compiled
        else slots * REFERENCE_BYTES_PER_SLOT
    )
    per_step = 4.0 if integrator == "rk4" else 1.0 / max(control_every, 1)
    evaluations = steps_float * per_step
    fixed, per_robot = STEP_COST_S[path]
    time_s = evaluations * (EVAL_OVERHEAD_S[path] + slots / PAIR_RATE[path])
    time_s += steps_float * (fixed + per_robot * float(batch) * n)
    return Estimate(records + working, time_s, steps, samples, evaluations, slots, path)


def check_estimate(estimate: Estimate, limits: Limits | None = None) -> Estimate:
    """Refuse (``ConfigError`` on field ``sim``) a run whose estimate exceeds the limits."""
    limits = limits or Limits.default()
    over = []
    if estimate.memory_bytes > limits.memory_bytes:
        over.append(
            f"memory limit {format_bytes(limits.memory_bytes)} "
            "(raise it: sim.memory_limit_gb, CIRCFORM_MEMORY_LIMIT_GB)"
        )
    if estimate.time_s > limits.time_s:
        over.append(
            f"time limit {format_seconds(limits.time_s)} "
            "(raise it: sim.time_limit_s, CIRCFORM_TIME_LIMIT_S)"
        )
    if over:
        raise ConfigError(
            "sim",
            f"{format_count(estimate.steps)} steps of {format_count(estimate.pair_terms)} "
            "neighbour slots",
            f"this run needs {estimate.describe()}, beyond the {' and the '.join(over)}; "
            "or shorten sim.t_final, raise sim.dt or sim.record_every, use fewer robots or trials",
        )
    return estimate


def estimate_config(data: dict) -> Estimate:
    """:func:`estimate_run` of a validated run config's ``data`` (``RunConfig.data``)."""
    robots, graph, sim, init = data["robots"], data["graph"], data["sim"], data["init"]
    n = int(robots["n"])
    kind = graph.get("kind")
    counted = GRAPHS.meta(kind).get("degree") if kind in GRAPHS else None
    if counted is not None:  # a kind the robot count determines (circform.graphs.GRAPHS)
        degree = float(counted(n))
    else:  # an edge list: at most every edge in both directions, spread over the robots
        edges = graph.get("edges")
        edges = edges if isinstance(edges, list) else []  # malformed: the graph kind refuses it
        degree = max(1.0, min(n - 1.0, 2.0 * len(edges) / max(n, 1)))
    states = init.get("states")
    batch = int(init.get("batch") or 1)
    if isinstance(states, list) and states and isinstance(states[0], list) and states[0]:
        if isinstance(states[0][0], list):  # (B, N, 3) explicit states
            batch = len(states)
    dt = float(sim["dt"])
    control_dt = sim.get("control_dt")
    control_every = max(1, round(float(control_dt) / dt)) if control_dt else 1
    law_kind = data.get("law", {}).get("kind")
    compiled = (
        sim.get("backend", "auto") != "numpy"
        and law_kind in LAWS
        and LAWS.meta(law_kind).get("fused") is not None
        and data.get("sensing", {}).get("kind", SENSORS.default) == SENSORS.default
        and data.get("actuation", {}).get("kind", ACTUATORS.default) == ACTUATORS.default
        and (data.get("plant") or {}).get("kind", PLANTS.default) == PLANTS.default
    )
    return estimate_run(
        batch=batch,
        n=n,
        degree=degree,
        dt=dt,
        t_final=float(sim["t_final"]),
        record_every=int(sim.get("record_every") or 1),
        integrator=sim.get("integrator", "sampled"),
        control_every=control_every,
        compiled=compiled,
    )


def limits_of(data: dict) -> Limits:
    """The limits a config asks for (``sim.memory_limit_gb``, ``sim.time_limit_s``; None: the
    defaults)."""
    sim = data.get("sim", {})
    return Limits.default(memory_gb=sim.get("memory_limit_gb"), time_s=sim.get("time_limit_s"))


def check_config(data: dict) -> Estimate:
    """Refuse a config whose run would exceed its limits (before its initial states exist)."""
    return check_estimate(estimate_config(data), limits_of(data))
