"""What each robot's camera can see: field of view and line-of-sight occlusion by bodies.

For observer ``i`` with its camera at ``c_i = p_i + R(theta_i) offset`` looking along
``phi_i = theta_i + yaw``, robot ``j``'s marker (above ``p_j``) is at ``d_ij = p_j - c_i``,
range ``rho_ij = |d_ij|`` and angle ``a_ij = wrap(atan2(d_ij) - phi_i)`` from the optical axis.
It is *in view* when ``|a_ij| <= fov/2`` (the boundary counts as inside, within
:data:`~circform.sensing.visibility.BOUNDARY_TOL`). It is *occluded* when the line of sight passes
through another robot ``k``'s body disc (radius ``r``) in front of the marker::

    0 < t_k < rho_ij   and   |cross(d_ij, d_ik)| / rho_ij < r,    t_k = <d_ij, d_ik> / rho_ij

so a robot exactly behind another (same line of sight, farther) is never seen. The observer's own
body hides nothing (the camera sits on top of it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from circform.angles import wrap
from circform.sensing.base import COINCIDENT_DISTANCE
from circform.sensing.camera_model import CameraModel
from circform.sensing.visibility import BOUNDARY_TOL


@dataclass(frozen=True)
class CameraView:
    """Every ordered pair's geometry as the camera sees it, arrays ``(B, N, N)`` [obs i, tgt j].

    Attributes:
        angle: ``a_ij`` from the optical axis, rad (0 on the diagonal).
        bearing: the same direction in the observer's body frame, ``wrap(a_ij + yaw)``.
        rho: range camera -> marker, metres (``inf`` on the diagonal).
        in_view: inside the field of view (not self, not coincident).
        visible: in view and not occluded.
        width_px: the marker's blob width, pixels.
    """

    angle: np.ndarray
    bearing: np.ndarray
    rho: np.ndarray
    in_view: np.ndarray
    visible: np.ndarray
    width_px: np.ndarray


def camera_view(x: np.ndarray, camera: CameraModel) -> CameraView:
    """The camera geometry of every observer-target pair for states ``x`` ``(B, N, 3)``."""
    x = np.asarray(x, dtype=float)
    n = x.shape[-2]
    cos_t, sin_t = np.cos(x[..., 2]), np.sin(x[..., 2])
    fwd, left = camera.offset_m
    cx = x[..., 0] + fwd * cos_t - left * sin_t
    cy = x[..., 1] + fwd * sin_t + left * cos_t
    dx = x[:, None, :, 0] - cx[:, :, None]  # [b, i, j]
    dy = x[:, None, :, 1] - cy[:, :, None]
    rho = np.hypot(dx, dy)
    others = ~np.eye(n, dtype=bool)[None] & (rho >= COINCIDENT_DISTANCE)
    rho = np.where(others, rho, np.inf)
    angle = np.where(others, wrap(np.arctan2(dy, dx) - x[..., 2][..., None] - camera.yaw), 0.0)
    in_view = others.copy()
    if not camera.full_circle:
        in_view &= np.abs(angle) <= 0.5 * camera.fov + BOUNDARY_TOL
    visible = in_view
    if camera.occlusion and n > 2:
        visible = in_view & ~occluded(dx, dy, rho, camera.body_radius_m)
    width = np.where(others, camera.marker_width_px(angle, np.where(others, rho, 1.0)), 0.0)
    bearing = np.where(others, wrap(angle + camera.yaw), 0.0)
    return CameraView(angle, bearing, rho, in_view, visible, width)


def occluded(dx: np.ndarray, dy: np.ndarray, rho: np.ndarray, radius: float) -> np.ndarray:
    """``(B, N, N)``: the line of sight ``i -> j`` passes through a third robot's body disc.

    ``dx, dy, rho``: ``(B, N, N)`` vectors and ranges from camera ``i`` to robot ``j``'s centre.
    """
    n = dx.shape[-1]
    safe = np.where(np.isfinite(rho), rho, 1.0)
    # t[b, i, j, k] = <d_ij, d_ik>/rho_ij ; perp = cross(d_ij, d_ik)/rho_ij
    t = (dx[..., :, None] * dx[..., None, :] + dy[..., :, None] * dy[..., None, :]) / safe[
        ..., None
    ]
    perp = (dx[..., :, None] * dy[..., None, :] - dy[..., :, None] * dx[..., None, :]) / safe[
        ..., None
    ]
    third = ~np.eye(n, dtype=bool)  # k != j
    third = third[None, None] & ~np.eye(n, dtype=bool)[None, :, None, :]  # and k != i
    blocks = (t > 0) & (t < rho[..., None]) & (np.abs(perp) < radius) & third
    blocks &= np.isfinite(rho[..., None, :])  # k not coincident with the camera
    return blocks.any(axis=-1)
