"""Rebuild the models of a saved run from the description it carries.

Every :class:`~circform.trajectory.Trajectory` holds ``config`` (see
:func:`circform.sim.problem.run_description`): ``graph``, ``law``, ``sensor``, ``actuation``,
``plant`` and ``sim``, each the ``describe()`` of the object that ran. Each description is a
section its layer's registry builds again, so describe -> save -> load -> rebuild gives an equal
graph (an undirected edge list stays undirected), law, sensor, actuator and plant.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from circform.dynamics import ACTUATORS, Actuator
from circform.errors import ConfigError, ConfigTypeError
from circform.graphs import Graph, graph_from_description
from circform.laws import LAWS, Law
from circform.plants import PLANTS, Plant
from circform.sensing import SENSORS, Sensor


@dataclass(frozen=True, eq=False)
class RunModels:
    """The models of one run."""

    graph: Graph
    law: Law
    sensor: Sensor
    actuator: Actuator
    plant: Plant


class _DescribedRun:
    """The ``ctx`` of ``from_config`` for a described run: robot count, speed, limit, graph."""

    def __init__(self, description: dict[str, Any], graph: Graph) -> None:
        sim = description.get("sim", {})
        omega_max = sim.get("omega_max")
        self.n = graph.n
        self.v = sim.get("v")
        self._graph = graph
        self._sections = {
            "robots": {"n": graph.n, "v": self.v, "omega_max": omega_max},
            "actuation": dict(description.get("actuation", {})),
            "sim": dict(sim),
        }

    def section(self, name: str) -> dict[str, Any]:
        return self._sections.get(name, {})

    def make_graph(self) -> Graph:
        return self._graph


def rebuild_models(description: dict[str, Any]) -> RunModels:
    """The graph, law, sensor, actuator and plant a run's ``config`` describes.

    The actuators' ``omega_max`` is the run's ``sim.omega_max`` (``[robots] omega_max``), so it
    is not handed to the actuator's section. A run saved before plants existed ran the
    kinematic unicycle.
    """
    if not isinstance(description, dict):
        raise ConfigTypeError(
            "description", type(description).__name__, "expected a run's config (a dict)"
        )
    missing = [key for key in ("graph", "law", "sensor", "actuation") if key not in description]
    if missing:
        raise ConfigError(
            "description",
            f"no {', '.join(missing)}",
            "expected a run's config (Trajectory.config) with graph, law, sensor, actuation",
        )
    graph = graph_from_description(description["graph"])
    ctx = _DescribedRun(description, graph)
    actuation = {k: v for k, v in description["actuation"].items() if k != "omega_max"}
    limit = description["actuation"].get("omega_max")
    if limit is not None and limit != ctx.section("robots")["omega_max"]:
        ctx.section("robots")["omega_max"] = limit
    return RunModels(
        graph=graph,
        law=LAWS.build(description["law"], ctx),
        sensor=SENSORS.build(description["sensor"], ctx),
        actuator=ACTUATORS.build(actuation, ctx),
        plant=PLANTS.build(description.get("plant", {"kind": "kinematic"}), ctx),
    )


def models_equal(a: RunModels, b: RunModels) -> bool:
    """Whether two runs' models are the same: equal graphs and equal descriptions."""
    same_graph = (
        a.graph.n == b.graph.n
        and a.graph.kind == b.graph.kind
        and a.graph.directed == b.graph.directed
        and np.array_equal(a.graph.neighbor_table(), b.graph.neighbor_table())
    )
    return same_graph and all(
        getattr(a, name).describe() == getattr(b, name).describe()
        for name in ("law", "sensor", "actuator", "plant")
    )
