"""Keeping identities of anonymous camera detections: tracks predicted by odometry, matched.

Each robot keeps one track per neighbour slot: the neighbour's position and velocity in the
robot's own odometry frame (its pose dead-reckoned from the ``[v, omega]`` it measured, by the
exact arc). At each image the tracks are predicted (constant velocity), each detection's
position is formed from its measured bearing and monocular range, and detections are matched to
tracks greedily by the normalised distance::

    c_kd = (wrap(beta_d - beta_k_pred) / gate)^2 + (log(rho_d / rho_k_pred) / gate_log_range)^2

smallest first, ``c <= 1`` only (a gate). Every robot keeps a track of *every* other robot (a
camera sees non-neighbours too, and their detections must be claimed by their own tracks rather
than stolen by a neighbour's); the neighbour slots are read from the neighbours' tracks. A
matched track is corrected by an alpha-beta filter whose gains along the line of sight are
``RADIAL_FACTOR`` times those across it (monocular ranges are far noisier than bearings); an
unmatched one coasts on its prediction (its slot is not seen in that image) and its gates widen
with the time it has coasted (``GROWTH_MPS``); track speeds are capped at ``MAX_SPEED_MPS``.

Identities are given at the start (the true poses at ``t = 0``, as a start-up handshake would
give them, and the common forward speed). Works for any graph as long as neighbours are seen
often enough for the predictions to stay inside the gates; two robots that stay on one line of
sight for long can swap (measured in docs/CAMERAS.md).
"""

from __future__ import annotations

import numpy as np

from circform.angles import wrap
from circform.dynamics import arc_step
from circform.errors import require_positive

ALPHA = 0.5
"""Position gain of the alpha-beta track filter."""
BETA = 0.05
"""Velocity gain of the alpha-beta track filter."""
RADIAL_FACTOR = 0.2
"""Gains along the line of sight (range) relative to those across it (bearing)."""
GROWTH_MPS = 0.2
"""Growth rate (m/s) of a coasting track's position uncertainty; it widens the track's gates."""
MAX_SPEED_MPS = 1.0
"""Largest neighbour speed a track may hold."""


class Associator:
    """Tracks of every robot's neighbours; see the module docstring."""

    def __init__(self, *, gate_deg: float = 15.0, gate_log_range: float = 0.4) -> None:
        self.gate = np.radians(require_positive("sensing.gate_deg", gate_deg))
        self.gate_log_range = require_positive("sensing.gate_log_range", gate_log_range)
        self.gate_deg = float(gate_deg)

    def start(self, x0: np.ndarray, table: np.ndarray, speed_mps: float = 0.0) -> None:
        """Tracks at the true robots of ``x0`` ``(B, N, 3)``, moving at ``speed_mps`` along
        their headings (the start-up handshake); odometry frame = world at 0."""
        n = x0.shape[1]
        self.table = table
        self.others = ~np.eye(n, dtype=bool)  # track j of robot i, j != i
        self.pose = x0.copy()
        self.pos = np.broadcast_to(x0[:, None, :, :2], (x0.shape[0], n, n, 2)).copy()
        speed = np.full(x0.shape[:2], speed_mps)
        vel = np.stack([speed * np.cos(x0[..., 2]), speed * np.sin(x0[..., 2])], axis=-1)
        self.vel = np.broadcast_to(vel[:, None], self.pos.shape).copy()
        self.t_last: float | None = None
        self.coast = np.zeros(self.pos.shape[:3])  # seconds since the track was last matched

    def update(
        self, t: float, det: dict, rho: np.ndarray, u_applied: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Match one image's detections to the tracks; ``(bearing, valid, range)`` per slot of
        the graph's neighbour table."""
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
        self.coast = self.coast + dt
        spread = (GROWTH_MPS * self.coast / rho_pred)[..., None]
        gate_b = np.maximum(self.gate, np.arctan(spread))
        db = wrap(det["bearing"][:, :, None, :] - beta_pred[..., None]) / gate_b
        dl = np.log(safe_rho[:, :, None, :] / rho_pred[..., None]) / (self.gate_log_range + spread)
        cost = db**2 + dl**2
        slot = self.others[None, :, :, None]
        cost = np.where(valid_d[:, :, None, :] & slot & (cost <= 1.0), cost, np.inf)
        pick = _greedy(cost)  # (B, N, K), -1 unmatched
        matched = pick >= 0
        safe_pick = np.where(matched, pick, 0)
        bearing = np.take_along_axis(det["bearing"], safe_pick, -1)
        srho = np.take_along_axis(safe_rho, safe_pick, -1)
        ang = heading + bearing
        z = own + srho[..., None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        resid = np.where(matched[..., None], z - self.pos, 0.0)
        # monocular ranges are much noisier than bearings: trust the line of sight less
        los = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        radial = (resid * los).sum(axis=-1, keepdims=True) * los
        tangential = resid - radial
        self.pos = self.pos + ALPHA * tangential + RADIAL_FACTOR * ALPHA * radial
        if dt > 0:
            self.vel = self.vel + (BETA / dt) * (tangential + RADIAL_FACTOR * radial)
        self.coast = np.where(matched, 0.0, self.coast)
        speed = np.hypot(self.vel[..., 0], self.vel[..., 1])
        self.vel = self.vel * np.minimum(1.0, MAX_SPEED_MPS / np.maximum(speed, 1e-12))[..., None]
        # the graph's neighbour slots from the tracks of those robots
        tab = np.where(self.table >= 0, self.table, 0)
        seen = np.take_along_axis(matched, tab[None].repeat(matched.shape[0], 0), -1)
        seen &= (self.table >= 0)[None]
        slot_b = np.take_along_axis(bearing, tab[None].repeat(matched.shape[0], 0), -1)
        slot_r = np.take_along_axis(srho, tab[None].repeat(matched.shape[0], 0), -1)
        return np.where(seen, slot_b, 0.0), seen, np.where(seen, slot_r, np.inf)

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
