"""The MuJoCo model of a fleet of differential-drive robots, built from a robot profile.

Each robot is one free body whose frame sits at the midpoint of its wheel axle, at axle height
(x forward, y to the left, z up), so the body's planar pose is the unicycle's ``(px, py, theta)``:

- **chassis**: a vertical cylinder of the profile's footprint radius, from the ground clearance
  up to the robot's height. It is the only geometry that touches other robots; it never touches
  the floor. Its mass and inertia are the chassis's (a solid box of ``length x width x height``
  unless ``inertia_kgm2`` is given), its centre of mass at the box's centre.
- **two driven wheels** of the drive's radius, ``wheel_base_m`` apart, each on a hinge joint about
  the body's y axis with viscous damping and Coulomb friction (the gearbox), driven by a
  velocity servo: torque ``kv (w_set - w)``, clipped to the motor's torque limit. The wheels are
  spheres, so each touches the floor at one point, with the floor's Coulomb friction (a thin tyre
  is drawn in their place).
- **two passive casters**: frictionless spheres (one contact dimension). With the centre of mass
  behind the axle (``com_offset_m < 0``) the robot rests on its wheels and the rear caster, a
  statically determinate tripod; the front caster sits :data:`FRONT_CASTER_GAP_M` above the
  floor and catches the body when braking tips it forward.

Robots touch the floor with their wheels and casters and each other with their chassis (bit 1:
floor with wheels and casters; bit 2: chassis with chassis). The floor is a plane.

Two objects describe a model: :class:`RobotBody` (the robot, from the profile's ``[body]`` and
``[actuation]`` sections) and :class:`MujocoSettings` (the simulator, from ``[plant]``). Both
validate themselves; every error names the config field.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass
from typing import Any

from circform.errors import ConfigError, require_finite, require_positive
from circform.registry import take_params

GRAVITY = 9.81
"""m/s^2."""

FRONT_CASTER_GAP_M = 0.003
"""Height of the front caster above a level floor, m (it touches only when the robot pitches)."""

WHEEL_WIDTH_M = 0.02
"""Width of the drawn tyre, m. The wheel touches the floor as a sphere of the wheel's radius (one
contact point, rolling exactly); the tyre is what the renderer draws."""

INTEGRATORS = ("implicitfast", "implicit", "Euler", "RK4")
"""MuJoCo integrators a plant may use (``implicitfast`` treats the servos' damping implicitly)."""


def _positive(field_name: str, value: Any, *, allow_zero: bool = False) -> float:
    if isinstance(value, bool):
        raise ConfigError(field_name, value, "expected a number")
    return require_positive(field_name, value, allow_zero=allow_zero)


@dataclass(frozen=True)
class RobotBody:
    """The physical robot (see docs/ROBOTS.md for the Scarab's values and their sources).

    Attributes:
        mass_kg: total mass, wheels included, kg.
        length_m, width_m, height_m: the chassis box (x, y, z), metres.
        footprint_radius_m: radius of the circle that holds the footprint (the collision body).
        wheel_radius_m: driven wheel radius, metres.
        wheel_base_m: distance between the wheel contact points, metres.
        wheel_mass_kg: mass of one driven wheel, kg (part of ``mass_kg``).
        caster_radius_m: radius of the two ball casters, metres.
        ground_clearance_m: height of the chassis's underside above the floor, metres.
        com_offset_m: forward position of the chassis's centre of mass from the axle, metres
            (negative: behind it, over the rear caster, which then carries part of the weight).
        inertia_kgm2: chassis principal moments ``(Ixx, Iyy, Izz)`` about its centre of mass,
            kg m^2, or None for a solid box of the chassis's mass.
    """

    mass_kg: float
    length_m: float
    width_m: float
    height_m: float
    footprint_radius_m: float
    wheel_radius_m: float
    wheel_base_m: float
    wheel_mass_kg: float = 0.25
    caster_radius_m: float = 0.015
    ground_clearance_m: float = 0.03
    com_offset_m: float = -0.01
    inertia_kgm2: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        for name in (
            "mass_kg",
            "length_m",
            "width_m",
            "height_m",
            "footprint_radius_m",
            "wheel_radius_m",
            "wheel_base_m",
            "caster_radius_m",
            "ground_clearance_m",
        ):
            object.__setattr__(self, name, _positive(f"body.{name}", getattr(self, name)))
        wheel = _positive("body.wheel_mass_kg", self.wheel_mass_kg, allow_zero=True)
        object.__setattr__(self, "wheel_mass_kg", wheel)
        if 2 * wheel >= self.mass_kg:
            raise ConfigError(
                "body.wheel_mass_kg",
                wheel,
                f"two wheels must weigh less than the robot (body.mass_kg = {self.mass_kg})",
            )
        if self.footprint_radius_m < 0.5 * self.wheel_base_m:
            raise ConfigError(
                "body.footprint_radius_m",
                self.footprint_radius_m,
                f"must hold the wheels: at least wheel_base_m / 2 = {0.5 * self.wheel_base_m}",
            )
        if self.height_m <= self.ground_clearance_m:
            raise ConfigError(
                "body.height_m", self.height_m, f"must exceed body.ground_clearance_m"
                f" = {self.ground_clearance_m}"
            )  # fmt: skip
        if self.caster_radius_m > self.ground_clearance_m:
            raise ConfigError(
                "body.caster_radius_m",
                self.caster_radius_m,
                f"the casters sit under the chassis: at most body.ground_clearance_m"
                f" = {self.ground_clearance_m}",
            )
        if 2 * self.caster_radius_m >= self.length_m:
            raise ConfigError(
                "body.caster_radius_m", self.caster_radius_m, "two casters must fit in length_m"
            )
        offset = require_finite("body.com_offset_m", self.com_offset_m)
        caster_x = 0.5 * self.length_m - self.caster_radius_m
        if offset > 0 or -offset >= caster_x:
            raise ConfigError(
                "body.com_offset_m",
                offset,
                f"must lie between the rear caster (-{caster_x:.4g} m) and the axle (0), so that"
                " the robot rests on its wheels and rear caster",
            )
        object.__setattr__(self, "com_offset_m", offset)
        if self.inertia_kgm2 is not None:
            moments = self.inertia_kgm2
            if not isinstance(moments, list | tuple) or len(moments) != 3:
                raise ConfigError("body.inertia_kgm2", moments, "expected [Ixx, Iyy, Izz]")
            values = tuple(_positive("body.inertia_kgm2", m) for m in moments)
            a, b, c = sorted(values)
            if a + b < c * (1 - 1e-12):
                raise ConfigError(
                    "body.inertia_kgm2", list(moments), "violates the triangle inequality"
                )
            object.__setattr__(self, "inertia_kgm2", values)

    @property
    def chassis_mass_kg(self) -> float:
        return self.mass_kg - 2 * self.wheel_mass_kg

    @property
    def chassis_inertia(self) -> tuple[float, float, float]:
        """Principal moments of the chassis about its centre of mass, kg m^2."""
        if self.inertia_kgm2 is not None:
            return self.inertia_kgm2
        m, lx, ly = self.chassis_mass_kg, self.length_m, self.width_m
        lz = self.height_m - self.ground_clearance_m
        return (m * (ly**2 + lz**2) / 12, m * (lx**2 + lz**2) / 12, m * (lx**2 + ly**2) / 12)

    def describe(self) -> dict[str, Any]:
        out = asdict(self)
        out["inertia_kgm2"] = list(self.chassis_inertia)
        return out


@dataclass(frozen=True)
class MujocoSettings:
    """The simulator's parameters (``[plant] kind = "mujoco"``); defaults are assumptions.

    Attributes:
        timestep_s: physics time step, s (the control period must be a whole multiple of it).
        floor_friction: Coulomb friction coefficient between wheel and floor.
        robot_friction: Coulomb friction coefficient between two chassis.
        motor_gain_nms: velocity-servo gain ``kv``, N m per rad/s of wheel-speed error.
        motor_torque_max_nm: torque limit of each wheel motor, N m (at the wheel).
        drive_damping_nms: viscous friction of each wheel's drive train, N m per rad/s.
        drive_friction_nm: Coulomb friction of each wheel's drive train, N m.
        drive_armature_kgm2: inertia of each drive train (motor rotor, gears) seen at the
            wheel, kg m^2 (MuJoCo's joint ``armature``).
        contact_timeconst_s: time constant of MuJoCo's soft contacts (``solref[0]``), s; at
            least twice ``timestep_s``.
        contact_dampratio: damping ratio of the soft contacts (``solref[1]``).
        integrator: MuJoCo integrator, one of :data:`INTEGRATORS`.
        noslip_iterations: iterations of MuJoCo's no-slip solver (0: off). MuJoCo's contacts
            are soft: a wheel under a sideways force creeps. The no-slip pass removes that creep
            (a robot then slips only where friction cannot hold it), at some cost per step.
        threads: worker threads that step the trials of a batch (0: one per core, at most B).
            Results do not depend on it.
    """

    timestep_s: float = 0.005
    floor_friction: float = 0.8
    robot_friction: float = 0.3
    motor_gain_nms: float = 5.0
    motor_torque_max_nm: float = 0.5
    drive_damping_nms: float = 0.005
    drive_friction_nm: float = 0.01
    drive_armature_kgm2: float = 0.002
    contact_timeconst_s: float = 0.01
    contact_dampratio: float = 1.0
    integrator: str = "implicitfast"
    noslip_iterations: int = 0
    threads: int = 0

    def __post_init__(self) -> None:
        for name in (
            "timestep_s",
            "floor_friction",
            "motor_gain_nms",
            "motor_torque_max_nm",
            "contact_timeconst_s",
            "contact_dampratio",
        ):
            object.__setattr__(self, name, _positive(f"plant.{name}", getattr(self, name)))
        for name in (
            "robot_friction",
            "drive_damping_nms",
            "drive_friction_nm",
            "drive_armature_kgm2",
        ):
            value = _positive(f"plant.{name}", getattr(self, name), allow_zero=True)
            object.__setattr__(self, name, value)
        if self.contact_timeconst_s < 2 * self.timestep_s:
            raise ConfigError(
                "plant.contact_timeconst_s",
                self.contact_timeconst_s,
                f"must be at least 2 x plant.timestep_s = {2 * self.timestep_s} (MuJoCo's soft"
                " contacts are unstable below that)",
            )
        if self.integrator not in INTEGRATORS:
            raise ConfigError(
                "plant.integrator", self.integrator, f"allowed: {', '.join(INTEGRATORS)}"
            )
        iterations = self.noslip_iterations
        if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 0:
            raise ConfigError("plant.noslip_iterations", iterations, "expected an integer >= 0")
        threads = self.threads
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
            raise ConfigError(
                "plant.threads", threads, "expected an integer >= 0 (0: one per core)"
            )

    def hold_torque_nm(self, wheel_speed: float) -> float:
        """Torque a wheel motor spends to keep turning at ``wheel_speed`` rad/s (drive friction)."""
        return self.drive_friction_nm + self.drive_damping_nms * abs(wheel_speed)

    def check_holds(self, wheel_speed: float, *, why: str) -> None:
        """Refuse a torque limit below what holding ``wheel_speed`` (rad/s) needs."""
        need = self.hold_torque_nm(wheel_speed)
        if self.motor_torque_max_nm <= need:
            raise ConfigError(
                "plant.motor_torque_max_nm",
                self.motor_torque_max_nm,
                f"must exceed the {need:.4g} N m a wheel needs to hold {wheel_speed:.4g} rad/s"
                f" ({why}) against drive_friction_nm + drive_damping_nms x speed",
            )

    def describe(self) -> dict[str, Any]:
        return {"kind": "mujoco", **asdict(self)}


def _num(value: float) -> str:
    return repr(float(value))


def _vec(*values: float) -> str:
    return " ".join(_num(v) for v in values)


def robot_mjcf(index: int, body: RobotBody, settings: MujocoSettings) -> str:
    """The ``<body>`` of robot ``index`` at the origin (its pose is set through its free joint)."""
    name = f"robot{index}"
    r = body.wheel_radius_m
    lz = body.height_m - body.ground_clearance_m
    chassis_z = body.ground_clearance_m + 0.5 * lz - r  # centre, relative to the axle
    caster_x = 0.5 * body.length_m - body.caster_radius_m
    caster_z = body.caster_radius_m - r
    wheel_inertia = 0.4 * body.wheel_mass_kg * r * r  # solid sphere
    wheels = []
    for side, y in (("left", 0.5 * body.wheel_base_m), ("right", -0.5 * body.wheel_base_m)):
        if body.wheel_mass_kg > 0:
            inertial = (
                f'<inertial pos="0 0 0" mass="{_num(body.wheel_mass_kg)}" '
                f'diaginertia="{_vec(wheel_inertia, wheel_inertia, wheel_inertia)}"/>'
            )
        else:  # a massless wheel still needs a tiny inertia for its joint
            inertial = '<inertial pos="0 0 0" mass="1e-6" diaginertia="1e-9 1e-9 1e-9"/>'
        wheels.append(
            f'<body name="{name}_wheel_{side}" pos="0 {_num(y)} 0">{inertial}'
            f'<joint name="{name}_wheel_{side}" type="hinge" axis="0 1 0" '
            f'damping="{_num(settings.drive_damping_nms)}" '
            f'frictionloss="{_num(settings.drive_friction_nm)}" '
            f'armature="{_num(settings.drive_armature_kgm2)}"/>'
            f'<geom name="{name}_wheel_{side}" type="sphere" size="{_num(r)}" mass="0" '
            f'contype="0" conaffinity="1" condim="3" '
            f'friction="{_num(settings.floor_friction)} 0 0" rgba="0 0 0 0"/>'
            f'<geom name="{name}_tyre_{side}" type="cylinder" '
            f'size="{_vec(r, 0.5 * WHEEL_WIDTH_M)}" euler="90 0 0" mass="0" contype="0" '
            f'conaffinity="0" rgba="0.15 0.15 0.15 1"/></body>'
        )
    casters = "".join(
        f'<geom name="{name}_caster_{end}" type="sphere" size="{_num(body.caster_radius_m)}" '
        f'pos="{_vec(sign * caster_x, 0, caster_z + gap)}" mass="0" contype="0" '
        f'conaffinity="1" condim="1" rgba="0.5 0.5 0.5 1"/>'
        for end, sign, gap in (("front", 1.0, FRONT_CASTER_GAP_M), ("rear", -1.0, 0.0))
    )
    ixx, iyy, izz = body.chassis_inertia
    hue = (index * 0.618034) % 1.0
    red, green, blue = _hsv(hue, 0.65, 0.9)
    return (
        f'<body name="{name}" pos="0 0 {_num(r)}">'
        f'<freejoint name="{name}"/>'
        f'<inertial pos="{_vec(body.com_offset_m, 0, chassis_z)}" '
        f'mass="{_num(body.chassis_mass_kg)}" '
        f'diaginertia="{_vec(ixx, iyy, izz)}"/>'
        f'<geom name="{name}_chassis" type="cylinder" '
        f'size="{_vec(body.footprint_radius_m, 0.5 * lz)}" pos="0 0 {_num(chassis_z)}" mass="0" '
        f'contype="2" conaffinity="2" condim="3" friction="{_num(settings.robot_friction)} 0 0" '
        f'rgba="{_vec(red, green, blue, 1.0)}"/>'
        f'<geom name="{name}_nose" type="box" '
        f'size="{_vec(0.25 * body.footprint_radius_m, 0.02, 0.004)}" '
        f'pos="{_vec(0.65 * body.footprint_radius_m, 0, chassis_z + 0.5 * lz + 0.004)}" mass="0" '
        f'contype="0" conaffinity="0" rgba="1 1 1 1"/>'
        f"{casters}{''.join(wheels)}</body>"
    )


def _hsv(h: float, s: float, v: float) -> tuple[float, float, float]:
    import colorsys

    return colorsys.hsv_to_rgb(h, s, v)


def fleet_mjcf(n: int, body: RobotBody, settings: MujocoSettings) -> str:
    """MJCF XML of ``n`` robots on a floor, with their wheel servos."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError("robots.n", n, "expected an integer >= 1")
    kv, tau = settings.motor_gain_nms, settings.motor_torque_max_nm
    servos = "".join(
        f'<velocity name="robot{i}_wheel_{side}" joint="robot{i}_wheel_{side}" kv="{_num(kv)}" '
        f'forcelimited="true" forcerange="{_vec(-tau, tau)}"/>'
        for i in range(n)
        for side in ("left", "right")
    )
    robots = "".join(robot_mjcf(i, body, settings) for i in range(n))
    solref = _vec(settings.contact_timeconst_s, settings.contact_dampratio)
    return (
        '<mujoco model="circform_fleet">'
        f'<option timestep="{_num(settings.timestep_s)}" integrator="{settings.integrator}" '
        f'gravity="0 0 {_num(-GRAVITY)}" noslip_iterations="{settings.noslip_iterations}"/>'
        f'<default><geom solref="{solref}"/></default>'
        '<visual><global offwidth="1920" offheight="1920"/><quality shadowsize="2048"/></visual>'
        "<asset>"
        '<texture name="grid" type="2d" builtin="checker" width="512" height="512" '
        'rgb1="0.92 0.92 0.9" rgb2="0.82 0.82 0.8"/>'
        '<material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>'
        "</asset>"
        "<worldbody>"
        '<light name="sun" pos="0 0 10" dir="0 0 -1" directional="true"/>'
        '<geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" '
        f'conaffinity="1" condim="1" friction="{_num(settings.floor_friction)} 0 0"/>'
        f"{robots}</worldbody><actuator>{servos}</actuator></mujoco>"
    )


def build_model(n: int, body: RobotBody, settings: MujocoSettings) -> Any:
    """The compiled ``mujoco.MjModel`` of ``n`` robots (see :func:`fleet_mjcf`)."""
    mujoco = import_mujoco()
    return mujoco.MjModel.from_xml_string(fleet_mjcf(n, body, settings))


def import_mujoco() -> Any:
    """``import mujoco``, or a MissingExtraError that names the ``physics`` extra.

    Offscreen rendering picks its OpenGL backend when MuJoCo is first imported: without a
    ``MUJOCO_GL`` of the user's, EGL (headless) is chosen.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco
    except ImportError:
        from circform.errors import MissingExtraError

        raise MissingExtraError("the MuJoCo plant", "physics") from None
    return mujoco


BODY_KEYS = (
    "mass_kg",
    "length_m",
    "width_m",
    "height_m",
    "footprint_radius_m",
    "wheel_mass_kg",
    "caster_radius_m",
    "ground_clearance_m",
    "com_offset_m",
    "inertia_kgm2",
)
"""Keys of the ``[body]`` section (wheel radius and base come from ``[actuation]``)."""

SETTINGS_KEYS = tuple(MujocoSettings.__dataclass_fields__)
"""Keys of ``[plant] kind = "mujoco"`` besides ``kind``."""


def body_from_sections(body: dict[str, Any], actuation: dict[str, Any]) -> RobotBody:
    """A :class:`RobotBody` from the config's ``[body]`` and ``[actuation]`` sections."""
    if actuation.get("kind") != "differential_drive":
        raise ConfigError(
            "actuation.kind",
            actuation.get("kind"),
            "the MuJoCo plant drives wheels: needs 'differential_drive' (wheel_base_m,"
            " wheel_radius_m), e.g. from [robots] profile = 'examples/robots/scarab.toml'",
        )
    given = take_params(
        body or {},
        "body",
        "mujoco",
        BODY_KEYS,
        required=("mass_kg", "length_m", "width_m", "height_m", "footprint_radius_m"),
    )
    return RobotBody(
        wheel_radius_m=actuation["wheel_radius_m"], wheel_base_m=actuation["wheel_base_m"], **given
    )


def settings_from_params(params: dict[str, Any]) -> MujocoSettings:
    """:class:`MujocoSettings` from ``[plant]`` (without ``kind``); unknown keys are refused."""
    return MujocoSettings(**take_params(params, "plant", "mujoco", SETTINGS_KEYS))


def overhead_camera(mujoco: Any, centre: tuple[float, float], extent: float) -> Any:
    """A ``mujoco.MjvCamera`` looking straight down at ``centre`` from above a square of side
    ``extent`` metres (45 deg field of view)."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = (centre[0], centre[1], 0.0)
    cam.distance = 0.5 * extent / math.tan(math.radians(22.5)) + 0.3
    cam.elevation = -90.0
    cam.azimuth = 90.0
    return cam
