"""MuJoCo plant: robots with bodies, wheels that slip, motors with limited torque, collisions.

The simulation loop hands the plant each robot's held command ``(v, omega)`` (after the
differential-drive actuator's limits) and the control period ``dt``. The plant turns it into
wheel-speed setpoints by the drive mapping (:func:`circform.dynamics.actuation.wheel_speeds`)::

    w_left = (v - omega b/2) / r,      w_right = (v + omega b/2) / r

and steps the physics ``dt / timestep_s`` times. Each wheel's velocity servo applies
``clip(kv (w_set - w), -tau_max, tau_max)`` against its drive friction; the floor's friction
pushes the robot. What comes back:

- **poses** ``(px, py, theta)`` of each robot's axle midpoint, read from its free body;
- **odometry** ``(v, omega)`` from the wheel encoders: each wheel joint's angle change over the
  step divided by ``dt``, mapped back by the drive's inverse. A wheel that slips turns without
  moving the robot, so odometry then differs from the true motion (the EKF sees it);
- **contacts**: every chassis-chassis contact during the step, one row per trial and pair with
  the normal impulse summed over the physics steps (N s).

A batch of ``B`` trials is ``B`` separate ``MjData`` of one ``MjModel`` of ``N`` robots, stepped on
``threads`` worker threads (MuJoCo releases the GIL inside ``mj_step``). The physics of one
trial does not depend on the others or on the thread count: same inputs, same bits.

Contacts are read at every physics step, but only where they can happen: a trial whose robots
are all farther apart than they can close in one control period is stepped in one call, and its
state is saved first; if two chassis end that period within :data:`NEAR_MARGIN_M` of each other
it is rewound and stepped again one physics step at a time. Both paths give the same bits.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from circform.angles import wrap
from circform.dynamics.actuation import body_speeds, wheel_speeds
from circform.errors import ConfigError, StateError
from circform.plants.base import STEP_CONTACT_DTYPE, PlantStep
from circform.plants.mujoco_model import (
    MujocoSettings,
    RobotBody,
    body_from_sections,
    build_model,
    import_mujoco,
    settings_from_params,
)

NEAR_MARGIN_M = 0.02
"""Extra gap (m) below which two chassis are stepped with contact recording."""


class MujocoPlant:
    """``N`` differential-drive robots in MuJoCo (see the module docstring).

    Args:
        body: the robot (:class:`~circform.plants.mujoco_model.RobotBody`).
        settings: the simulator's parameters
            (:class:`~circform.plants.mujoco_model.MujocoSettings`).
    """

    stateless_kinematic = False

    def __init__(self, body: RobotBody, settings: MujocoSettings | None = None) -> None:
        if not isinstance(body, RobotBody):
            raise ConfigError("body", type(body).__name__, "expected a RobotBody")
        self.body = body
        self.settings = settings if settings is not None else MujocoSettings()
        if not isinstance(self.settings, MujocoSettings):
            raise ConfigError("settings", type(settings).__name__, "expected MujocoSettings")
        self.mujoco = import_mujoco()
        self.model: Any = None
        self._datas: list[Any] = []
        self._pool: ThreadPoolExecutor | None = None
        self.t = 0.0

    # -- construction from a run config ---------------------------------------------------

    @classmethod
    def from_config(cls, params: dict[str, Any], ctx: Any) -> MujocoPlant:
        """Build from ``[plant]`` (``params`` without ``kind``) and the run config ``ctx``.

        The robot comes from ``[body]`` and the drive from ``[actuation]`` (a differential
        drive); the torque limit must hold the fastest wheel speed the drive can command.
        """
        data = ctx.data
        settings = settings_from_params(dict(params))
        body = body_from_sections(data.get("body") or {}, data["actuation"])
        sim = data["sim"]
        check_timestep(settings.timestep_s, sim["control_dt"] or sim["dt"], "sim.control_dt")
        check_timestep(settings.timestep_s, sim["dt"], "sim.dt")
        speed, why = fastest_wheel_speed(data, body)
        settings.check_holds(speed, why=why)
        return cls(body, settings)

    def describe(self) -> dict[str, Any]:
        return {**self.settings.describe(), "body": self.body.describe()}

    # -- the seam ---------------------------------------------------------------------------

    def reset(self, x0: np.ndarray, *, rng: np.random.Generator | None = None) -> None:
        """Place ``B`` fleets at the poses ``x0`` ``(B, N, 3)``, wheels on the floor, at rest.

        The physics is deterministic and draws nothing from ``rng``.
        """
        mj = self.mujoco
        x0 = np.asarray(x0, dtype=float)
        if x0.ndim != 3 or x0.shape[-1] != 3 or not np.all(np.isfinite(x0)):
            raise StateError(f"x0: expected finite (B, N, 3) poses; got shape {x0.shape}")
        batch, n = x0.shape[:2]
        if self.model is None or self.n != n:
            self._build(n)
        self._datas = [mj.MjData(self.model) for _ in range(batch)]
        r = self.body.wheel_radius_m
        for b, d in enumerate(self._datas):
            for i in range(n):
                adr = self._free_qpos[i]
                px, py, th = x0[b, i]
                d.qpos[adr : adr + 7] = (px, py, r, math.cos(th / 2), 0.0, 0.0, math.sin(th / 2))
            mj.mj_forward(self.model, d)
        self._angles = self._wheel_angles()
        self.t = 0.0
        self._state = np.empty((batch, self._state_size))

    def step(self, command: np.ndarray, dt: float) -> PlantStep:
        """Hold ``command`` ``(B, N, 2)`` ``[v, omega]`` for ``dt`` seconds (see module doc)."""
        if not self._datas:
            raise RuntimeError("MujocoPlant.step called before reset")
        substeps = check_timestep(self.settings.timestep_s, dt, "dt")
        command = np.asarray(command, dtype=float)
        batch, n = len(self._datas), self.n
        if command.shape != (batch, n, 2):
            raise StateError(f"command: got shape {command.shape}; expected {(batch, n, 2)}")
        if not np.all(np.isfinite(command)):
            raise StateError("command: every [v, omega] must be finite")
        w_left, w_right = wheel_speeds(
            command[..., 0], command[..., 1], self.body.wheel_base_m, self.body.wheel_radius_m
        )
        ctrl = np.stack([w_left, w_right], axis=-1).reshape(batch, 2 * n)
        rim = np.maximum(np.abs(w_left), np.abs(w_right)) * self.body.wheel_radius_m
        near = self._near(rim, dt)
        rows = self._map(lambda b: self._advance(b, ctrl[b], substeps, bool(near[b])), batch)
        self._check_stable()
        x = self.poses()
        # a trial stepped in one call whose chassis ended up close: rewind, step with contacts
        missed = [b for b in range(batch) if not near[b] and self._gaps(x[b]).min() < NEAR_MARGIN_M]
        for b in missed:
            self.mujoco.mj_setState(self.model, self._datas[b], self._state[b], self._spec)
            rows[b] = self._advance(b, ctrl[b], substeps, True)
        angles = self._wheel_angles()
        rates = (angles - self._angles) / dt
        self._angles = angles
        v, omega = body_speeds(
            rates[..., 0], rates[..., 1], self.body.wheel_base_m, self.body.wheel_radius_m
        )
        self.t += substeps * self.settings.timestep_s
        found = [r for r in rows if r]
        contacts = (
            np.array([row for part in found for row in part], dtype=STEP_CONTACT_DTYPE)
            if found
            else None
        )
        return PlantStep(x=x, odometry=np.stack([v, omega], axis=-1), contacts=contacts)

    def _check_stable(self) -> None:
        """MuJoCo resets a simulation whose accelerations blow up; refuse to go on silently."""
        bad = self.mujoco.mjtWarning.mjWARN_BADQACC
        for b, d in enumerate(self._datas):
            if d.warning[bad].number > 0:
                raise StateError(
                    f"trial {b}: the MuJoCo simulation went unstable near t = {self.t:.6g} s; "
                    "lower plant.timestep_s, raise plant.contact_timeconst_s or soften "
                    "plant.motor_gain_nms"
                )

    # -- state read-out ----------------------------------------------------------------------

    @property
    def n(self) -> int:
        return len(self._free_qpos)

    @property
    def datas(self) -> list[Any]:
        """The ``MjData`` of each trial (read them; writing them changes the run)."""
        return self._datas

    def poses(self) -> np.ndarray:
        """``(B, N, 3)`` planar poses of the robots now, theta wrapped."""
        q = np.stack([d.qpos[self._pose_index] for d in self._datas])  # (B, N, 6)
        w, qx, qy, qz = q[..., 2], q[..., 3], q[..., 4], q[..., 5]
        yaw = np.arctan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        return np.stack([q[..., 0], q[..., 1], wrap(yaw)], axis=-1)

    def tilt(self) -> np.ndarray:
        """``(B, N)`` angle (rad) between each chassis's up axis and the vertical."""
        q = np.stack([d.qpos[self._pose_index] for d in self._datas])
        qx, qy = q[..., 3], q[..., 4]
        return np.arccos(np.clip(1 - 2 * (qx * qx + qy * qy), -1.0, 1.0))

    # -- internals -----------------------------------------------------------------------------

    def _build(self, n: int) -> None:
        mj = self.mujoco
        self.model = build_model(n, self.body, self.settings)
        m = self.model
        joint = lambda name: mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, name)  # noqa: E731
        geom = lambda name: mj.mj_name2id(m, mj.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
        self._free_qpos = np.array([m.jnt_qposadr[joint(f"robot{i}")] for i in range(n)])
        self._free_dof = np.array([m.jnt_dofadr[joint(f"robot{i}")] for i in range(n)])
        self._pose_index = self._free_qpos[:, None] + np.array([0, 1, 3, 4, 5, 6])
        self._wheel_qpos = np.array(
            [
                [m.jnt_qposadr[joint(f"robot{i}_wheel_{side}")] for side in ("left", "right")]
                for i in range(n)
            ]
        )
        self._robot_of_geom = np.full(m.ngeom, -1, dtype=np.int64)
        for i in range(n):
            self._robot_of_geom[geom(f"robot{i}_chassis")] = i
        self._spec = mj.mjtState.mjSTATE_INTEGRATION
        self._state_size = mj.mj_stateSize(m, self._spec)
        self._force = np.zeros(6)

    def _wheel_angles(self) -> np.ndarray:
        return np.stack([d.qpos[self._wheel_qpos] for d in self._datas])  # (B, N, 2)

    def _gaps(self, pose: np.ndarray) -> np.ndarray:
        """``(N, N)`` distances between chassis surfaces (inf on the diagonal)."""
        xy = pose[:, :2]
        dist = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
        np.fill_diagonal(dist, np.inf)
        return dist - 2 * self.body.footprint_radius_m

    def _near(self, rim: np.ndarray, dt: float) -> np.ndarray:
        """``(B,)`` True where two chassis may touch within ``dt``."""
        x = self.poses()
        speed = np.stack(
            [np.hypot(d.qvel[self._free_dof], d.qvel[self._free_dof + 1]) for d in self._datas]
        )
        reach = np.maximum(speed, rim) * dt  # (B, N): neither goes faster than now or its wheels
        near = np.empty(len(self._datas), dtype=bool)
        for b in range(len(self._datas)):
            slack = self._gaps(x[b]) - reach[b][:, None] - reach[b][None, :]
            near[b] = slack.min() < NEAR_MARGIN_M
        return near

    def _advance(self, b: int, ctrl: np.ndarray, substeps: int, near: bool) -> list[tuple]:
        """Step trial ``b`` for ``substeps`` physics steps; its chassis contacts if ``near``."""
        mj, m, d = self.mujoco, self.model, self._datas[b]
        d.ctrl[:] = ctrl
        if not near:
            mj.mj_getState(m, d, self._state[b], self._spec)
            mj.mj_step(m, d, nstep=substeps)
            return []
        impulse: dict[tuple[int, int], float] = {}
        h = self.settings.timestep_s
        force = np.zeros(6)
        owner = self._robot_of_geom
        for _ in range(substeps):
            mj.mj_step(m, d)
            if d.ncon == 0:
                continue
            pair = owner[d.contact.geom]  # (ncon, 2): the contacts used by the step just taken
            for k in np.flatnonzero((pair[:, 0] >= 0) & (pair[:, 1] >= 0)):
                mj.mj_contactForce(m, d, int(k), force)
                if force[0] > 0:
                    i, j = sorted((int(pair[k, 0]), int(pair[k, 1])))
                    impulse[i, j] = impulse.get((i, j), 0.0) + force[0] * h
        return [(b, i, j, value) for (i, j), value in sorted(impulse.items())]

    def _map(self, fn: Any, batch: int) -> list:
        threads = self.settings.threads or (os.cpu_count() or 1)
        threads = min(threads, batch)
        if threads <= 1:
            return [fn(b) for b in range(batch)]
        if self._pool is None or self._pool._max_workers != threads:
            if self._pool is not None:
                self._pool.shutdown()
            self._pool = ThreadPoolExecutor(threads, thread_name_prefix="circform-mujoco")
        chunks = np.array_split(np.arange(batch), threads)
        parts = self._pool.map(lambda idx: [fn(int(b)) for b in idx], chunks)
        return [row for part in parts for row in part]

    def close(self) -> None:
        """Stop the worker threads (also done when the plant is garbage-collected)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __del__(self) -> None:
        pool = getattr(self, "_pool", None)
        if pool is not None:
            pool.shutdown(wait=False)


def check_timestep(timestep: float, dt: float, field: str) -> int:
    """The number of physics steps in ``dt``; ``dt`` must be a whole multiple of ``timestep``."""
    steps = round(dt / timestep)
    if steps < 1 or abs(steps * timestep - dt) > 1e-9 * max(dt, timestep):
        raise ConfigError(field, dt, f"must be a whole multiple of plant.timestep_s = {timestep} s")
    return steps


def fastest_wheel_speed(data: dict[str, Any], body: RobotBody) -> tuple[float, str]:
    """The largest wheel speed (rad/s) the config's drive can command, and why."""
    act, robots = data["actuation"], data["robots"]
    w_max = act.get("wheel_speed_max_radps")
    if w_max is not None and math.isfinite(w_max):
        return float(w_max), "actuation.wheel_speed_max_radps"
    omega = robots.get("omega_max") or 0.0
    speed = (robots["v"] + 0.5 * body.wheel_base_m * omega) / body.wheel_radius_m
    return speed, "robots.v and robots.omega_max at the wheel"
