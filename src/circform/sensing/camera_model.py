"""A camera on a robot: lens, pixels, marker detection and the bearing noise they cause.

The camera looks along its optical axis, yawed by ``yaw`` from the robot's heading, from a point
``offset = (forward, left)`` metres on the body. A target at angle ``a`` from the optical axis
(counter-clockwise positive, radians) lands at the horizontal pixel coordinate ``u`` (``0`` is the
right edge of the image, ``W = resolution_px`` the left edge; the image centre ``c = W/2``)::

    pinhole:         u = c + f tan(a),     f = c / tan(fov/2)          (fov < 180 deg)
    omnidirectional: u = c + a W / fov     (equiangular: a fisheye or a panoramic strip; any fov)

The other robots carry an LED marker of diameter ``marker_diameter_m`` above their centre. Its
image is a blob of width ``w`` pixels (the marker's angular diameter ``2 asin(d/2 rho)`` times the
local pixels per radian ``du/da``); it is detected with probability

    P(w) = 1 / (1 + exp(-(w - detect_half_px) / detect_slope_px))       (falls with marker size)

Its centroid is measured as ``u + e`` with centroid noise ``e ~ N(0, centroid_noise_px^2)`` and
quantised to the pixel grid (steps of ``quantum_px``, reported at the step centre). When the
sub-pixel position of the blob is uniformly distributed (the robots move), the quantisation error
``q`` is uniform on ``(-quantum/2, quantum/2)`` and independent of ``e``, so the pixel error has
variance ``sigma_c^2 + quantum^2/12`` and the bearing error, to first order in ``da/du``::

    sigma_beta(a) = sqrt(sigma_c^2 + quantum^2 / 12) * |da/du|,
    da/du = cos(a)^2 / f   (pinhole),   fov / W   (omnidirectional)

(:meth:`CameraModel.bearing_noise_std`; ``tests/test_camera.py`` checks it against the pixel
model). ``noise_deg`` adds an independent Gaussian bearing error on top (calibration, vibration).

Monocular range: the blob width is measured with noise ``width_noise_px`` and the range inferred
from it, ``rho_hat = (d/2) / sin(w_hat / (2 du/da))``; to first order its standard deviation is
``rho^2 width_noise_px / (d du/da)`` (:meth:`CameraModel.range_noise_std`): it grows with the
square of the range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from circform.errors import ConfigError, require_finite, require_positive

LENSES = ("pinhole", "omni")
PINHOLE_MAX_FOV_DEG = 170.0
"""A pinhole lens images less than a half-space; beyond this use ``lens = "omni"``."""


@dataclass(frozen=True)
class CameraModel:
    """Lens, pixels and marker detection of one robot's camera (all robots alike).

    Attributes:
        fov_deg: full horizontal field of view, degrees (``(0, 170]`` pinhole, ``(0, 360]`` omni).
        resolution_px: horizontal resolution, pixels.
        lens: ``"pinhole"`` or ``"omni"`` (equiangular; ``fov_deg = 360`` is omnidirectional).
        yaw_deg: optical axis relative to the heading, degrees, counter-clockwise positive.
        offset_m: ``(forward, left)`` position of the camera on the body, metres.
        body_radius_m: radius of every robot's body disc (the profile's footprint), metres.
        marker_diameter_m: diameter of the LED marker, metres.
        occlusion: whether bodies hide the markers behind them.
        centroid_noise_px: standard deviation of the blob centroid, pixels.
        quantum_px: quantisation step of the centroid, pixels (1: whole pixels; 0: none).
        noise_deg: extra Gaussian bearing noise, degrees.
        detect_half_px: blob width detected with probability 1/2, pixels (0: always detected).
        detect_slope_px: width scale of the detection probability's fall, pixels.
        width_noise_px: standard deviation of the measured blob width, pixels (monocular range).
        false_rate: mean number of false detections per image (Poisson).
        max_false: at most this many false detections per image.
    """

    fov_deg: float = 90.0
    resolution_px: int = 640
    lens: str = "pinhole"
    yaw_deg: float = 0.0
    offset_m: tuple[float, float] = (0.0, 0.0)
    body_radius_m: float = 0.15
    marker_diameter_m: float = 0.05
    occlusion: bool = True
    centroid_noise_px: float = 0.5
    quantum_px: float = 1.0
    noise_deg: float = 0.0
    detect_half_px: float = 1.0
    detect_slope_px: float = 0.25
    width_noise_px: float = 0.5
    false_rate: float = 0.0
    max_false: int = 2

    def __post_init__(self) -> None:
        if self.lens not in LENSES:
            raise ConfigError("sensing.lens", self.lens, f"allowed: {', '.join(LENSES)}")
        top = PINHOLE_MAX_FOV_DEG if self.lens == "pinhole" else 360.0
        fov = require_positive("sensing.fov_deg", self.fov_deg)
        if fov > top:
            hint = "; use lens = 'omni' beyond" if self.lens == "pinhole" else ""
            raise ConfigError("sensing.fov_deg", self.fov_deg, f"must be in (0, {top}]{hint}")
        object.__setattr__(self, "fov_deg", fov)
        res = self.resolution_px
        if isinstance(res, bool) or not isinstance(res, int | np.integer) or res < 2:
            raise ConfigError("sensing.resolution_px", res, "an integer number of pixels >= 2")
        object.__setattr__(self, "yaw_deg", require_finite("sensing.yaw_deg", self.yaw_deg))
        try:
            fwd, left = (float(v) for v in self.offset_m)
        except (TypeError, ValueError):
            raise ConfigError("sensing.offset_m", self.offset_m, "[forward, left] metres") from None
        require_finite("sensing.offset_m", fwd)
        require_finite("sensing.offset_m", left)
        object.__setattr__(self, "offset_m", (fwd, left))
        for name in ("body_radius_m", "marker_diameter_m", "detect_slope_px"):
            object.__setattr__(self, name, require_positive(f"sensing.{name}", getattr(self, name)))
        for name in (
            "centroid_noise_px",
            "quantum_px",
            "noise_deg",
            "detect_half_px",
            "width_noise_px",
            "false_rate",
        ):
            value = require_positive(f"sensing.{name}", getattr(self, name), allow_zero=True)
            object.__setattr__(self, name, value)
        if not isinstance(self.occlusion, bool):
            raise ConfigError("sensing.occlusion", self.occlusion, "expected true or false")
        mf = self.max_false
        if isinstance(mf, bool) or not isinstance(mf, int | np.integer) or mf < 0:
            raise ConfigError("sensing.max_false", mf, "an integer >= 0")

    # -- lens -------------------------------------------------------------------------------
    @property
    def fov(self) -> float:
        """Full field of view, radians."""
        return math.radians(self.fov_deg)

    @property
    def yaw(self) -> float:
        """Optical axis relative to the heading, radians."""
        return math.radians(self.yaw_deg)

    @property
    def focal_px(self) -> float:
        """Pinhole focal length in pixels, ``(W/2) / tan(fov/2)`` (omni: pixels per radian)."""
        if self.lens == "pinhole":
            return 0.5 * self.resolution_px / math.tan(0.5 * self.fov)
        return self.resolution_px / self.fov

    @property
    def full_circle(self) -> bool:
        """An omnidirectional camera that sees all around (its image wraps)."""
        return self.lens == "omni" and self.fov_deg >= 360.0

    def project(self, angle: np.ndarray) -> np.ndarray:
        """Pixel coordinate ``u`` of a direction at ``angle`` rad from the optical axis."""
        c = 0.5 * self.resolution_px
        if self.lens == "pinhole":
            return c + self.focal_px * np.tan(angle)
        return c + np.asarray(angle) * self.focal_px

    def unproject(self, u: np.ndarray) -> np.ndarray:
        """Angle from the optical axis of pixel coordinate ``u`` (inverse of :meth:`project`)."""
        c = 0.5 * self.resolution_px
        if self.lens == "pinhole":
            return np.arctan((np.asarray(u) - c) / self.focal_px)
        return (np.asarray(u) - c) / self.focal_px

    def pixels_per_radian(self, angle: np.ndarray) -> np.ndarray:
        """``du/da`` at ``angle``: ``f / cos(a)^2`` (pinhole), ``W / fov`` (omni)."""
        if self.lens == "pinhole":
            return self.focal_px / np.cos(angle) ** 2
        return np.full(np.shape(angle), self.focal_px)

    # -- marker and noise -------------------------------------------------------------------
    def marker_width_px(self, angle: np.ndarray, rho: np.ndarray) -> np.ndarray:
        """Blob width in pixels of a marker at ``rho`` metres, ``angle`` rad off the axis."""
        half = np.arcsin(np.minimum(1.0, 0.5 * self.marker_diameter_m / np.asarray(rho)))
        return 2.0 * half * self.pixels_per_radian(angle)

    def detection_probability(self, width_px: np.ndarray) -> np.ndarray:
        """``P(w) = 1/(1 + exp(-(w - w_half)/slope))``; exactly 1 when ``detect_half_px = 0``."""
        w = np.asarray(width_px, dtype=float)
        if self.detect_half_px == 0:
            return np.ones_like(w)
        z = np.clip((w - self.detect_half_px) / self.detect_slope_px, -700.0, 700.0)
        return 1.0 / (1.0 + np.exp(-z))

    def pixel_noise_std(self) -> float:
        """Standard deviation of the measured centroid, ``sqrt(sigma_c^2 + quantum^2/12)`` px."""
        return math.sqrt(self.centroid_noise_px**2 + self.quantum_px**2 / 12.0)

    def bearing_noise_std(self, angle: np.ndarray | float = 0.0) -> np.ndarray:
        """Derived bearing standard deviation (rad) at ``angle`` off the axis (module docstring),
        the extra ``noise_deg`` included."""
        pixel = self.pixel_noise_std() / self.pixels_per_radian(np.asarray(angle, dtype=float))
        return np.sqrt(pixel**2 + math.radians(self.noise_deg) ** 2)

    def range_noise_std(self, angle: np.ndarray | float, rho: np.ndarray | float) -> np.ndarray:
        """First-order standard deviation (m) of the monocular range at ``rho``, ``angle``."""
        rho = np.asarray(rho, dtype=float)
        ppr = self.pixels_per_radian(np.asarray(angle, dtype=float))
        return rho**2 * self.width_noise_px / (self.marker_diameter_m * ppr)

    def quantise(self, u: np.ndarray) -> np.ndarray:
        """Centroid reported at the centre of its quantisation step."""
        q = self.quantum_px
        if q == 0:
            return np.asarray(u, dtype=float)
        return (np.floor(np.asarray(u) / q) + 0.5) * q

    def range_from_width(self, angle: np.ndarray, width_px: np.ndarray) -> np.ndarray:
        """Monocular range from a measured blob width (inverse of :meth:`marker_width_px`)."""
        half = 0.5 * np.asarray(width_px) / self.pixels_per_radian(angle)
        half = np.clip(half, 1e-9, 0.5 * math.pi)
        return 0.5 * self.marker_diameter_m / np.sin(half)

    def describe(self) -> dict:
        return {
            "fov_deg": self.fov_deg,
            "resolution_px": int(self.resolution_px),
            "lens": self.lens,
            "yaw_deg": self.yaw_deg,
            "offset_m": list(self.offset_m),
            "body_radius_m": self.body_radius_m,
            "marker_diameter_m": self.marker_diameter_m,
            "occlusion": self.occlusion,
            "centroid_noise_px": self.centroid_noise_px,
            "quantum_px": self.quantum_px,
            "noise_deg": self.noise_deg,
            "detect_half_px": self.detect_half_px,
            "detect_slope_px": self.detect_slope_px,
            "width_noise_px": self.width_noise_px,
            "false_rate": self.false_rate,
            "max_false": int(self.max_false),
        }
