"""Keeping identities of anonymous camera detections: tracks predicted by odometry, matched.

Every robot keeps a track of *every* other robot (a camera sees non-neighbours too, and their
detections must be claimed by their own tracks rather than stolen by a neighbour's), in its own
odometry frame (its pose dead-reckoned from the ``[v, omega]`` it measured, by the exact arc); the
graph's neighbour slots are read from the neighbours' tracks. Identities are given at the start
(the true poses at ``t = 0``, as a start-up handshake would give them, and the common forward
speed). Two associators (``[sensing] association``):

- ``"kalman"`` (:class:`KalmanAssociator`, the default): Kalman tracks with covariances, the
  detections of an image assigned to the tracks jointly (the minimum total Mahalanobis cost with
  the likelihood's ``ln det S`` term), and a track whose assignment a swap with another track
  would barely change (``ambiguity``) is held: not corrected and not reported in that image.
- ``"greedy"`` (:class:`Associator`): alpha-beta tracks and greedy matching by the normalised
  distance::

      c_kd = (wrap(beta_d - beta_k_pred) / gate)^2 + (log(rho_d / rho_k_pred) / gate_log_range)^2

  smallest first, ``c <= 1`` only (a gate). The filter's gains along the line of sight are
  ``RADIAL_FACTOR`` times those across it (monocular ranges are far noisier than bearings); an
  unmatched track coasts on its prediction and its gates widen with the time it has coasted
  (``GROWTH_MPS``); track speeds are capped at ``MAX_SPEED_MPS``.

Both keep identities through a scripted crossing (tested). In closed loop on the ring the robots'
transients put non-neighbours on a neighbour's line of sight at similar monocular ranges and
tracks swap; docs/CAMERAS.md has the measured mislabel and convergence fractions.
"""

from __future__ import annotations

import itertools
from typing import Any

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
        # which robot's marker each track took (-1: none; a false detection's truth is -1 too)
        self.assigned = np.where(matched, np.take_along_axis(det["truth"], safe_pick, -1), -1)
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
        return {
            "association": "greedy",
            "gate_deg": self.gate_deg,
            "gate_log_range": self.gate_log_range,
        }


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


ACCEL_MPS2 = 0.3
"""Process noise of the Kalman tracks: the largest lateral acceleration of a robot, ``v omega``
at 0.2 m/s and 1.5 rad/s (white acceleration of this standard deviation)."""
RANGE_FLOOR = 0.05
"""Relative floor of a monocular range's standard deviation (model error beyond the width noise)."""
BEARING_FLOOR_RAD = 1e-3
"""Floor of a bearing's standard deviation (rad): a noise-free camera still has model error."""
MAX_STD_M = 2.0
"""Cap of a coasting track's position standard deviation (m), so that it can be re-acquired."""
MAX_PERMUTATION_SIZE = 7
"""Largest assignment solved by enumerating permutations (7! = 5040); larger ones by SciPy."""


