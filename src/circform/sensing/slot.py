"""The one base class of circform's sensing models."""

from __future__ import annotations

from typing import Any

import numpy as np

from circform.graphs import Graph
from circform.registry import signature_params, take_params
from circform.sensing.base import Sensor
from circform.sensing.delay import with_delay
from circform.sensing.registry import SENSORS


class SlotSensor:
    """The one base class of circform's sensing models: they measure the graph's neighbour slots.

    ``reset`` keeps the graph's neighbour table and whether ranges are wanted, and spawns
    :attr:`streams` child generators from the generator it is given, one per purpose (so that,
    e.g., turning dropout on leaves the noise draws unchanged). Subclasses set ``streams``,
    implement ``measure`` and ``describe`` and may override :meth:`start` to initialise their
    state from ``x0``.

    Config: ``[sensing] kind = "..."`` builds a subclass by :meth:`from_config`: the section's
    keys are the constructor's keyword arguments (checked against its signature; a subclass may
    rename or fill them in :meth:`config_kwargs`), and every kind also takes ``delay_s``
    (:class:`~circform.sensing.delay.DelayedSensor` around it).
    """

    streams = 0
    stateless = False

    def __init__(self) -> None:
        self._table: np.ndarray | None = None
        self._with_range = False
        self._rngs: list[np.random.Generator] = []

    @classmethod
    def from_config(cls, params: dict[str, Any], ctx: Any) -> Sensor:
        """Build from a ``[sensing]`` section (without ``kind``); ``ctx`` is the run config."""
        kind = SENSORS.name_of(cls)
        allowed, _ = signature_params(cls)
        p = take_params(params, "sensing", kind, (*cls.config_keys(allowed), "delay_s"))
        delay = p.pop("delay_s", 0.0)
        return with_delay(cls(**cls.config_kwargs(p, ctx)), delay)

    @classmethod
    def config_keys(cls, arguments: tuple[str, ...]) -> tuple[str, ...]:
        """The config keys of this kind, from its constructor's keyword ``arguments``."""
        return arguments

    @classmethod
    def config_kwargs(cls, params: dict[str, Any], ctx: Any) -> dict[str, Any]:
        """Constructor keyword arguments from the checked config ``params``."""
        return params

    def reset(
        self,
        x0: np.ndarray,
        graph: Graph,
        rng: np.random.Generator | None = None,
        *,
        with_range: bool,
    ) -> None:
        self._table = graph.neighbor_table()
        self._with_range = with_range
        if self.streams:
            self._rngs = (rng if rng is not None else np.random.default_rng(0)).spawn(self.streams)
        self.start(x0)

    def start(self, x0: np.ndarray) -> None:
        """Initialise per-run state (nothing by default)."""

    def table(self) -> np.ndarray:
        """The neighbour table; refuses a sensor that was never reset."""
        if self._table is None:
            raise RuntimeError(f"{type(self).__name__}.measure called before reset")
        return self._table
