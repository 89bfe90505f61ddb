"""Run configs: TOML files, validated on load; an unknown section or key is an error naming it.

The schema is documented in docs/DESIGN.md ("Config files"). A config may name a ``profile``
(``[robots] profile = "../robots/scarab.toml"``, relative to the config file): a partial config
whose sections lie underneath this one's (keys given here win).

The sections ``[graph]``, ``[law]``, ``[sensing]``, ``[actuation]`` and ``[plant]`` name a kind
of their layer's registry (:data:`KIND_SECTIONS`): a registered name or a
``"package.module:Class"`` of your own. The kind is built from the section's other keys by its
``from_config(params, ctx)`` (``ctx`` is this :class:`RunConfig`), which rejects keys it does not
know; a config is valid only if every kind builds.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from circform.analysis.metrics import ConvergenceCriteria
from circform.budget import check_config
from circform.config_files import read_profile, read_toml_file
from circform.dynamics import ACTUATORS, Actuator
from circform.errors import ConfigError, as_int, check_magnitude
from circform.graphs import GRAPHS, Graph
from circform.laws import LAWS, Law
from circform.plants import PLANTS, Plant
from circform.registry import Registry
from circform.sensing import SENSORS, Sensor
from circform.sim import INTEGRATORS, check_states, random_initial_states
from circform.sim.problem import check_control_dt, check_sampling

_REQUIRED = object()


def _number(
    minimum: float | None = None,
    *,
    strict: bool = True,
    integer: bool = False,
    allow_inf: bool = False,
):
    def check(field: str, value: Any) -> Any:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(field, value, "expected a number")
        if integer and not isinstance(value, int):
            raise ConfigError(field, value, "expected an integer")
        if integer:
            as_int(field, value)  # within int64: every count and index is an array index
        if not (math.isfinite(value) or (allow_inf and value == math.inf)):
            raise ConfigError(field, value, "must be finite")
        if not integer:
            check_magnitude(field, value, value)  # the one bound of every real parameter
        if minimum is not None and (value <= minimum if strict else value < minimum):
            raise ConfigError(field, value, f"must be {'>' if strict else '>='} {minimum}")
        return value

    return check


def _choice(*allowed: str):
    def check(field: str, value: Any) -> Any:
        if value not in allowed:
            raise ConfigError(field, value, f"allowed: {', '.join(allowed)}")
        return value

    return check


def _string(field: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ConfigError(field, value, "expected a string")
    return value


def _list(field: str, value: Any) -> list:
    if not isinstance(value, list):
        raise ConfigError(field, value, "expected a list")
    return value


def _times(field: str, value: Any) -> list:
    """A list of finite times >= 0 (seconds), e.g. ``output.snapshots``."""
    for k, item in enumerate(_list(field, value)):
        _number(0.0, strict=False)(f"{field}[{k}]", item)
    return value


def _optional_positive(field: str, value: Any) -> Any:
    return _number(0.0)(field, value)


def _backend(field: str, value: Any) -> str:
    """``sim.backend``: ``"auto"`` or a name of :data:`circform.sim.BACKENDS`."""
    from circform.sim import BACKENDS

    if not isinstance(value, str) or (value != "auto" and value not in BACKENDS):
        allowed = ", ".join(["auto", *BACKENDS.names()])
        raise ConfigError(field, value, f"allowed: {allowed}")
    return value


SCHEMA: dict[str, dict[str, tuple[Callable[[str, Any], Any], Any]]] = {
    "robots": {
        "n": (_number(1, integer=True), _REQUIRED),
        "v": (_number(0.0), _REQUIRED),
        "omega_max": (_optional_positive, None),
        "profile": (_string, None),
    },
    "sim": {
        "integrator": (_choice(*INTEGRATORS), "sampled"),
        "dt": (_number(0.0), 0.1),
        "control_dt": (_number(0.0), None),
        "t_final": (_number(0.0), _REQUIRED),
        "record_every": (_number(0, integer=True), 1),
        "backend": (_backend, "auto"),
        "memory_limit_gb": (_number(0.0, allow_inf=True), None),
        "time_limit_s": (_number(0.0, allow_inf=True), None),
    },
    "init": {
        "seed": (_number(-1, integer=True), 0),
        "batch": (_number(0, integer=True), 1),
        "arena": (_number(0.0), 3.0),
        "min_separation": (_number(0.0, strict=False), 0.0),
        "states": (_list, None),
    },
    "convergence": {
        "order_parameter_tol": (_number(0.0), 0.02),
        "center_spread_tol_m": (_number(0.0), 0.02),
        "dwell_s": (_number(0.0, strict=False), 5.0),
    },
    "output": {
        "snapshots": (_times, None),
    },
    "analysis": {
        "d0": (_number(0.0), None),
    },
    "body": {  # the robot's body, for a physical plant (circform.plants.mujoco_model.RobotBody)
        "mass_kg": (_number(0.0), None),
        "length_m": (_number(0.0), None),
        "width_m": (_number(0.0), None),
        "height_m": (_number(0.0), None),
        "footprint_radius_m": (_number(0.0), None),
        "wheel_mass_kg": (_number(0.0, strict=False), None),
        "caster_radius_m": (_number(0.0), None),
        "ground_clearance_m": (_number(0.0), None),
        "com_offset_m": (_number(), None),
        "inertia_kgm2": (_list, None),
    },
}
"""section -> key -> (validator(field, value) -> value, default)."""

KIND_SECTIONS: dict[str, Registry] = {
    "graph": GRAPHS,
    "law": LAWS,
    "sensing": SENSORS,
    "actuation": ACTUATORS,
    "plant": PLANTS,
}
"""Sections that name a kind of a layer's registry; their other keys belong to that kind."""

