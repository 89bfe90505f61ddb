"""Compiled association mode of the camera (``identity = "associate"``, ``association = "kalman"``).

What :class:`~circform.sensing.camera_association.KalmanAssociator` does for the whole batch at
once, done per trial and per observer inside the camera kernel (:mod:`~circform.fast.camera_lanes`
calls :func:`associate_observer` for each robot's image, lane by lane), in the same order:

1. dead-reckon the observer's odometry pose by the exact arc of its last command over the time
   since the last image; predict every track (constant velocity, white acceleration
   ``ACCEL_MPS2``), its covariance capped (``MAX_STD_M``, the speed);
2. each detection as a position from its bearing and monocular range, with the covariance the
   camera model derives; per track-detection pair the Mahalanobis distance ``d^2`` and the cost
   ``min(d^2 + ln(det S / det R), gate^2)`` (``gate^2`` when out of the gate or not a pair);
3. the minimum-cost joint assignment by enumerating the permutations in the order
   ``itertools.permutations`` yields them, summing each in row order and keeping the first
   minimum: the reference's choice, ties included, whenever the costs are equal to the bit (at
   an exact tie of two different cost vectors round-off may decide otherwise; such ties need
   equal sums of different numbers and were not met in the tested seeds);
4. a pair is kept when ``d < gate``; tracks whose assignment a swap would change by less than
   ``ambiguity`` are held; the matched tracks get the Kalman update, every track the speed cap;
5. the image's columns are rewritten from detections to tracks (column ``k``: the detection
   track ``k`` took, seen only when matched), so the law then reads robot ``i``'s neighbour
   slots exactly as with identified detections.

Arrays of a chunk of ``L`` trials (lane last): ``pose (3, N, L)`` odometry poses, ``trk (4, N,
N, L)`` track states ``[x, y, vx, vy]`` of observer ``i``'s track of robot ``k``, ``cov (4, 4, N,
N, L)``. ``ap`` (:func:`associate_params`): ``[gate^2, ambiguity, speed, accel^2, pixel std,
extra bearing std (rad), width noise, marker diameter, vmax]``.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from numba import njit

from circform.dynamics import ARC_SMALL_TURN
from circform.fast.trig import EXACT_MATH, wrap_angle
from circform.sensing.camera_association import (
    ACCEL_MPS2,
    BEARING_FLOOR_RAD,
    MAX_SPEED_MPS,
    MAX_STD_M,
    RANGE_FLOOR,
)

_OPTS = {"cache": True, "fastmath": EXACT_MATH, "error_model": "numpy"}
_MAX_VAR = MAX_STD_M * MAX_STD_M


def associate_params(sensor) -> np.ndarray:
    """The ``ap`` vector of a camera sensor in association mode (module docstring)."""
    kalman, cam = sensor.associator, sensor.camera
    vmax = kalman.speed if kalman.speed > 0 else MAX_SPEED_MPS
    values = [
        kalman.gate_sigma**2, kalman.ambiguity, kalman.speed, ACCEL_MPS2**2,
        cam.pixel_noise_std(), math.radians(cam.noise_deg), cam.width_noise_px,
        cam.marker_diameter_m, vmax,
    ]  # fmt: skip
    return np.array(values, dtype=np.float64)


def permutations(n: int) -> np.ndarray:
    """``(n!, n)`` every permutation of ``range(n)``, in ``itertools.permutations`` order."""
    return np.array(list(itertools.permutations(range(n))), dtype=np.int64)


@njit(**_OPTS)
def associate_work(n, lanes):
    """Scratch of :func:`associate_observer` for ``n`` robots (one chunk's, reused), and the
    detections' monocular ranges ``(n, lanes)``."""
    return (
        np.empty((n, n)), np.empty((n, n)), np.empty((4, n, n)), np.empty((2, n, n)),
        np.empty(n, dtype=np.int64), np.empty(n, dtype=np.bool_), np.empty((4, n)),
        np.empty((n, lanes)), np.empty((3, 4, 4)), np.empty(n, dtype=np.bool_),
        np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64), np.empty(n + 1),
    )  # fmt: skip


