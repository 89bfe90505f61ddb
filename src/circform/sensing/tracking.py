"""The paper's sensing pipeline (Section V): overhead tracker, wheel odometry, per-robot EKF.

The overhead cameras locate every robot with Gaussian errors (defaults 2 cm in position, 5 deg in
heading) at the tracking rate. Each robot fuses the tracker's report of its own pose with its wheel
odometry in an EKF (:mod:`circform.sensing.ekf`) and receives the tracked positions of its graph
neighbours. From its *own estimate* and the neighbours' *tracked* positions it computes::

    beta_ij = atan2(y_j^track - y_i^est, x_j^track - x_i^est) - theta_i^est      (eq. 16)

(and ``rho_ij`` for law 21). With ``ekf = False`` the robot uses its raw tracked pose instead.

Timing: the sensor is called at every control update. A tracker frame is taken at a call when at
least one tracking period has passed since the previous frame, so the effective tracking rate is
the tracking rate rounded down to the control rate; between frames the EKF predicts with odometry
and the neighbours' positions are those of the last frame. Odometry is the applied ``(v, omega)``
plus wheel-encoder noise drawn once per call (see :func:`circform.sensing.ekf.odometry_covariance`).

With every noise at zero the estimate equals the tracked pose equals the true pose, and the
bearings are the ideal sensor's bit for bit.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from circform.angles import wrap
from circform.errors import ConfigError, require_positive
from circform.sensing import ekf
from circform.sensing.base import Measurements, relative_geometry
from circform.sensing.slot import SlotSensor

SCARAB_WHEEL_BASE_M = 0.21
"""The Scarab's wheel base (Section V), the default of the odometry model."""

TIME_TOL = 1e-9
"""Slack (s) when deciding whether a tracking period has passed."""


