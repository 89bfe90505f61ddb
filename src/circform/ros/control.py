"""The controller's logic without ROS: measurements in, a safe command out.

One robot, as in the paper's Section V: it knows its own pose and its neighbours' positions
(from the tracker), computes the bearings by eq. (16)
(:func:`circform.sensing.bearings_from_positions`) and its turn rate with the same law object
the simulator uses (eq. 17 or 21), called on ``(1, 1, K)`` arrays. The ROS node
(:mod:`circform.ros.controller`) only moves messages.

Safety rules:

- A command is computed once per control period of measurement time (the tick is the
  measurement's stamp), so the loop is the simulator's sampled-data loop.
- Measurements older than ``stale_timeout`` (by the node's clock) give a stop: zero linear and
  angular velocity. The first fresh measurement afterwards resumes control.
- Commands are always within the limits: ``|omega| <= omega_max``, ``0 <= v <= v_max``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from circform.dynamics import saturate
from circform.errors import ConfigError, require_finite, require_positive
from circform.laws import LAWS, Law
from circform.registry import signature_params
from circform.sensing import bearings_from_positions

STALE_ROUNDOFF_S = 1e-9
"""Ages within this of the stale timeout count as the timeout (round-off of stamp seconds)."""

TICK_TOLERANCE = 0.25
"""A measurement starts the next tick when it is at least (1 - this) control periods newer than
the last tick: stamps on the simulator's grid tick exactly every period, and jittery stamps of
real robots (a 10 Hz stream at 0.09 s, then 0.11 s) do not make every other tick late."""


@dataclass(frozen=True)
class ControllerSettings:
    """Validated parameters of one robot's controller."""

    robot: str
    neighbors: tuple[str, ...]
    law: Law
    v: float
    omega_max: float = math.inf
    v_max: float = math.inf
    control_rate_hz: float = 10.0
    stale_timeout_s: float = 0.5

    @property
    def control_period_s(self) -> float:
        return 1.0 / self.control_rate_hz


def make_settings(p: dict) -> ControllerSettings:
    """Settings from the node's parameter values (see :data:`circform.ros.controller.PARAMETERS`).

    Raises ConfigError naming the first bad parameter.
    """
    robot = p["robot"]
    if not robot.replace("_", "").isalnum() or robot[0].isdigit():
        raise ConfigError("robot", robot, "must be letters, digits and '_' (not first a digit)")
    neighbors = tuple(p["neighbors"])
    if not neighbors:
        raise ConfigError("neighbors", [], "need at least one neighbour name")
    if robot in neighbors or len(set(neighbors)) != len(neighbors):
        raise ConfigError("neighbors", list(neighbors), "must be distinct and not the robot itself")
    law = law_from_parameters(p)
    v = require_positive("v", p["v"], allow_zero=True)
    omega_max = _limit("omega_max", p["omega_max"])
    v_max = _limit("v_max", p["v_max"])
    if v > v_max:
        raise ConfigError("v", v, f"must not exceed v_max = {v_max}")
    return ControllerSettings(
        robot=robot,
        neighbors=neighbors,
        law=law,
        v=v,
        omega_max=omega_max,
        v_max=v_max,
        control_rate_hz=require_positive("control_rate", p["control_rate"]),
        stale_timeout_s=require_positive("stale_timeout", p["stale_timeout"]),
    )


LAW_PARAMETERS = ("omega0", "kappa", "kappa_s", "d0")
"""Node parameters handed to the law when its constructor takes them."""


def law_from_parameters(p: dict) -> Law:
    """The law of a controller's parameters, validated as a ``[law]`` section is.

    ``law`` names a kind of :data:`circform.laws.LAWS` or a ``"package.module:Class"``. The law
    gets those of :data:`LAW_PARAMETERS` its constructor takes, and every key of ``law_params``
    (a JSON object, e.g. ``{"gain": 0.3}``, for a law of your own; it wins over the named
    parameters). A key the law does not declare is a ConfigError naming ``law.<key>``.
    """
    cls = LAWS.resolve(p["law"])
    extra = law_params_of(p.get("law_params") or "")
    allowed, _ = signature_params(cls)
    params = {k: p[k] for k in LAW_PARAMETERS if k in allowed and k in p and k not in extra}
    return LAWS.build({"kind": p["law"], **params, **extra})


def law_params_of(text: str) -> dict[str, Any]:
    """The ``law_params`` parameter: a JSON object (``"{}"`` or an empty string: none)."""
    if not text.strip():
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError("law_params", text, f"expected a JSON object ({exc.msg})") from None
    if not isinstance(value, dict):
        raise ConfigError("law_params", text, "expected a JSON object of law parameters")
    return value


def law_node_parameters(law: Law, kind: str) -> dict[str, Any]:
    """Controller parameters that :func:`law_from_parameters` turns back into ``law``.

    The described parameters of :data:`LAW_PARAMETERS` become float parameters, the rest go
    into ``law_params`` (JSON).
    """
    described = {k: v for k, v in law.describe().items() if k != "kind"}
    out: dict[str, Any] = {"law": kind}
    out.update({k: float(v) for k, v in described.items() if k in LAW_PARAMETERS})
    rest = {k: v for k, v in described.items() if k not in LAW_PARAMETERS}
    if rest:
        out["law_params"] = json.dumps(rest)
    return out


def _limit(name: str, value: float) -> float:
    if value != math.inf:
        require_positive(name, value)
    return float(value)


