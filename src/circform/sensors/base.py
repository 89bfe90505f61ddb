"""The shell shared by the issue-4 sensing models: neighbour table, ranges, seeded streams."""

from __future__ import annotations

import numpy as np

from circform.graphs import Graph


class SlotSensor:
    """Base of sensing models that measure the graph's neighbour slots.

    ``reset`` keeps the graph's neighbour table and whether ranges are wanted, and spawns
    :attr:`streams` child generators from the generator it is given, one per purpose (so that,
    e.g., turning dropout on leaves the noise draws unchanged). Subclasses set ``streams`` and
    may override :meth:`start` to initialise their state from ``x0``.
    """

    streams = 0
    stateless = False

    def __init__(self) -> None:
        self._table: np.ndarray | None = None
        self._with_range = False
        self._rngs: list[np.random.Generator] = []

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
        self._rngs = (rng if rng is not None else np.random.default_rng(0)).spawn(self.streams)
        self.start(x0)

    def start(self, x0: np.ndarray) -> None:
        """Initialise per-run state (nothing by default)."""

    def table(self) -> np.ndarray:
        """The neighbour table; refuses a sensor that was never reset."""
        if self._table is None:
            raise RuntimeError(f"{type(self).__name__}.measure called before reset")
        return self._table
