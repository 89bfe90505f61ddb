"""A direct bearing sensor (an on-board camera): true bearing plus noise, limited view, dropouts.

For every neighbour slot of the graph, robot ``i`` measures::

    beta_ij_measured = wrap(beta_ij + n),   n ~ N(0, sigma_beta^2)        (eq. 16 plus noise)

when ``j`` is visible (:mod:`circform.sensing.visibility`: inside the field of view, within the
maximum range) and the measurement is not dropped (each slot independently with probability
``dropout`` at every measurement). The neighbour set is therefore state-dependent and directed.
Ranges, where the law needs them (eq. 21), get Gaussian noise of ``range_noise_m`` too.

Visibility is decided on the true geometry (the camera sees the robot or not); the noise is then
added to what it sees. All random draws come from children of the generator given to ``reset``.
"""

from __future__ import annotations

import math

import numpy as np

from circform.angles import wrap
from circform.errors import require_positive
from circform.sensing.base import Measurements, relative_geometry
from circform.sensing.slot import SlotSensor
from circform.sensing.visibility import (
    FULL_CIRCLE_DEG,
    check_fov_deg,
    check_max_range,
    check_probability,
    dropout_mask,
    visible_mask,
)


class BearingSensor(SlotSensor):
    """Noisy bearings of the neighbours robot ``i`` can see.

    Args:
        noise_deg: standard deviation of the bearing noise, degrees.
        fov_deg: full opening angle of the field of view, degrees (360: omnidirectional).
        max_range_m: largest range at which a neighbour is seen, metres (inf: unlimited).
        dropout: probability that a visible neighbour's measurement is lost, per measurement.
        range_noise_m: standard deviation of the range noise, metres (ranges of law 21 only).

    With no noise and no dropout the sensor is a pure function of the state (``stateless``) and
    may also run under the RK4 integrator; with all defaults it equals the ideal sensor.
    """

    streams = 3  # bearing noise, dropout, range noise

    def __init__(
        self,
        *,
        noise_deg: float = 0.0,
        fov_deg: float = FULL_CIRCLE_DEG,
        max_range_m: float = math.inf,
        dropout: float = 0.0,
        range_noise_m: float = 0.0,
    ) -> None:
        self.noise_deg = require_positive("sensing.noise_deg", noise_deg, allow_zero=True)
        self.fov_deg = check_fov_deg("sensing.fov_deg", fov_deg)
        self.max_range_m = check_max_range("sensing.max_range_m", max_range_m)
        self.dropout = check_probability("sensing.dropout", dropout)
        self.range_noise_m = require_positive(
            "sensing.range_noise_m", range_noise_m, allow_zero=True
        )
        super().__init__()
        self.stateless = self.noise_deg == 0 and self.dropout == 0 and self.range_noise_m == 0

    def measure(self, t: float, x: np.ndarray, u_applied: np.ndarray | None = None) -> Measurements:
        table = self.table()
        noise_rng, drop_rng, range_rng = self._rngs
        bearing, dist, valid, coincident = relative_geometry(x, table)
        seen = visible_mask(
            bearing, dist, valid, fov_deg=self.fov_deg, max_range_m=self.max_range_m
        )
        seen &= dropout_mask(drop_rng, seen.shape, self.dropout)
        if self.noise_deg > 0:
            noise = noise_rng.normal(0.0, math.radians(self.noise_deg), size=bearing.shape)
            bearing = wrap(bearing + noise)
        bearing = np.where(seen, bearing, 0.0)
        rho = None
        if self._with_range:
            if self.range_noise_m > 0:
                dist = np.abs(dist + range_rng.normal(0.0, self.range_noise_m, size=dist.shape))
            rho = np.where(seen, dist, np.inf)
        return Measurements(bearing, seen, rho, table, coincident)

    def describe(self) -> dict:
        return {
            "kind": "bearing",
            "noise_deg": self.noise_deg,
            "fov_deg": self.fov_deg,
            "max_range_m": self.max_range_m if math.isfinite(self.max_range_m) else None,
            "dropout": self.dropout,
            "range_noise_m": self.range_noise_m,
        }
