"""Keeping identities of anonymous camera detections: tracks predicted by odometry, matched.

Each robot keeps one track per neighbour slot: the neighbour's position and velocity in the
robot's own odometry frame (its pose dead-reckoned from the ``[v, omega]`` it measured, by the
exact arc). At each image the tracks are predicted (constant velocity), each detection's
position is formed from its measured bearing and monocular range, and detections are matched to
tracks greedily by the normalised distance::

    c_kd = (wrap(beta_d - beta_k_pred) / gate)^2 + (log(rho_d / rho_k_pred) / gate_log_range)^2

smallest first, ``c <= 1`` only (a gate). A matched track is corrected by an alpha-beta filter;
an unmatched one coasts on its prediction (its slot is not seen in that image). Identities are
given at the start (the true neighbours at ``t = 0``, as a start-up handshake or marker read would
give them). Works for any graph as long as neighbours are seen often enough for the predictions
to stay inside the gate; two neighbours that stay on the same line of sight for long can swap.
"""

from __future__ import annotations

import numpy as np

from circform.angles import wrap
from circform.dynamics import arc_step
from circform.errors import require_positive

ALPHA = 0.5
"""Position gain of the alpha-beta track filter."""
BETA = 0.2
"""Velocity gain of the alpha-beta track filter."""


class Associator:
    """Tracks of every robot's neighbours; see the module docstring."""

    def __init__(self, *, gate_deg: float = 15.0, gate_log_range: float = 0.4) -> None:
        self.gate = np.radians(require_positive("sensing.gate_deg", gate_deg))
        self.gate_log_range = require_positive("sensing.gate_log_range", gate_log_range)
        self.gate_deg = float(gate_deg)

    def start(self, x0: np.ndarray, table: np.ndarray) -> None:
        """Tracks at the true neighbours of ``x0`` ``(B, N, 3)``; odometry frame = world at 0."""
        slot = table >= 0
        safe = np.where(slot, table, 0)
        self.table = table
        self.pose = x0.copy()
        self.pos = x0[:, safe, :2].copy()  # (B, N, K, 2)
        self.vel = np.zeros_like(self.pos)
        self.t_last: float | None = None

    def update(
        self, t: float, det: dict, rho: np.ndarray, u_applied: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Match one image's detections to the tracks; ``(bearing, valid, range)`` per slot."""
        dt = 0.0 if self.t_last is None else t - self.t_last
        self.t_last = t
        if u_applied is not None and dt > 0:
            self.pose = arc_step(self.pose, u_applied[..., 1], u_applied[..., 0], dt)
        self.pos = self.pos + self.vel * dt
        own = self.pose[:, :, None, :2]
        heading = self.pose[:, :, None, 2]
        rel = self.pos - own
        beta_pred = np.arctan2(rel[..., 1], rel[..., 0]) - heading  # (B, N, K)
        rho_pred = np.maximum(np.hypot(rel[..., 0], rel[..., 1]), 1e-6)
        valid_d = det["valid"]
        safe_rho = np.where(valid_d, rho, 1.0)
        db = wrap(det["bearing"][:, :, None, :] - beta_pred[..., None]) / self.gate
        dl = np.log(safe_rho[:, :, None, :] / rho_pred[..., None]) / self.gate_log_range
        cost = db**2 + dl**2
        slot = (self.table >= 0)[None, :, :, None]
        cost = np.where(valid_d[:, :, None, :] & slot & (cost <= 1.0), cost, np.inf)
        pick = _greedy(cost)  # (B, N, K), -1 unmatched
        matched = pick >= 0
        safe_pick = np.where(matched, pick, 0)
        bearing = np.take_along_axis(det["bearing"], safe_pick, -1)
        srho = np.take_along_axis(safe_rho, safe_pick, -1)
        ang = heading + bearing
        z = own + srho[..., None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        resid = np.where(matched[..., None], z - self.pos, 0.0)
        self.pos = self.pos + ALPHA * resid
        if dt > 0:
            self.vel = self.vel + (BETA / dt) * resid
        return np.where(matched, bearing, 0.0), matched, np.where(matched, srho, np.inf)

    def describe(self) -> dict:
        return {"gate_deg": self.gate_deg, "gate_log_range": self.gate_log_range}


def _greedy(cost: np.ndarray) -> np.ndarray:
    """Greedy assignment on ``(B, N, K, D)`` costs, cheapest pair first; ``(B, N, K)`` picks."""
    cost = cost.copy()
    b, n, k, d = cost.shape
    pick = np.full((b, n, k), -1, dtype=np.int64)
    flat = cost.reshape(b, n, k * d)
    bi, ni = np.meshgrid(np.arange(b), np.arange(n), indexing="ij")
    for _ in range(min(k, d)):
        best = np.argmin(flat, axis=-1)
        ok = np.isfinite(np.take_along_axis(flat, best[..., None], -1)[..., 0])
        if not ok.any():
            break
        ks, ds = np.divmod(best, d)
        pick[bi[ok], ni[ok], ks[ok]] = ds[ok]
        view = flat.reshape(b, n, k, d)
        view[bi[ok], ni[ok], ks[ok], :] = np.inf
        view[bi[ok], ni[ok], :, ds[ok]] = np.inf
    return pick
