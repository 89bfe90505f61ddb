"""Actuation: commanded ``(v, omega)`` to what the robot executes.

The :class:`Actuator` protocol, the unicycle's :class:`OmegaLimit` (``[actuation] kind =
"unicycle"``, the default) and the :class:`DifferentialDrive` (``kind = "differential_drive"``).

Differential drive: commanded ``(v, omega)`` to wheel speeds, with wheel-speed limits.

A robot with two wheels of radius ``r`` on an axle of length ``b`` (the wheel base) turns its
wheels at angular speeds (rad/s)::

    w_r = (v + omega b/2) / r,     w_l = (v - omega b/2) / r
    v = r (w_r + w_l) / 2,         omega = r (w_r - w_l) / b

Each wheel is limited to ``|w| <= w_max``. When a command asks for more, the mapping **keeps the
turn rate and lowers the forward speed** (the balancing law lives in the turn rate; a slower robot
still steers as told)::

    v_actual = min(v, r w_max - |omega| b/2)

and when ``|omega|`` alone needs more than the wheels give (``|omega| > 2 r w_max / b``) the turn
rate saturates there too and the robot turns on the spot (``v = 0``). An optional body limit
``|omega| <= omega_max`` (the Scarab's 1.5 rad/s) is applied first. The robot then moves with the
wheel speeds it got: the simulator integrates the returned per-robot ``v``.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from circform.errors import ConfigError, require_limit, require_positive
from circform.registry import take_params


class Actuator(Protocol):
    """Maps the commanded ``(v, omega)`` to the executed one (the plant is then driven by it)."""

    def apply(self, v: float | np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(v_applied, omega_applied)``, each ``(B, N)``, for commanded ``v`` (m/s, a float or
        ``(B, N)``) and ``omega`` ``(B, N)`` (rad/s)."""
        ...

    def describe(self) -> dict: ...


def saturate(omega: np.ndarray, omega_max: float) -> np.ndarray:
    """Actuator limit ``|omega| <= omega_max`` (rad/s); ``inf`` leaves ``omega`` unchanged."""
    if np.isinf(omega_max):
        return omega
    return np.clip(omega, -omega_max, omega_max)


def _robots_omega_max(ctx: Any) -> float:
    """``[robots] omega_max`` of the run config (``inf`` when unset)."""
    omega_max = ctx.section("robots").get("omega_max") if ctx is not None else None
    return math.inf if omega_max is None else omega_max


class OmegaLimit:
    """The unicycle's actuator: ``|omega| <= omega_max``, forward speed as commanded."""

    def __init__(self, omega_max: float = np.inf) -> None:
        self.omega_max = require_limit("omega_max", omega_max)

    @classmethod
    def from_config(cls, params: dict, ctx: Any) -> OmegaLimit:
        """``[actuation] kind = "unicycle"``: no keys; the limit is ``[robots] omega_max``."""
        take_params(params, "actuation", "unicycle", ())
        return cls(_robots_omega_max(ctx))

    def apply(self, v: float | np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(v, omega)`` as the robots execute them, ``(B, N)`` each."""
        omega = saturate(omega, self.omega_max)
        return np.broadcast_to(np.asarray(v, dtype=float), omega.shape), omega

    def describe(self) -> dict:
        return {
            "kind": "unicycle",
            "omega_max": self.omega_max if np.isfinite(self.omega_max) else None,
        }


def wheel_speeds(
    v: np.ndarray | float, omega: np.ndarray, wheel_base: float, wheel_radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(w_left, w_right)`` wheel angular speeds (rad/s) for body speeds ``v`` (m/s), ``omega``."""
    half = 0.5 * wheel_base * np.asarray(omega, dtype=float)
    return (v - half) / wheel_radius, (v + half) / wheel_radius


def body_speeds(
    w_left: np.ndarray, w_right: np.ndarray, wheel_base: float, wheel_radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(v, omega)`` from wheel angular speeds (the inverse of :func:`wheel_speeds`)."""
    v = 0.5 * wheel_radius * (w_right + w_left)
    omega = wheel_radius * (w_right - w_left) / wheel_base
    return v, omega


class DifferentialDrive:
    """The actuator of a differential-drive robot (see the module docstring for the mapping).

    Args:
        wheel_base: distance between the wheels, metres.
        wheel_radius: wheel radius, metres.
        wheel_speed_max: largest wheel angular speed, rad/s (``inf``: no wheel limit).
        omega_max: body turn-rate limit, rad/s (``inf``: none).
    """

    def __init__(
        self,
        wheel_base: float,
        wheel_radius: float,
        wheel_speed_max: float = math.inf,
        omega_max: float = math.inf,
    ) -> None:
        self.wheel_base = require_positive("actuation.wheel_base_m", wheel_base)
        self.wheel_radius = require_positive("actuation.wheel_radius_m", wheel_radius)
        self.wheel_speed_max = require_limit("actuation.wheel_speed_max_radps", wheel_speed_max)
        self.omega_max = require_limit("actuation.omega_max", omega_max)

    @classmethod
    def from_config(cls, params: dict, ctx: Any) -> DifferentialDrive:
        """``[actuation] kind = "differential_drive"``: ``wheel_base_m``, ``wheel_radius_m``
        (required), ``wheel_speed_max_radps`` (inf); the body limit is ``[robots] omega_max``."""
        p = take_params(
            params,
            "actuation",
            "differential_drive",
            ("wheel_base_m", "wheel_radius_m", "wheel_speed_max_radps"),
            required=("wheel_base_m", "wheel_radius_m"),
        )
        drive = cls(
            p["wheel_base_m"],
            p["wheel_radius_m"],
            p.get("wheel_speed_max_radps", math.inf),
            _robots_omega_max(ctx),
        )
        v = ctx.section("robots").get("v") if hasattr(ctx, "section") else None
        if isinstance(v, int | float) and v > drive.rim_speed_max:  # not even straight ahead
            raise ConfigError(
                "robots.v",
                v,
                f"the wheels reach at most {drive.rim_speed_max:g} m/s (actuation.wheel_radius_m"
                " x wheel_speed_max_radps): lower robots.v or raise the wheel limit",
            )
        return drive

    @property
    def rim_speed_max(self) -> float:
        """Largest wheel rim speed ``r w_max``, m/s."""
        return self.wheel_radius * self.wheel_speed_max

    def apply(self, v: float | np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Executed ``(v, omega)``, each ``(B, N)``, for commanded ``v`` (m/s) and ``omega``."""
        omega = np.asarray(omega, dtype=float)
        v = np.broadcast_to(np.asarray(v, dtype=float), omega.shape)
        if math.isfinite(self.omega_max):
            omega = np.clip(omega, -self.omega_max, self.omega_max)
        if not math.isfinite(self.wheel_speed_max):
            return v, omega
        rim = self.rim_speed_max
        turn_max = 2.0 * rim / self.wheel_base
        omega = np.clip(omega, -turn_max, turn_max)
        room = np.maximum(rim - 0.5 * self.wheel_base * np.abs(omega), 0.0)
        return np.clip(v, -room, room), omega

    def describe(self) -> dict:
        return {
            "kind": "differential_drive",
            "wheel_base_m": self.wheel_base,
            "wheel_radius_m": self.wheel_radius,
            "wheel_speed_max_radps": _json_number(self.wheel_speed_max),
            "omega_max": _json_number(self.omega_max),
        }


def _json_number(value: float) -> float | None:
    return value if math.isfinite(value) else None