class KalmanAssociator:
    """Identities by Kalman tracks and a global assignment per image (``association =
    "kalman"``, the default).

    Every robot keeps a track of every other robot in its own odometry frame: position and
    velocity with a 4 x 4 covariance, predicted by a constant-velocity model with white
    acceleration of ``ACCEL_MPS2`` (a robot turning at ``omega`` accelerates by ``v omega``). A
    detection is a position from its bearing and monocular range, with the covariance the camera
    model derives (``rho sigma_beta`` across the line of sight, ``sigma_rho`` along it, at least
    ``RANGE_FLOOR rho``). Per image the detections are assigned to the tracks *jointly*: the
    assignment that minimises the total cost ``d^2 + ln(det S / det R)`` (the Mahalanobis distance
    ``d^2 = r' S^-1 r`` and the likelihood's normalisation, so that a vague coasting track does not
    outbid a sharp one), clipped at ``gate^2``, the cost of leaving a track unassigned; exact, by
    enumerating permutations (SciPy's shortest augmenting path beyond ``MAX_PERMUTATION_SIZE``).
    Its pairs below the clip are kept; then the tracks left over take the detections left over
    within their validation gate ``d < gate`` (on ``d`` alone: a vague track whose cost was
    clipped still takes a detection nobody else explains, which re-acquires lost robots),
    smallest ``d`` first (:func:`_reacquire`: a clipped pair ties with a miss, so the solver's
    order would decide otherwise).
    Ambiguity: when exchanging two tracks' detections (or handing a track's detection to another)
    costs less than ``ambiguity`` more, both tracks are held (they coast, and their slots are not
    seen in that image) until the robots separate. A coasting track grows its covariance (capped
    at ``MAX_STD_M``). The known common speed ``speed_mps`` caps each track's speed.
    """

    def __init__(self, camera: Any, *, gate_sigma: float = 4.0, ambiguity: float = 4.0) -> None:
        self.camera = camera
        self.gate_sigma = require_positive("sensing.gate_sigma", gate_sigma)
        self.ambiguity = require_positive("sensing.ambiguity", ambiguity, allow_zero=True)

    def start(self, x0: np.ndarray, table: np.ndarray, speed_mps: float = 0.0) -> None:
        """Tracks at the true robots of ``x0`` (the start-up handshake), as :class:`Associator`."""
        b, n = x0.shape[:2]
        self.table = table
        self.speed = float(speed_mps)
        self.others = ~np.eye(n, dtype=bool)
        self.pose = x0.copy()
        speed = np.full((b, n), speed_mps)
        vel = np.stack([speed * np.cos(x0[..., 2]), speed * np.sin(x0[..., 2])], axis=-1)
        state = np.concatenate([x0[..., :2], vel], axis=-1)  # (B, N, 4) world = odometry at 0
        self.state = np.broadcast_to(state[:, None], (b, n, n, 4)).copy()
        cov = np.diag([1e-4, 1e-4, 1e-2, 1e-2])
        self.cov = np.broadcast_to(cov, (b, n, n, 4, 4)).copy()
        self.t_last: float | None = None
        self.assigned = np.full((b, n, n), -1)

    def _predict(self, dt: float) -> None:
        if dt <= 0:
            return
        f = np.eye(4)
        f[0, 2] = f[1, 3] = dt
        q = ACCEL_MPS2**2
        g = np.zeros((4, 4))
        g[0, 0] = g[1, 1] = dt**3 / 3
        g[0, 2] = g[2, 0] = g[1, 3] = g[3, 1] = dt**2 / 2
        g[2, 2] = g[3, 3] = dt
        self.state = self.state @ f.T
        cov = f @ self.cov @ f.T + q * g
        # a robot's position is never less known than "somewhere within MAX_STD_M": cap the
        # variances (scaling rows and columns keeps the covariance positive definite)
        var = np.diagonal(cov, axis1=-2, axis2=-1)
        vmax = self.speed if self.speed > 0 else MAX_SPEED_MPS
        cap = np.array([MAX_STD_M**2, MAX_STD_M**2, vmax**2, vmax**2])
        scale = np.sqrt(np.minimum(1.0, cap / np.maximum(var, 1e-300)))
        self.cov = cov * scale[..., :, None] * scale[..., None, :]

    def update(
        self, t: float, det: dict, rho: np.ndarray, u_applied: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Assign one image's detections to the tracks; ``(bearing, valid, range)`` per slot."""
        dt = 0.0 if self.t_last is None else t - self.t_last
        self.t_last = t
        if u_applied is not None and dt > 0:
            self.pose = arc_step(self.pose, u_applied[..., 1], u_applied[..., 0], dt)
        self._predict(dt)
        cam = self.camera
        valid_d = det["valid"]
        safe_rho = np.where(valid_d, rho, 1.0)
        ang = self.pose[..., 2:3] + det["bearing"]  # (B, N, D) odometry frame
        los = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        z = self.pose[:, :, None, :2] + safe_rho[..., None] * los  # (B, N, D, 2)
        sb = safe_rho * np.maximum(cam.bearing_noise_std(det["angle"]), BEARING_FLOOR_RAD)
        sr = np.maximum(cam.range_noise_std(det["angle"], safe_rho), RANGE_FLOOR * safe_rho)
        perp = np.stack([-los[..., 1], los[..., 0]], axis=-1)
        r_cov = sr[..., None, None] ** 2 * (los[..., :, None] * los[..., None, :])
        r_cov += sb[..., None, None] ** 2 * (perp[..., :, None] * perp[..., None, :])
        s = self.cov[:, :, :, None, :2, :2] + r_cov[:, :, None]  # (B, N, K, D, 2, 2)
        resid = z[:, :, None] - self.state[:, :, :, None, :2]
        s_inv = _inv2(s)
        d2 = np.einsum("...i,...ij,...j->...", resid, s_inv, resid)
        ok = valid_d[:, :, None, :] & self.others[None, :, :, None] & np.isfinite(d2)
        gate2 = self.gate_sigma**2
        # the likelihood's normalisation: a vague (coasting) track pays ln(det S / det R)
        spread = np.log(_det2(s) / np.maximum(_det2(r_cov), 1e-300)[:, :, None])
        cost = np.where(ok & (d2 < gate2), np.minimum(d2 + spread, gate2), gate2)
        pick = _assign(cost, gate2)  # (B, N, K) detection index or -1
        # the validation gate is on the Mahalanobis distance alone: a vague (coasting) track
        # whose likelihood cost was clipped at gate^2 still takes a detection nobody else
        # explains, which is how a lost robot is re-acquired
        pick = _reacquire(cost, np.where(ok, d2, np.inf), pick, gate2)
        matched = pick >= 0
        if self.ambiguity > 0:
            matched &= ~_ambiguous(cost, pick, gate2, self.ambiguity)
            pick = np.where(matched, pick, -1)
        safe_pick = np.maximum(pick, 0)
        # Kalman update of the matched tracks
        gather = safe_pick[..., None, None, None]
        s_k = np.take_along_axis(s_inv, gather.repeat(2, -2).repeat(2, -1), 3)[:, :, :, 0]
        r_k = np.take_along_axis(resid, safe_pick[..., None, None].repeat(2, -1), 3)[:, :, :, 0]
        gain = self.cov[..., :, :2] @ s_k  # (B, N, K, 4, 2)
        step = np.einsum("...ij,...j->...i", gain, r_k)
        self.state = np.where(matched[..., None], self.state + step, self.state)
        new_cov = self.cov - gain @ self.cov[..., :2, :]
        self.cov = np.where(matched[..., None, None], 0.5 * (new_cov + new_cov.swapaxes(-1, -2)),
                            self.cov)  # fmt: skip
        if self.speed > 0:
            vel = self.state[..., 2:]
            speed = np.hypot(vel[..., 0], vel[..., 1])
            scale = np.minimum(1.0, self.speed / np.maximum(speed, 1e-12))
            self.state[..., 2:] = vel * scale[..., None]
        self.assigned = np.where(matched, np.take_along_axis(det["truth"], safe_pick, -1), -1)
        bearing = np.take_along_axis(det["bearing"], safe_pick, -1)
        srho = np.take_along_axis(safe_rho, safe_pick, -1)
        tab = np.broadcast_to(
            np.where(self.table >= 0, self.table, 0), matched.shape[:1] + self.table.shape
        )
        seen = np.take_along_axis(matched, tab, -1) & (self.table >= 0)[None]
        slot_b = np.take_along_axis(bearing, tab, -1)
        slot_r = np.take_along_axis(srho, tab, -1)
        return np.where(seen, slot_b, 0.0), seen, np.where(seen, slot_r, np.inf)

    def describe(self) -> dict:
        return {"association": "kalman", "gate_sigma": self.gate_sigma, "ambiguity": self.ambiguity}


def _reacquire(cost: np.ndarray, d2: np.ndarray, pick: np.ndarray, gate2: float) -> np.ndarray:
    """The joint assignment's pairs below the gate (``cost < gate^2``) are kept; the tracks left
    over then take the detections left over within their validation gate (``d^2 < gate^2``),
    smallest ``d^2`` first (:func:`_greedy`). ``(B, N, K)`` picks (-1: none).

    A pair whose likelihood cost is clipped at ``gate^2`` costs what leaving the track out costs,
    so whether the joint assignment pairs it is a tie that only the solver's order (or round-off
    in other costs) decides; this second step decides it by one rule instead: a detection nobody
    else explains goes to the track within whose gate it is nearest."""
    safe = np.maximum(pick, 0)
    kept = (pick >= 0) & (np.take_along_axis(cost, safe[..., None], -1)[..., 0] < gate2)
    taken = np.zeros(cost.shape[:2] + cost.shape[3:], dtype=bool)
    bi, ni, ki = np.nonzero(kept)
    taken[bi, ni, pick[bi, ni, ki]] = True
    free = ~kept[..., :, None] & ~taken[:, :, None, :] & (d2 < gate2)
    late = _greedy(np.where(free, d2, np.inf))
    return np.where(kept, pick, late)


def _ambiguous(cost: np.ndarray, pick: np.ndarray, miss: float, margin: float) -> np.ndarray:
    """``(B, N, K)``: tracks whose assignment a swap with another track would change by less
    than ``margin`` in total cost (two detections exchanged, or one handed to a track that got
    none): which robot is which is not decided by this image."""
    b, n, k, d = cost.shape
    safe = np.maximum(pick, 0)
    own = np.where(pick >= 0, np.take_along_axis(cost, safe[..., None], -1)[..., 0], miss)
    # cost of track k1 taking k2's detection (miss if k2 has none): (B, N, K1, K2)
    other = np.take_along_axis(cost, np.broadcast_to(safe[:, :, None, :], (b, n, k, k)), -1)
    other = np.where((pick >= 0)[:, :, None, :], other, miss)
    swap = other + other.swapaxes(-1, -2) - own[..., :, None] - own[..., None, :]
    involved = (pick >= 0)[..., :, None] | (pick >= 0)[..., None, :]
    close = (swap < margin) & involved & ~np.eye(k, dtype=bool)
    # a pair of two unassigned-to-anyone-else tracks with cost == miss both ways is not a swap
    real = (other < miss) | (other.swapaxes(-1, -2) < miss)
    return np.any(close & real, axis=-1)


def _det2(m: np.ndarray) -> np.ndarray:
    return m[..., 0, 0] * m[..., 1, 1] - m[..., 0, 1] * m[..., 1, 0]


def _inv2(m: np.ndarray) -> np.ndarray:
    """Inverse of ``(..., 2, 2)`` matrices in closed form."""
    a, b, c, d = m[..., 0, 0], m[..., 0, 1], m[..., 1, 0], m[..., 1, 1]
    det = a * d - b * c
    out = np.stack([np.stack([d, -b], -1), np.stack([-c, a], -1)], -2)
    return out / det[..., None, None]


_PERMUTATIONS: dict[int, np.ndarray] = {}


def _assign(cost: np.ndarray, miss: float) -> np.ndarray:
    """Minimum-cost assignment of ``(B, N, K, D)`` costs, tracks to detections, each used at most
    once; a track left without a detection costs ``miss``, a detection left over nothing.
    Returns ``(B, N, K)`` detection picks (-1: none)."""
    b, n, k, d = cost.shape
    m = max(k, d)
    pad = np.zeros((b, n, m, m))
    pad[:, :, :k, :d] = cost
    pad[:, :, :k, d:] = miss  # a track paired with a padding column is unassigned
    if m <= MAX_PERMUTATION_SIZE:
        if m not in _PERMUTATIONS:
            _PERMUTATIONS[m] = np.array(list(itertools.permutations(range(m))), dtype=np.int64)
        perms = _PERMUTATIONS[m]  # (P, m): row r takes column perms[p, r]
        total = pad[:, :, np.arange(m)[None, :], perms].sum(axis=-1)  # (B, N, P)
        best = perms[np.argmin(total, axis=-1)][..., :k]  # (B, N, k)
    else:
        from scipy.optimize import linear_sum_assignment

        best = np.empty((b, n, k), dtype=np.int64)
        for bi in range(b):
            for ni in range(n):
                rows, cols = linear_sum_assignment(pad[bi, ni])
                best[bi, ni] = cols[np.argsort(rows)][:k]
    return np.where(best < d, best, -1)