@dataclass
class ControllerStats:
    """What the controller reports on ``controller_stats``."""

    commands: int = 0
    latency_sum_s: float = 0.0
    latency_max_s: float = 0.0
    stops: int = 0

    def add(self, latency_s: float) -> None:
        self.commands += 1
        self.latency_sum_s += latency_s
        self.latency_max_s = max(self.latency_max_s, latency_s)

    def as_list(self) -> list[float]:
        mean = self.latency_sum_s / self.commands if self.commands else 0.0
        return [float(self.commands), mean, self.latency_max_s, float(self.stops)]


@dataclass
class ControllerCore:
    """State of one controller between ticks: the last measurement and whether it is stopped."""

    settings: ControllerSettings
    stamp_s: float | None = None
    pose: np.ndarray | None = None
    neighbor_xy: np.ndarray | None = None
    last_tick_s: float | None = None
    stopped: bool = True
    stats: ControllerStats = field(default_factory=ControllerStats)
    detections: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    """``(bearing, valid, range)`` from a camera (``input = "detections"``), else None."""

    def measure(self, stamp_s: float, pose: np.ndarray, neighbor_xy: np.ndarray) -> bool:
        """Store a measurement; True when it starts a new control tick (compute a command now).

        Args:
            stamp_s: time of the ground truth it was made from, seconds.
            pose: ``(3,)`` own pose; a non-finite pose is ignored.
            neighbor_xy: ``(K, 2)`` neighbour positions in the order of ``settings.neighbors``;
                NaN rows are neighbours not seen now.
        """
        stamp_s = require_finite("tracked.header.stamp", stamp_s)
        neighbor_xy = np.asarray(neighbor_xy, dtype=float).reshape(-1, 2)
        if neighbor_xy.shape[0] != len(self.settings.neighbors):
            raise ConfigError(
                "tracked.poses",
                1 + neighbor_xy.shape[0],
                f"expected 1 + {len(self.settings.neighbors)} poses (self + neighbours)",
            )
        if not np.all(np.isfinite(pose)) or (self.stamp_s is not None and stamp_s <= self.stamp_s):
            return False  # lost own pose, or a stamp already seen
        self.stamp_s, self.pose, self.neighbor_xy = stamp_s, np.asarray(pose, float), neighbor_xy
        return self._tick_due(stamp_s)

    def measure_detections(
        self, stamp_s: float, bearing: np.ndarray, valid: np.ndarray, rng: np.ndarray
    ) -> bool:
        """Store a camera's detections (:func:`circform.ros.camera_node.decode_detections`)
        instead of tracked positions; True when they start a new control tick."""
        stamp_s = require_finite("detections.header.stamp", stamp_s)
        if self.stamp_s is not None and stamp_s <= self.stamp_s:
            return False
        self.stamp_s = stamp_s
        self.detections = (np.asarray(bearing, float), np.asarray(valid, bool), np.asarray(rng))
        return self._tick_due(stamp_s)

    def _tick_due(self, stamp_s: float) -> bool:
        """Whether a measurement stamped ``stamp_s`` starts a new control tick (a control period,
        up to :data:`TICK_TOLERANCE`, after the last one); if so it becomes the last tick."""
        period = self.settings.control_period_s
        due = self.last_tick_s is None or stamp_s - self.last_tick_s >= period * (
            1 - TICK_TOLERANCE
        )
        if due:
            self.last_tick_s = stamp_s
        return due

    def is_repeat(self, stamp_s: float) -> bool:
        """Whether ``stamp_s`` is the stamp of the last tick again (a re-sent measurement).

        The node then re-sends its last command: during start-up the simulator re-sends the
        initial state until every robot's first command has reached it.
        """
        return self.last_tick_s is not None and stamp_s == self.last_tick_s

    def is_stale(self, now_s: float) -> bool:
        """Whether the last measurement is older than the stale timeout at ``now_s``."""
        if self.stamp_s is None:
            return True
        # an age of exactly the timeout (stamps on a grid of control periods) is not stale
        return now_s - self.stamp_s > self.settings.stale_timeout_s + STALE_ROUNDOFF_S

    def omega(self) -> float:
        """Turn rate of the law on the last measurement, saturated (rad/s)."""
        law = self.settings.law
        if self.detections is not None:
            bearing, valid, rng = self.detections
            w = law.omega(bearing[None, None], valid[None, None], rng[None, None])[0, 0]
            return float(saturate(np.asarray(w), self.settings.omega_max))
        if self.pose is None or self.neighbor_xy is None:
            raise RuntimeError("ControllerCore.omega before any measurement")
        seen = np.all(np.isfinite(self.neighbor_xy), axis=1)
        k = len(seen)
        bearing, rng = np.zeros(k), np.full(k, np.inf)
        valid = np.zeros(k, dtype=bool)
        if seen.any():
            b, r, ok = bearings_from_positions(self.pose, self.neighbor_xy[seen])
            bearing[seen], rng[seen], valid[seen] = b, r, ok
        w = law.omega(bearing[None, None], valid[None, None], rng[None, None])[0, 0]
        return float(saturate(np.asarray(w), self.settings.omega_max))

    def command(self, now_s: float) -> tuple[float, float, str | None]:
        """``(v, omega, note)`` to publish at ``now_s``; ``note`` says why the state changed.

        A stale measurement gives ``(0, 0)``; ``note`` is set on the change to stopped and on
        the change back to driving, else None.
        """
        if self.is_stale(now_s):
            note = None
            if not self.stopped:
                age = math.inf if self.stamp_s is None else now_s - self.stamp_s
                note = (
                    f"stopping: last measurement is {age:.3f} s old "
                    f"(stale_timeout {self.settings.stale_timeout_s} s)"
                )
                self.stats.stops += 1
            self.stopped = True
            return 0.0, 0.0, note
        note = "fresh measurements: resuming control" if self.stopped else None
        self.stopped = False
        return min(self.settings.v, self.settings.v_max), self.omega(), note