def chunk_tracks(sensor, batch: int, lanes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The associator's start-up tracks (set by ``sensor.reset``) laid out ``(C, ..., L)``, the
    last chunk padded with copies of the last trial."""
    kalman = sensor.associator
    count = -(-batch // lanes)
    fill = count * lanes - batch

    def lay(a: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
        a = np.concatenate([a, np.repeat(a[-1:], fill, axis=0)])
        a = a.reshape(count, lanes, *a.shape[1:])
        return np.ascontiguousarray(a.transpose(0, *axes, 1))

    pose = lay(kalman.pose, (3, 2))  # (B, N, 3) -> (C, 3, N, L)
    trk = lay(kalman.state, (4, 2, 3))  # (B, N, N, 4) -> (C, 4, N, N, L)
    cov = lay(kalman.cov, (4, 5, 2, 3))  # (B, N, N, 4, 4) -> (C, 4, 4, N, N, L)
    return pose, trk, cov


@njit(**_OPTS)
def _predict(i, lane, dt, trk, cov, ap, m4):
    """Constant-velocity prediction of observer ``i``'s tracks over ``dt`` (``dt > 0``);
    ``m4 (3, 4, 4)`` scratch."""
    n = trk.shape[1]
    q = ap[3]
    vmax = ap[8]
    g3 = dt**3 / 3.0
    g2 = dt**2 / 2.0
    for k in range(n):
        if k == i:
            continue
        trk[0, i, k, lane] = trk[0, i, k, lane] + dt * trk[2, i, k, lane]
        trk[1, i, k, lane] = trk[1, i, k, lane] + dt * trk[3, i, k, lane]
        p, fp, fpf = m4[0], m4[1], m4[2]
        for a in range(4):
            for b in range(4):
                p[a, b] = cov[a, b, i, k, lane]
                fp[a, b] = p[a, b]
        for b in range(4):  # F P
            fp[0, b] = p[0, b] + dt * p[2, b]
            fp[1, b] = p[1, b] + dt * p[3, b]
        for a in range(4):  # F P F'
            for b in range(4):
                fpf[a, b] = fp[a, b]
        for a in range(4):
            fpf[a, 0] = fp[a, 0] + dt * fp[a, 2]
            fpf[a, 1] = fp[a, 1] + dt * fp[a, 3]
        fpf[0, 0] += q * g3
        fpf[1, 1] += q * g3
        fpf[0, 2] += q * g2
        fpf[2, 0] += q * g2
        fpf[1, 3] += q * g2
        fpf[3, 1] += q * g2
        fpf[2, 2] += q * dt
        fpf[3, 3] += q * dt
        scale = p[0]  # (p is spent)
        for a in range(4):
            cap = _MAX_VAR if a < 2 else vmax * vmax
            scale[a] = math.sqrt(min(1.0, cap / max(fpf[a, a], 1e-300)))
        for a in range(4):
            for b in range(4):
                cov[a, b, i, k, lane] = fpf[a, b] * scale[a] * scale[b]


@njit(**_OPTS)
def _assign(cost, perms, pick, used, col, nxt, part):
    """The minimum-total-cost permutation (row ``r`` takes column ``pick[r]``): the first
    minimum, in ``perms`` order (lexicographic), of the totals summed row by row.

    With every cost ``>= 0`` a depth-first walk in the same order with the same prefix sums
    (so the same totals, bit for bit) skips a branch whose prefix already reaches the best total
    (adding costs ``>= 0`` never lowers a rounded sum, so no skipped total is strictly smaller):
    the same pick as the full enumeration, which runs otherwise. ``used, col, nxt, part``:
    scratch of ``n`` (``part``: ``n + 1``)."""
    n = cost.shape[0]
    nonneg = True
    for r in range(n):
        for c in range(n):
            nonneg = nonneg and cost[r, c] >= 0.0
    best = np.inf
    if not nonneg:
        bp = 0
        for p in range(perms.shape[0]):
            total = cost[0, perms[p, 0]]
            for r in range(1, n):
                total += cost[r, perms[p, r]]
            if total < best:
                best = total
                bp = p
        for r in range(n):
            pick[r] = perms[bp, r]
        return
    for c in range(n):
        used[c] = False
        pick[c] = perms[0, c]  # no total below inf (e.g. an infinite gate): the first, as argmin
    part[0] = 0.0
    d = 0
    nxt[0] = 0
    while d >= 0:
        c = nxt[d]
        while c < n and used[c]:
            c += 1
        if c == n:  # depth d exhausted: back up
            d -= 1
            if d >= 0:
                used[col[d]] = False
                nxt[d] = col[d] + 1
            continue
        total = part[d] + cost[d, c]
        nxt[d] = c + 1
        if d == n - 1:
            if total < best:
                best = total
                for r in range(d):
                    pick[r] = col[r]
                pick[d] = c
        elif total < best:
            col[d] = c
            used[c] = True
            part[d + 1] = total
            d += 1
            nxt[d] = 0


@njit(**_OPTS)
def _ambiguous(k1, cost, pick, miss, margin):
    """Whether track ``k1``'s assignment a swap with another track changes by < ``margin``."""
    n = cost.shape[0]
    own1 = cost[k1, pick[k1]] if pick[k1] >= 0 else miss
    for k2 in range(n):
        if k2 == k1 or (pick[k1] < 0 and pick[k2] < 0):
            continue
        own2 = cost[k2, pick[k2]] if pick[k2] >= 0 else miss
        o12 = cost[k1, pick[k2]] if pick[k2] >= 0 else miss
        o21 = cost[k2, pick[k1]] if pick[k1] >= 0 else miss
        swap = o12 + o21 - own1 - own2
        if swap < margin and (o12 < miss or o21 < miss):
            return True
    return False


@njit(**_OPTS)
def associate_observer(
    i, lane, dt, v, omega_i, vis, bms, wid, tqs, rr, f, pinhole, pose, trk, cov, ap, perms, work,
):  # fmt: skip
    """Observer ``i``'s image in ``lane``: detections (columns ``j`` of ``vis, bms, wid, tqs``,
    ranges ``rr``) matched to its tracks, and the columns rewritten by track (module docstring).
    ``dt``: seconds since the last image (0 at the first); ``omega_i``: its last command."""
    n = vis.shape[0]
    cost, d2, sinv, res, pick, matched, col = work[:7]
    gate2, margin, speed = ap[0], ap[1], ap[2]
    pix, extra, sig_w, marker = ap[4], ap[5], ap[6], ap[7]
    if dt > 0:  # the odometry pose by the exact arc, then the tracks' prediction
        th = pose[2, i, lane]
        a = omega_i * dt
        half = 0.5 * a
        factor = 1.0 - half * half / 6.0 if abs(a) < ARC_SMALL_TURN else math.sin(half) / half
        chord = v * dt * factor
        pose[0, i, lane] = pose[0, i, lane] + chord * math.cos(th + half)
        pose[1, i, lane] = pose[1, i, lane] + chord * math.sin(th + half)
        pose[2, i, lane] = wrap_angle(th + a)
        _predict(i, lane, dt, trk, cov, ap, work[8])
    ox, oy, oth = pose[0, i, lane], pose[1, i, lane], pose[2, i, lane]
    for k in range(n):
        for d in range(n):
            cost[k, d] = gate2
            d2[k, d] = np.inf
    for d in range(n):
        if d == i or not vis[d, lane]:
            continue
        rho = rr[d, lane]
        ang = oth + bms[d, lane]
        c, s = math.cos(ang), math.sin(ang)
        zx, zy = ox + rho * c, oy + rho * s
        tq = tqs[d, lane]
        ppr = f * (1.0 + tq * tq) if pinhole else f
        pixel = pix / ppr
        sb = rho * max(math.sqrt(pixel * pixel + extra * extra), BEARING_FLOOR_RAD)
        sr = max(rho * rho * sig_w / (marker * ppr), RANGE_FLOOR * rho)
        sr2, sb2 = sr * sr, sb * sb
        r00 = sr2 * (c * c) + sb2 * (s * s)
        r01 = sr2 * (c * s) + sb2 * (-s * c)
        r11 = sr2 * (s * s) + sb2 * (c * c)
        det_r = max(r00 * r11 - r01 * r01, 1e-300)
        for k in range(n):
            if k == i:
                continue
            s00 = cov[0, 0, i, k, lane] + r00
            s01 = cov[0, 1, i, k, lane] + r01
            s10 = cov[1, 0, i, k, lane] + r01
            s11 = cov[1, 1, i, k, lane] + r11
            det = s00 * s11 - s01 * s10
            i00, i01, i10, i11 = s11 / det, -s01 / det, -s10 / det, s00 / det
            ex = zx - trk[0, i, k, lane]
            ey = zy - trk[1, i, k, lane]
            m2 = ex * (i00 * ex + i01 * ey) + ey * (i10 * ex + i11 * ey)
            sinv[0, k, d], sinv[1, k, d], sinv[2, k, d], sinv[3, k, d] = i00, i01, i10, i11
            res[0, k, d], res[1, k, d] = ex, ey
            if math.isfinite(m2):
                d2[k, d] = m2
                if m2 < gate2:
                    cost[k, d] = min(m2 + math.log(det / det_r), gate2)
    _assign(cost, perms, pick, *work[9:])
    for k in range(n):  # the validation gate is on d^2 alone
        matched[k] = d2[k, pick[k]] < gate2
    for k in range(n):
        if not matched[k]:
            pick[k] = -1
    if margin > 0:
        for k in range(n):
            matched[k] = matched[k] and not _ambiguous(k, cost, pick, gate2, margin)
        for k in range(n):
            if not matched[k]:
                pick[k] = -1
    for k in range(n):
        if k == i:
            continue
        if matched[k]:  # Kalman update: gain K = P H' S^-1, x += K r, P -= K H P
            d = pick[k]
            i00, i01, i10, i11 = sinv[0, k, d], sinv[1, k, d], sinv[2, k, d], sinv[3, k, d]
            ex, ey = res[0, k, d], res[1, k, d]
            p, g = work[8][0], work[8][1]
            for a in range(4):
                for b in range(4):
                    p[a, b] = cov[a, b, i, k, lane]
            for a in range(4):
                g[a, 0] = p[a, 0] * i00 + p[a, 1] * i10
                g[a, 1] = p[a, 0] * i01 + p[a, 1] * i11
            for a in range(4):
                trk[a, i, k, lane] = trk[a, i, k, lane] + (g[a, 0] * ex + g[a, 1] * ey)
            for a in range(4):
                for b in range(4):
                    new_ab = p[a, b] - (g[a, 0] * p[0, b] + g[a, 1] * p[1, b])
                    new_ba = p[b, a] - (g[b, 0] * p[0, a] + g[b, 1] * p[1, a])
                    cov[a, b, i, k, lane] = 0.5 * (new_ab + new_ba)
        if speed > 0:
            vx, vy = trk[2, i, k, lane], trk[3, i, k, lane]
            scale = min(1.0, speed / max(math.hypot(vx, vy), 1e-12))
            trk[2, i, k, lane] = vx * scale
            trk[3, i, k, lane] = vy * scale
    for d in range(n):  # the columns by track
        col[0, d], col[1, d], col[2, d], col[3, d] = bms[d, lane], wid[d, lane], tqs[d, lane], 0.0
    for k in range(n):
        d = pick[k]
        seen = matched[k] and k != i
        vis[k, lane] = seen
        if seen:
            bms[k, lane], wid[k, lane], tqs[k, lane] = col[0, d], col[1, d], col[2, d]