class TrackingSensor(SlotSensor):
    """Bearings from a per-robot EKF estimate and the neighbours' tracked positions.

    Args:
        position_std_m: tracker position error (per axis), metres (paper: ~2 cm).
        heading_std_deg: tracker heading error, degrees (paper: ~5 deg).
        tracking_rate_hz: tracker frame rate, Hz.
        odometry_std_mps: rim-speed error of each wheel's encoder, m/s.
        wheel_base_m: distance between the wheels, metres (Scarab: 0.21).
        use_ekf: fuse odometry and tracking (the paper) or use the raw tracked pose.
    """

    streams = 2  # tracker frames, odometry

    @classmethod
    def config_keys(cls, arguments: tuple[str, ...]) -> tuple[str, ...]:
        """``[sensing] kind = "tracking"`` names ``use_ekf`` ``ekf``."""
        return tuple("ekf" if a == "use_ekf" else a for a in arguments)

    @classmethod
    def config_kwargs(cls, params: dict, ctx: Any) -> dict:
        """``ekf`` -> ``use_ekf``; ``wheel_base_m`` defaults to the actuator's, else Scarab's."""
        p = dict(params)
        if "ekf" in p:
            p["use_ekf"] = p.pop("ekf")
        if "wheel_base_m" not in p:
            actuation = ctx.section("actuation") if ctx is not None else {}
            p["wheel_base_m"] = actuation.get("wheel_base_m", SCARAB_WHEEL_BASE_M)
        return p

    def __init__(
        self,
        *,
        position_std_m: float = 0.02,
        heading_std_deg: float = 5.0,
        tracking_rate_hz: float = 10.0,
        odometry_std_mps: float = 0.005,
        wheel_base_m: float = SCARAB_WHEEL_BASE_M,
        use_ekf: bool = True,
    ) -> None:
        self.position_std_m = require_positive(
            "sensing.position_std_m", position_std_m, allow_zero=True
        )
        self.heading_std_deg = require_positive(
            "sensing.heading_std_deg", heading_std_deg, allow_zero=True
        )
        self.tracking_rate_hz = require_positive("sensing.tracking_rate_hz", tracking_rate_hz)
        self.odometry_std_mps = require_positive(
            "sensing.odometry_std_mps", odometry_std_mps, allow_zero=True
        )
        self.wheel_base_m = require_positive("sensing.wheel_base_m", wheel_base_m)
        if not isinstance(use_ekf, bool):
            raise ConfigError("sensing.ekf", use_ekf, "expected true or false")
        self.use_ekf = use_ekf
        self.exact = self.position_std_m == 0 and self.heading_std_deg == 0
        # a zero variance on one axis only is floored so that the EKF gain stays defined
        floor = 1e-12
        self.r = ekf.tracker_covariance(
            max(self.position_std_m, floor), max(math.radians(self.heading_std_deg), floor)
        )
        self.q = ekf.odometry_covariance(self.odometry_std_mps, self.wheel_base_m)
        super().__init__()
        self._t_last = 0.0
        self._t_frame = -math.inf
        self.mean: np.ndarray | None = None
        """``(B, N, 3)`` each robot's estimate of its own pose (EKF mean)."""
        self.cov: np.ndarray | None = None
        """``(B, N, 3, 3)`` EKF covariances."""
        self.tracked: np.ndarray | None = None
        """``(B, N, 3)`` the last tracker frame."""

    def start(self, x0: np.ndarray) -> None:
        self._t_last = 0.0
        self._t_frame = -math.inf
        self.mean = self.cov = self.tracked = None

    def _frame(self, x: np.ndarray) -> np.ndarray:
        """A tracker frame: every robot's pose with Gaussian errors."""
        if self.exact:
            return x.copy()
        std = np.array(
            [self.position_std_m, self.position_std_m, math.radians(self.heading_std_deg)]
        )
        z = x + self._rngs[0].normal(size=x.shape) * std
        z[..., 2] = wrap(z[..., 2])
        return z

    def _odometry(self, u_applied: np.ndarray) -> np.ndarray:
        """Applied ``(v, omega)`` plus independent noise on each wheel's rim speed."""
        if self.odometry_std_mps == 0:
            return u_applied
        wheels = self._rngs[1].normal(0.0, self.odometry_std_mps, size=u_applied.shape)
        noise = np.stack(
            [0.5 * (wheels[..., 0] + wheels[..., 1]),
             (wheels[..., 1] - wheels[..., 0]) / self.wheel_base_m],
            axis=-1,
        )  # fmt: skip
        return u_applied + noise

    def _estimate(self, t: float, x: np.ndarray, u_applied: np.ndarray | None) -> None:
        """Advance the filter to time ``t`` (predict, then update if a frame is due)."""
        first = self.mean is None
        frame_due = first or t - self._t_frame >= 1.0 / self.tracking_rate_hz - TIME_TOL
        if first:
            self.tracked = self._frame(x)
            self._t_frame = t
            self.mean = self.tracked.copy()
            self.cov = np.broadcast_to(self.r, (*x.shape[:2], 3, 3)).copy()
            self._t_last = t
            return
        assert self.mean is not None and self.cov is not None
        dt = t - self._t_last
        self._t_last = t
        if u_applied is not None and dt > 0:
            u = self._odometry(np.asarray(u_applied, dtype=float))
            self.mean, self.cov = ekf.predict(self.mean, self.cov, u, dt, self.q)
        if frame_due:
            self.tracked = self._frame(x)
            self._t_frame = t
            if self.exact:
                self.mean, self.cov = self.tracked.copy(), np.zeros_like(self.cov)
            else:
                self.mean, self.cov = ekf.update(self.mean, self.cov, self.tracked, self.r)

    def measure(self, t: float, x: np.ndarray, u_applied: np.ndarray | None = None) -> Measurements:
        table = self.table()
        self._estimate(t, x, u_applied)
        assert self.tracked is not None and self.mean is not None
        own = self.mean if self.use_ekf else self.tracked
        bearing, dist, valid, coincident = relative_geometry(
            own, table, targets=self.tracked[..., :2]
        )
        rho = dist if self._with_range else None
        return Measurements(bearing, valid, rho, table, coincident)

    def describe(self) -> dict:
        return {
            "kind": "tracking",
            "position_std_m": self.position_std_m,
            "heading_std_deg": self.heading_std_deg,
            "tracking_rate_hz": self.tracking_rate_hz,
            "odometry_std_mps": self.odometry_std_mps,
            "wheel_base_m": self.wheel_base_m,
            "ekf": self.use_ekf,
        }