FRESH_ON_NEW_KIND = ("sensing", "actuation", "plant")
"""Sections that start afresh when an override or a config names another kind than the profile
(their keys belong to the old model); ``[law]`` and ``[graph]`` keep theirs."""

OPEN_SECTIONS = tuple(KIND_SECTIONS)

TOP_LEVEL_KEYS = ("name", "description")


def _deep_merge(base: dict, top: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _validate(raw: dict) -> dict:
    if not isinstance(raw, dict):
        raise ConfigError("config", type(raw).__name__, "expected a table of sections")
    data: dict[str, Any] = {}
    for key in raw:
        if key not in SCHEMA and key not in OPEN_SECTIONS and key not in TOP_LEVEL_KEYS:
            allowed = ", ".join([*SCHEMA, *OPEN_SECTIONS, *TOP_LEVEL_KEYS])
            raise ConfigError(
                key,
                raw[key] if not isinstance(raw[key], dict) else "{...}",
                f"unknown section; allowed: {allowed}",
            )
    for key in TOP_LEVEL_KEYS:
        if key in raw:
            data[key] = _string(key, raw[key])
    for section, keys in SCHEMA.items():
        given = raw.get(section, {})
        if not isinstance(given, dict):
            raise ConfigError(section, given, "expected a table")
        for key in given:
            if key not in keys:
                raise ConfigError(
                    f"{section}.{key}", given[key], f"unknown key; allowed: {', '.join(keys)}"
                )
        out = {}
        for key, (check, default) in keys.items():
            field = f"{section}.{key}"
            if key in given and given[key] is not None:
                out[key] = check(field, given[key])
            elif default is _REQUIRED:
                raise ConfigError(field, None, "required")
            else:
                out[key] = default
        data[section] = out
    for section, registry in KIND_SECTIONS.items():
        given = raw.get(section, {})
        if not isinstance(given, dict):
            raise ConfigError(section, given, "expected a table")
        given = dict(given)
        if given.get("kind") is None:
            if registry.default is None:
                raise ConfigError(
                    f"{section}.kind", None, f"required; allowed: {_allowed(registry)}"
                )
            given["kind"] = registry.default
        if not isinstance(given["kind"], str):
            raise ConfigError(f"{section}.kind", given["kind"], f"allowed: {_allowed(registry)}")
        data[section] = given
    _cross_check(data)
    check_config(data)  # too big to finish: refused before any kind is built or state drawn
    return data


def _allowed(registry: Registry) -> str:
    return ", ".join(registry.names()) + ", or a 'package.module:Class' of your own"


def _cross_check(data: dict) -> None:
    robots = data["robots"]
    if robots["n"] < 2:
        raise ConfigError("robots.n", robots["n"], "need at least 2 robots")
    sim = data["sim"]
    if sim["integrator"] == "rk4" and sim["control_dt"] not in (None, sim["dt"]):
        raise ConfigError("sim.control_dt", sim["control_dt"], "rk4 is continuous; use sampled")
    if sim["control_dt"] is not None:
        check_control_dt(sim["control_dt"], sim["dt"], field="sim.control_dt")


CONFIG_FIELDS = {
    "v": "robots.v",
    "omega_max": "robots.omega_max",
    "dt": "sim.dt",
    "t_final": "sim.t_final",
    "integrator": "sim.integrator",
    "control_dt": "sim.control_dt",
    "record_every": "sim.record_every",
    "backend": "sim.backend",
    "sensor": "sensing.kind",
    "actuator": "actuation.kind",
    "plant": "plant.kind",
    "x0": "init.states",
}
"""The config field of each argument of :func:`circform.sim.simulate` a config sets: an error
raised while a config runs names the field the user wrote (``sim.control_dt``), not the
argument (``control_dt``)."""


@contextmanager
def config_field_names() -> Iterator[None]:
    """Re-raise a :class:`ConfigError` about a simulate argument under its config field name."""
    try:
        yield
    except ConfigError as exc:
        field = CONFIG_FIELDS.get(exc.field)
        if field is None:
            raise
        raise type(exc)(field, exc.value, exc.allowed) from None


@dataclass(frozen=True, eq=False)
class RunConfig:
    """A validated run config. ``data`` holds every section with defaults filled in."""

    data: dict[str, Any]
    source: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "_graph", None)

    def check_kinds(self) -> RunConfig:
        """Build every kind once (each validates its own keys), and check that the sampling
        (``sim.integrator``) suits the sensor and plant; returns ``self``."""
        self.make_graph()
        self.make_law()
        self.make_actuator()
        sensor = self.make_sensor()
        plant = self.make_plant()
        with config_field_names():
            check_sampling(self.data["sim"]["integrator"], sensor, plant)
        return self

    # -- construction -----------------------------------------------------------------------

    @classmethod
    def from_dict(cls, raw: dict, *, base_dir: Path | None = None, source: str | None = None):
        """Validate a config given as nested dicts (as TOML parses it)."""
        raw = copy.deepcopy(raw)
        profile = (
            raw.get("robots", {}).get("profile") if isinstance(raw.get("robots"), dict) else None
        )
        if profile is not None:
            # what a profile may name: circform.config_files (docs/FILES.md)
            path, base = read_profile(profile, base_dir, allow_absolute=base_dir is None)
            for section in FRESH_ON_NEW_KIND:  # a model of another kind replaces the profile's
                mine, theirs = raw.get(section), base.get(section)
                if isinstance(mine, dict) and isinstance(theirs, dict):
                    if mine.get("kind", theirs.get("kind")) != theirs.get("kind"):
                        del base[section]
            raw = _deep_merge(base, raw)
            raw["robots"]["profile"] = str(path)
        return cls(_validate(raw), source).check_kinds()

    @classmethod
    def from_toml(cls, path: str | Path) -> RunConfig:
        """Load and validate a TOML run config."""
        path = Path(path)
        return cls.from_dict(_read_toml(path), base_dir=path.parent, source=str(path))

    def to_dict(self) -> dict[str, Any]:
        """The full config (defaults filled in); ``from_dict(to_dict())`` gives the same config."""
        return copy.deepcopy(self.data)

    def with_overrides(self, overrides: dict[str, Any]) -> RunConfig:
        """A new config with dotted fields replaced, e.g. ``{"law.kappa": 0.1}``; validated."""
        raw = self.to_dict()
        # a new model kind starts its section afresh (its old keys belong to the old kind)
        for dotted, value in overrides.items():
            section, _, key = dotted.partition(".")
            if section in FRESH_ON_NEW_KIND and key == "kind" and raw[section].get("kind") != value:
                raw[section] = {"kind": value}
        for dotted, value in overrides.items():
            parts = dotted.split(".")
            if len(parts) != 2:
                raise ConfigError(dotted, value, "expected a 'section.key' field name")
            section, key = parts
            if section not in SCHEMA and section not in OPEN_SECTIONS:
                raise ConfigError(dotted, value, "unknown section")
            if dotted == "robots.profile":
                raise ConfigError(
                    dotted,
                    value,
                    "a profile is merged when the config is read; name it in the file",
                )
            raw.setdefault(section, {})[key] = value
        raw["robots"].pop("profile", None)
        return RunConfig(_validate(raw), self.source).check_kinds()

    # -- the objects the simulator needs ---------------------------------------------------

    def section(self, name: str) -> dict[str, Any]:
        return self.data[name]

    @property
    def n(self) -> int:
        """Number of robots (``[robots] n``)."""
        return self.data["robots"]["n"]

    @property
    def v(self) -> float:
        """Forward speed, m/s (``[robots] v``)."""
        return self.data["robots"]["v"]

    @property
    def radius(self) -> float:
        """Nominal circle radius ``v/|omega0|`` in metres (the law's ``omega0``)."""
        return self.v / abs(self.make_law().omega0)

    def make_graph(self) -> Graph:
        """The ``[graph]`` of :data:`~circform.graphs.GRAPHS` for ``robots.n`` (built once)."""
        graph = getattr(self, "_graph", None)
        if graph is None:
            graph = GRAPHS.build(self.data["graph"], self)
            object.__setattr__(self, "_graph", graph)
        return graph

    def resolved_d0(self) -> float | None:
        """The law's ``d0`` in metres (``"balanced"`` resolved), None for a law without one."""
        return getattr(self.make_law(), "d0", None)

    def make_law(self) -> Law:
        """The ``[law]`` of :data:`~circform.laws.LAWS`."""
        return LAWS.build(self.data["law"], self)

    def make_sensor(self) -> Sensor:
        """A fresh ``[sensing]`` model of :data:`~circform.sensing.SENSORS`."""
        return SENSORS.build(self.data["sensing"], self)

    def make_actuator(self) -> Actuator:
        """The ``[actuation]`` of :data:`~circform.dynamics.ACTUATORS`."""
        return ACTUATORS.build(self.data["actuation"], self)

    def make_plant(self) -> Plant:
        """A fresh ``[plant]`` of :data:`~circform.plants.PLANTS`."""
        return PLANTS.build(self.data["plant"], self)

    def criteria(self) -> ConvergenceCriteria:
        return ConvergenceCriteria(**self.data["convergence"])

    def initial_states(self) -> np.ndarray:
        """``(B, N, 3)`` initial states: explicit ``init.states`` or seeded random poses."""
        init, n = self.data["init"], self.data["robots"]["n"]
        if init["states"] is not None:
            states = check_states(init["states"], field="init.states")
            if states.shape[1] != n:
                raise ConfigError("init.states", f"{states.shape[1]} robots", f"robots.n is {n}")
            if states.shape[0] > 1 and init["batch"] not in (1, states.shape[0]):
                raise ConfigError(
                    "init.batch",
                    init["batch"],
                    f"init.states holds {states.shape[0]} trials: give batch = "
                    f"{states.shape[0]}, or one trial's states to repeat {init['batch']} times",
                )
            return np.repeat(states, init["batch"], axis=0) if states.shape[0] == 1 else states
        rng = np.random.default_rng(init["seed"])
        return random_initial_states(
            rng, init["batch"], n, arena=init["arena"], min_separation=init["min_separation"]
        )

    def simulate_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :func:`circform.sim.simulate` (everything but ``x0``)."""
        sim, robots = self.data["sim"], self.data["robots"]
        return {
            "graph": self.make_graph(),
            "law": self.make_law(),
            "v": robots["v"],
            "dt": sim["dt"],
            "t_final": sim["t_final"],
            "integrator": sim["integrator"],
            "control_dt": sim["control_dt"],
            "omega_max": math.inf if robots["omega_max"] is None else robots["omega_max"],
            "actuator": self.make_actuator(),
            "sensor": self.make_sensor(),
            "plant": self.make_plant(),
            "record_every": sim["record_every"],
            "rng": np.random.default_rng([self.data["init"]["seed"], 1]),
            "backend": sim["backend"],
            "config": self.to_dict(),
        }


def _read_toml(path: Path) -> dict:
    return read_toml_file(path, field="config")


def load_config(path: str | Path) -> RunConfig:
    """Load and validate a TOML run config (see docs/DESIGN.md)."""
    return RunConfig.from_toml(path)


def run_config(cfg: RunConfig, *, progress: bool = False, observer: Any = None):
    """Simulate a config; returns the :class:`~circform.trajectory.Trajectory`.

    ``observer``: shown every recorded sample while the run goes (:mod:`circform.sim.observe`).
    """
    from circform.sim import simulate

    kwargs = cfg.simulate_kwargs()
    with config_field_names():
        return simulate(cfg.initial_states(), progress=progress, observer=observer, **kwargs)
