"""The kinematic unicycle (eq. 15) as a plant: the exact arc under a held command."""

from __future__ import annotations

from typing import Any

import numpy as np

from circform.dynamics.unicycle import arc_step
from circform.plants.base import PlantStep
from circform.registry import take_params


class KinematicUnicycle:
    """Robots that drive exactly the commanded arc: ``[plant] kind = "kinematic"`` (default).

    Each step moves every robot along the circular arc of radius ``v/omega``
    (:func:`circform.dynamics.arc_step`); the odometry is the command itself; nothing collides.
    """

    stateless_kinematic = True

    def __init__(self) -> None:
        self._x: np.ndarray | None = None

    @classmethod
    def from_config(cls, params: dict[str, Any], ctx: Any) -> KinematicUnicycle:
        take_params(params, "plant", "kinematic", ())
        return cls()

    def reset(self, x0: np.ndarray, *, rng: np.random.Generator | None = None) -> None:
        self._x = np.array(x0, dtype=np.float64)

    def step(self, command: np.ndarray, dt: float) -> PlantStep:
        if self._x is None:
            raise RuntimeError("KinematicUnicycle.step called before reset")
        self._x = arc_step(self._x, command[..., 1], command[..., 0], dt)
        return PlantStep(self._x, command, None)

    def describe(self) -> dict:
        return {"kind": "kinematic"}
