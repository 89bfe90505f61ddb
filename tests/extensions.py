"""A user's own law, sensor, plant and graph kind, named by ``"tests.extensions:..."``.

Nothing here is registered: the tests (and docs/EXTENDING.md) reach each class by its
``"module:attr"`` string, as a user's package would be.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from circform.dynamics import arc_step
from circform.graphs import Graph, from_edges
from circform.plants import STEP_CONTACT_DTYPE, PlantStep
from circform.sensing import Measurements, SlotSensor, relative_geometry


@dataclass(frozen=True)
class SineLaw:
    """``omega_i = omega0 - sgn(omega0) gain sum_j sin(beta_ij / 2)^2``, a made-up law.

    Its constructor's keyword arguments (``omega0``, ``gain``) are its ``[law]`` keys.
    """

    omega0: float
    gain: float = 0.1
    needs_range = False

    def omega(
        self, bearing: np.ndarray, valid: np.ndarray, range: np.ndarray | None = None
    ) -> np.ndarray:
        terms = np.where(valid, np.sin(bearing / 2) ** 2, 0.0).sum(axis=-1)
        return self.omega0 - np.sign(self.omega0) * self.gain * terms

    def __call__(self, meas: Measurements) -> np.ndarray:
        return self.omega(meas.bearing, meas.valid)

    def describe(self) -> dict:
        return {"kind": "tests.extensions:SineLaw", "omega0": self.omega0, "gain": self.gain}


class QuantizedBearingSensor(SlotSensor):
    """True bearings rounded to a grid of ``step_deg`` degrees (a coarse camera)."""

    stateless = True

    def __init__(self, *, step_deg: float = 5.0) -> None:
        super().__init__()
        if not step_deg > 0:
            from circform.errors import ConfigError

            raise ConfigError("sensing.step_deg", step_deg, "must be > 0 degrees")
        self.step_deg = float(step_deg)

    def measure(self, t: float, x: np.ndarray, u_applied: np.ndarray | None = None) -> Measurements:
        table = self.table()
        bearing, dist, valid, coincident = relative_geometry(x, table)
        step = np.radians(self.step_deg)
        bearing = np.where(valid, np.round(bearing / step) * step, 0.0)
        return Measurements(bearing, valid, dist if self._with_range else None, table, coincident)

    def describe(self) -> dict:
        return {"kind": "tests.extensions:QuantizedBearingSensor", "step_deg": self.step_deg}


class BumperPlant:
    """The exact arc, slowed by a rolling ``slip`` factor, reporting pairs closer than ``bumper_m``.

    ``stateless_kinematic`` is False, so every run goes through the reference loop.
    """

    stateless_kinematic = False

    def __init__(self, slip: float = 0.0, bumper_m: float = 0.0) -> None:
        self.slip = float(slip)
        self.bumper_m = float(bumper_m)
        self._x: np.ndarray | None = None

    def reset(self, x0: np.ndarray, *, rng: np.random.Generator) -> None:
        self._x = np.array(x0, dtype=float)

    def step(self, command: np.ndarray, dt: float) -> PlantStep:
        assert self._x is not None
        v = command[..., 0] * (1.0 - self.slip)
        self._x = arc_step(self._x, command[..., 1], v, dt)
        odometry = np.stack([v, command[..., 1]], axis=-1)
        xy = self._x[..., :2]
        d = np.linalg.norm(xy[:, :, None] - xy[:, None], axis=-1)
        b, i, j = np.nonzero(np.triu(d < self.bumper_m, k=1))
        rows = np.zeros(len(b), dtype=STEP_CONTACT_DTYPE)
        rows["trial"], rows["i"], rows["j"], rows["impulse"] = b, i, j, 1.0
        return PlantStep(self._x, odometry, rows)

    def describe(self) -> dict:
        return {
            "kind": "tests.extensions:BumperPlant",
            "slip": self.slip,
            "bumper_m": self.bumper_m,
        }


class StarGraph:
    """``[graph] kind = "tests.extensions:StarGraph"``: robot ``hub`` sees all, all see it."""

    @staticmethod
    def from_config(params: dict[str, Any], ctx: Any) -> Graph:
        from circform.registry import take_params

        p = take_params(params, "graph", "star", ("hub",))
        hub = p.get("hub", 0)
        return from_edges(ctx.n, [(hub, j) for j in range(ctx.n) if j != hub])
