"""The plant seam: what moves the robots between two control updates.

The loop (:mod:`circform.sim.reference`) owns time, sensing, the law, actuation and recording; a
plant only advances the robots under the held command, as diffrax's solvers only ``step``:

- ``reset(x0, rng=...)``: start from the poses ``x0`` ``(B, N, 3)``;
- ``step(command, dt) -> PlantStep``: hold ``command`` ``(B, N, 2)`` (``[v, omega]`` after
  actuation) for ``dt`` seconds; report the poses, the robot's own odometry over the step and the
  contacts it met;
- ``describe() -> dict``: a JSON-able record that ``[plant]`` rebuilds.

Only the kinematic unicycle is ``stateless_kinematic``: the compiled path and the continuous
``rk4`` integrator may replace it by its closed form; every other plant runs through the
reference loop, with every sensor and actuator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

STEP_CONTACT_DTYPE = np.dtype(
    [("trial", np.int64), ("i", np.int64), ("j", np.int64), ("impulse", np.float64)]
)
"""Rows of :attr:`PlantStep.contacts`: robots ``i < j`` of trial ``trial`` touched, with the
normal impulse exchanged in the step (N s)."""

CONTACT_DTYPE = np.dtype(
    [
        ("t", np.float64),
        ("trial", np.int64),
        ("i", np.int64),
        ("j", np.int64),
        ("impulse", np.float64),
    ]
)
"""Rows of :attr:`circform.trajectory.Trajectory.contacts`: a step's contacts with the time its
step ended (s)."""


@dataclass(frozen=True, eq=False)
class PlantStep:
    """What a plant reports after one step.

    Attributes:
        x: ``(B, N, 3)`` poses after the step, theta wrapped to (-pi, pi].
        odometry: ``(B, N, 2)`` ``[v, omega]`` the robot's own odometry measured over the step.
        contacts: rows of :data:`STEP_CONTACT_DTYPE` in this step, or None (no contact model).
    """

    x: np.ndarray
    odometry: np.ndarray
    contacts: np.ndarray | None = None


class Plant(Protocol):
    """What the reference loop drives (see the module docstring)."""

    stateless_kinematic: bool
    """True only for the kinematic unicycle (the compiled path may take it)."""

    def reset(self, x0: np.ndarray, *, rng: np.random.Generator) -> None: ...

    def step(self, command: np.ndarray, dt: float) -> PlantStep: ...

    def describe(self) -> dict: ...


def no_contacts() -> np.ndarray:
    """An empty array of :data:`CONTACT_DTYPE`."""
    return np.zeros(0, dtype=CONTACT_DTYPE)
