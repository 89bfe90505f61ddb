"""Measurement delay, for any sensing model.

:class:`DelayedSensor` wraps a sensor: at every call the inner sensor measures the present (so a
stateful inner model, e.g. the EKF, keeps receiving its odometry), and the law is handed the newest
measurement taken at least ``delay_s`` seconds ago::

    meas_used(t) = meas(t'),   t' = max{ t_k <= t - delay }

with ``t_k`` the times of the sensor calls (the control updates), so the effective delay is
``delay_s`` rounded up to a whole number of control periods. Before the first measurement is that
old, robot ``i`` sees nobody (every slot invalid) and turns at ``omega0``.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from circform.errors import require_positive
from circform.graphs import Graph
from circform.sensing.base import Measurements, Sensor

TIME_TOL = 1e-9
"""Slack (s) when comparing a measurement's age with the delay."""


class DelayedSensor:
    """``inner``'s measurements, ``delay_s`` seconds late.

    Args:
        inner: any sensing model.
        delay_s: delay in seconds (``0`` passes the inner measurements through unchanged).
    """

    def __init__(self, inner: Sensor, delay_s: float) -> None:
        self.inner = inner
        self.delay_s = require_positive("sensing.delay_s", delay_s, allow_zero=True)
        self.stateless = bool(getattr(inner, "stateless", False)) and self.delay_s == 0
        self.records_identities = bool(getattr(inner, "records_identities", False))
        self._buffer: deque[tuple[float, Measurements]] = deque()

    def reset(
        self,
        x0: np.ndarray,
        graph: Graph,
        rng: np.random.Generator | None = None,
        *,
        with_range: bool,
    ) -> None:
        self.inner.reset(x0, graph, rng, with_range=with_range)
        self._buffer.clear()

    def measure(self, t: float, x: np.ndarray, u_applied: np.ndarray | None = None) -> Measurements:
        now = self.inner.measure(t, x, u_applied)
        if self.delay_s == 0:
            return now
        self._buffer.append((t, now))
        cutoff = t - self.delay_s + TIME_TOL
        while len(self._buffer) > 1 and self._buffer[1][0] <= cutoff:
            self._buffer.popleft()
        t_old, old = self._buffer[0]
        if t_old <= cutoff:
            return old
        return nothing_seen(now)

    def describe(self) -> dict:
        describe = getattr(self.inner, "describe", None)
        out = dict(describe() if describe else {"kind": type(self.inner).__name__})
        out["delay_s"] = self.delay_s
        return out


def with_delay(sensor: Sensor, delay_s: float) -> Sensor:
    """``sensor`` itself when ``delay_s`` is 0, else a :class:`DelayedSensor` around it."""
    return sensor if delay_s == 0 else DelayedSensor(sensor, delay_s)


def nothing_seen(like: Measurements) -> Measurements:
    """A measurement with every slot invalid, shaped like ``like``."""
    bearing = np.zeros_like(like.bearing)
    rho = None if like.range is None else np.full_like(like.range, np.inf)
    coincident = None if like.coincident is None else np.zeros_like(like.coincident)
    mislabeled = None if like.mislabeled is None else np.zeros_like(like.mislabeled)
    return Measurements(
        bearing, np.zeros_like(like.valid), rho, like.neighbors, coincident, mislabeled
    )
