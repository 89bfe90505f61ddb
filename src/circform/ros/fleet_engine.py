"""What moves the fleet simulator's robots: the run config's actuator and plant.

``circform ros launch CONFIG`` hands the fleet simulator the whole run config (parameter
``run_config``, JSON). The engine builds the config's ``[actuation]`` and ``[plant]`` from the
registries (:data:`circform.dynamics.ACTUATORS`, :data:`circform.plants.PLANTS`), so that the
fleet simulator drives the same robots as ``circform run``: the kinematic unicycle by default,
MuJoCo bodies on wheels with ``[plant] kind = "mujoco"``. Without a run config (``"{}"``, the node
started by hand) it is the kinematic unicycle under the node's own ``omega_max``.

Each step holds every robot's command (already zero for a robot whose command is stale), passes
it through the actuator (the differential drive's wheel limits) and advances the plant by ``dt``.
It returns the poses (ground truth, what ``/<robot>/odom`` carries), the robot's own odometry
(the twist in that message: the wheel encoders for a plant with wheels) and the contacts.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from circform.config import RunConfig
from circform.dynamics import OmegaLimit
from circform.errors import ConfigError
from circform.plants import KinematicUnicycle


class FleetEngine:
    """An actuator and a plant stepping one fleet (``B = 1``) of ``N`` robots.

    Args:
        x0: ``(1, N, 3)`` initial poses.
        dt: simulation step, s.
        run_config: the run config as a JSON string (``RunConfig.to_dict()``), or ``"{}"``
            (the fleet simulator's default) for the kinematic unicycle limited to ``omega_max``.
        omega_max: turn-rate limit without a run config, rad/s.
    """

    def __init__(
        self, x0: np.ndarray, dt: float, *, run_config: str = "{}", omega_max: float = np.inf
    ) -> None:
        try:
            raw = json.loads(run_config)
        except json.JSONDecodeError as exc:
            raise ConfigError("run_config", run_config[:40], f"is not JSON ({exc})") from None
        if not isinstance(raw, dict):
            raise ConfigError("run_config", run_config[:40], "expected a JSON object")
        if raw:
            cfg = RunConfig.from_dict(raw)
            if cfg.n != x0.shape[1]:
                raise ConfigError("run_config", f"robots.n = {cfg.n}", f"{x0.shape[1]} robots")
            self.actuator, self.plant = cfg.make_actuator(), cfg.make_plant()
        else:
            self.actuator, self.plant = OmegaLimit(omega_max), KinematicUnicycle()
        self.kind = self.plant.describe()["kind"]
        self.dt = dt
        self.plant.reset(np.array(x0, dtype=float), rng=np.random.default_rng(0))
        self.x = np.array(x0, dtype=float)
        self.odometry = np.zeros((*self.x.shape[:2], 2))

    def step(self, v: np.ndarray, omega: np.ndarray) -> np.ndarray | None:
        """Advance by ``dt`` under the held ``(v, omega)`` ``(N,)`` each; returns the step's
        contact rows (``trial, i, j, impulse``) or None."""
        v_act, omega_act = self.actuator.apply(np.asarray(v, dtype=float)[None], omega[None])
        command = np.stack([np.broadcast_to(v_act, omega_act.shape), omega_act], axis=-1)
        step = self.plant.step(command, self.dt)
        self.x, self.odometry = step.x, step.odometry
        return step.contacts

    def describe(self) -> dict[str, Any]:
        return {"plant": self.plant.describe(), "actuation": self.actuator.describe()}
