"""Compiled association mode of the camera (``identity = "associate"``, both associators).

What :class:`~circform.sensing.camera_association.KalmanAssociator` (``association =
"kalman"``) and :class:`~circform.sensing.camera_association.Associator` (``"greedy"``) do for
the whole batch at once, done per trial and per observer inside the camera kernel
(:mod:`~circform.fast.camera_lanes` calls :func:`associate_observer` for each robot's image, lane
by lane), in the same order. An image has ``D = N + F`` detection columns: robot ``j``'s marker
in column ``j < N``, false detections (``camera.false_rate > 0``) in columns ``N .. N+F-1``.

Kalman (:func:`kalman_observer`):

1. dead-reckon the observer's odometry pose by the exact arc of its last command over the time
   since the last image; predict every track (constant velocity, white acceleration
   ``ACCEL_MPS2``), its covariance capped (``MAX_STD_M``, the speed);
2. each detection as a position from its bearing and monocular range, with the covariance the
   camera model derives; per track-detection pair the Mahalanobis distance ``d^2`` and the cost
   ``min(d^2 + ln(det S / det R), gate^2)`` (``gate^2`` when out of the gate or not a pair), in an
   ``m x m`` matrix, ``m = max(N, D)``, padded as the reference pads it (a padding row costs 0,
   a padding column ``gate^2``);
3. the minimum-cost joint assignment (:mod:`~circform.fast.assignment`): for ``m <=
   MAX_PERMUTATION_SIZE`` the first minimum over the permutations in ``itertools.permutations``
   order (the reference's enumeration), beyond by the shortest augmenting path with SciPy's tie
   rules (the reference's ``linear_sum_assignment``); the same choice, ties included, whenever the
   costs are equal to the bit (an exact tie of two different cost vectors can round either way;
   such ties need equal sums of different numbers and were not met in the tested seeds);
4. the pairs below the clip (``cost < gate^2``) are kept, then the tracks left over take the
   detections left over with ``d < gate``, smallest ``d^2`` first (re-acquisition); tracks whose
   assignment a swap would change by less than ``ambiguity`` are held; the matched tracks get
   the Kalman update, every track the speed cap.

Greedy (:func:`greedy_observer`): the same odometry; alpha-beta tracks advanced by their
velocity; the normalised cost of the reference (bearing over the track's widened gate, log range
ratio), ``inf`` beyond 1; pairs taken cheapest first (the first in row-major order among equal
costs, as ``argmin`` of the flattened matrix), each track and detection once; the alpha-beta
correction of the matched tracks (across and along the line of sight), the speed cap. For speed
(the same pairs, ties and bits as the reference): the tracks' predictions and which detections
fall within a track's bearing gate are computed for every lane at once in branch-free passes
(:func:`_greedy_predict`), the exact cost (a division, a logarithm) only for those; the greedy
pairs come from one sort of the candidates (:func:`_cheapest_first`), not a rescan per pair.

Both then rewrite the image's columns from detections to tracks (column ``k``: the detection
track ``k`` took, seen only when matched), so the law then reads robot ``i``'s neighbour slots
exactly as with identified detections.

Arrays of a chunk of ``L`` trials (lane last): ``pose (3, N, L)`` odometry poses; Kalman: ``trk
(4, N, N, L)`` track states ``[x, y, vx, vy]`` of observer ``i``'s track of robot ``k``, ``cov (4,
4, N, N, L)``; greedy: ``trk (5, N, N, L)`` ``[x, y, vx, vy, seconds coasted]``, ``cov`` unused.
``ap`` (:func:`associate_params`): Kalman ``[gate^2, ambiguity, speed, accel^2, pixel std, extra
bearing std (rad), width noise, marker diameter, vmax]``; greedy ``[gate (rad), gate_log_range]``.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from numba import njit

from circform.dynamics import ARC_SMALL_TURN
from circform.fast.assignment import permutation_assign, shortest_path_assign
from circform.fast.trig import EXACT_MATH, wrap_angle
from circform.sensing.camera_association import (
    ACCEL_MPS2,
    ALPHA,
    BEARING_FLOOR_RAD,
    BETA,
    GROWTH_MPS,
    MAX_PERMUTATION_SIZE,
    MAX_SPEED_MPS,
    MAX_STD_M,
    RADIAL_FACTOR,
    RANGE_FLOOR,
)

_OPTS = {"cache": True, "fastmath": EXACT_MATH, "error_model": "numpy", "forceinline": True}
"""Inlined by LLVM into the calling kernel (no call across compiled libraries, so the bits do not
depend on Numba's cache; ``tests/test_cache_bits.py``)."""
_MAX_VAR = MAX_STD_M * MAX_STD_M
_GATE_SLACK = 1.0 + 1e-9
"""A bearing off by more than ``gate * _GATE_SLACK`` is out of the gate whatever the rounding of
``(off / gate)^2`` (a test without the division; the rest compute the reference's cost)."""
OFF, KALMAN, GREEDY = 0, 1, 2
"""Association modes of the kernel (the first item of its ``assoc`` tuple)."""
MODES = {"kalman": KALMAN, "greedy": GREEDY}


def associate_params(sensor) -> np.ndarray:
    """The ``ap`` vector of a camera sensor in association mode (module docstring)."""
    assoc, cam = sensor.associator, sensor.camera
    if sensor.association == "greedy":
        return np.array([assoc.gate, assoc.gate_log_range], dtype=np.float64)
    vmax = assoc.speed if assoc.speed > 0 else MAX_SPEED_MPS
    values = [
        assoc.gate_sigma**2, assoc.ambiguity, assoc.speed, ACCEL_MPS2**2,
        cam.pixel_noise_std(), math.radians(cam.noise_deg), cam.width_noise_px,
        cam.marker_diameter_m, vmax,
    ]  # fmt: skip
    return np.array(values, dtype=np.float64)


def detection_columns(sensor) -> int:
    """``D``: detection columns of an image, the markers and the false detections' slots."""
    cam = sensor.camera
    return sensor.table().shape[0] + (int(cam.max_false) if cam.false_rate > 0 else 0)


def permutations(n: int) -> np.ndarray:
    """``(n!, n)`` every permutation of ``range(n)``, in ``itertools.permutations`` order, for
    ``n <= MAX_PERMUTATION_SIZE``; a ``(1, 1)`` placeholder beyond (shortest paths there)."""
    if n > MAX_PERMUTATION_SIZE:
        return np.zeros((1, 1), dtype=np.int64)
    return np.array(list(itertools.permutations(range(n))), dtype=np.int64)


@njit(**_OPTS)
def associate_work(n, nd, lanes):
    """Scratch of :func:`associate_observer` for ``n`` robots and ``nd`` detection columns (one
    chunk's, reused), and the detections' monocular ranges ``(nd, lanes)`` (item 7)."""
    m = max(n, nd)
    return (
        np.empty((m, m)), np.empty((n, nd)), np.empty((4, n, nd)), np.empty((2, n, nd)),
        np.empty(m, dtype=np.int64), np.empty(n, dtype=np.bool_), np.empty((4, nd)),
        np.empty((nd, lanes)), np.empty((3, 4, 4)), np.empty(m, dtype=np.bool_),
        np.empty(m, dtype=np.int64), np.empty(m, dtype=np.int64), np.empty(m + 1),
        np.empty((m, m)), np.empty(m), np.empty(m), np.empty(m), np.empty(m, dtype=np.int64),
        np.empty(m, dtype=np.int64), np.empty(m, dtype=np.bool_), np.empty(m, dtype=np.bool_),
        np.empty(m, dtype=np.int64), np.empty(n * nd), np.empty(n * nd, dtype=np.int64),
        np.zeros((n, nd, lanes), dtype=np.bool_), np.zeros((4, n, lanes)),
    )  # fmt: skip


def chunk_tracks(sensor, batch: int, lanes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The associator's start-up tracks (set by ``sensor.reset``) laid out ``(C, ..., L)``, the
    last chunk padded with copies of the last trial; ``(pose, trk, cov)`` (module docstring)."""
    assoc = sensor.associator
    count = -(-batch // lanes)
    fill = count * lanes - batch

    def lay(a: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
        a = np.concatenate([a, np.repeat(a[-1:], fill, axis=0)])
        a = a.reshape(count, lanes, *a.shape[1:])
        return np.ascontiguousarray(a.transpose(0, *axes, 1))

    pose = lay(assoc.pose, (3, 2))  # (B, N, 3) -> (C, 3, N, L)
    if sensor.association == "greedy":
        state = np.concatenate([assoc.pos, assoc.vel, assoc.coast[..., None]], axis=-1)
        trk = lay(state, (4, 2, 3))  # (B, N, N, 5) -> (C, 5, N, N, L)
        return pose, trk, np.zeros((count, 1, 1, 1, 1, 1))
    trk = lay(assoc.state, (4, 2, 3))  # (B, N, N, 4) -> (C, 4, N, N, L)
    cov = lay(assoc.cov, (4, 5, 2, 3))  # (B, N, N, 4, 4) -> (C, 4, 4, N, N, L)
    return pose, trk, cov


@njit(**_OPTS)
def _odometry(i, lane, dt, v, omega_i, pose):
    """Observer ``i``'s odometry pose over ``dt`` by the exact arc of its command ``omega_i``."""
    th = pose[2, i, lane]
    a = omega_i * dt
    half = 0.5 * a
    factor = 1.0 - half * half / 6.0 if abs(a) < ARC_SMALL_TURN else math.sin(half) / half
    chord = v * dt * factor
    pose[0, i, lane] = pose[0, i, lane] + chord * math.cos(th + half)
    pose[1, i, lane] = pose[1, i, lane] + chord * math.sin(th + half)
    pose[2, i, lane] = wrap_angle(th + a)


@njit(**_OPTS)
def _columns_by_track(i, lane, pick, matched, vis, bms, wid, tqs, col, src):
    """Rows ``k < N`` of ``vis, bms, wid, tqs`` become track ``k``'s: the detection it took
    (``pick[k]``, also into ``src[k]``), seen only when matched; ``col (4, D)`` scratch."""
    n = matched.shape[0]
    for d in range(vis.shape[0]):
        col[0, d], col[1, d], col[2, d], col[3, d] = bms[d, lane], wid[d, lane], tqs[d, lane], 0.0
    for k in range(n):
        d = pick[k]
        seen = matched[k] and k != i
        vis[k, lane] = seen
        src[k, lane] = d if seen else k
        if seen:
            bms[k, lane], wid[k, lane], tqs[k, lane] = col[0, d], col[1, d], col[2, d]


@njit(**_OPTS)
def associate_observer(
    mode, i, dt, v, om, vis, bms, wid, tqs, rr, f, pinhole, pose, trk, cov, ap, perms, work, src,
):  # fmt: skip
    """Observer ``i``'s image in every lane: detections (columns ``d`` of ``vis, bms, wid, tqs``
    ``(D, L)``, ranges ``rr``) matched to its tracks by the associator ``mode``, and the columns
    rewritten by track (module docstring). ``dt``: seconds since the last image (0 at the first);
    ``om (N, L)``: the last commands. One call per observer and image, the lanes looped here (the
    scratch tuple is unpacked once, not per lane). ``src (N, L)``: the detection column each track
    took (for the record)."""
    pick, matched, col = work[4], work[5], work[6]
    cost, taken, keys, flat = work[0], work[9], work[22], work[23]
    near, pred = work[24], work[25]
    lanes = vis.shape[1]
    if dt > 0:
        for lane in range(lanes):
            _odometry(i, lane, dt, v, om[i, lane], pose)
    if mode == GREEDY:
        _greedy_predict(i, dt, vis, bms, pose, trk, ap, near, pred)
    for lane in range(lanes):
        if mode == GREEDY:
            greedy_observer(i, lane, dt, vis, bms, rr, pose, trk, ap, cost, pick, matched, taken,
                            keys, flat, near, pred)  # fmt: skip
        else:
            kalman_observer(
                i, lane, dt, vis, bms, tqs, rr, f, pinhole, pose, trk, cov, ap, perms, work
            )
        _columns_by_track(i, lane, pick, matched, vis, bms, wid, tqs, col, src)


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
def _cheapest_first(cost, n, nd, pick, taken, limit, keys, flat):
    """Greedy pairs of the rows ``k < n`` with ``pick[k] < 0`` and the columns ``d < nd`` not
    ``taken``, cheapest first (the first in row-major order among equal costs, as ``argmin`` of
    the flattened matrix, :func:`circform.sensing.camera_association._greedy`), costs below
    ``limit`` only; ``pick`` and ``taken`` updated in place. ``keys, flat``: scratch of
    ``n * nd``.

    The candidate pairs (free row, free column, cost below ``limit``: few, inside the gates) are
    sorted once by cost, equal costs in row-major order (a stable insertion in row-major
    order), then taken in that order when their row and column are still free. That is the
    rescan's choice at every step: the pair it takes is the first in that order among those
    whose row and column are free, and a pair passed over stays unavailable (rows and columns
    are only ever taken), so ``O(N D + P^2)`` for ``P`` candidates instead of ``O(N^2 D)``."""
    count = 0
    for k in range(n):
        if pick[k] >= 0:
            continue
        for d in range(nd):
            c = cost[k, d]
            if taken[d] or not c < limit:
                continue
            pos = count
            while pos > 0 and keys[pos - 1] > c:
                keys[pos] = keys[pos - 1]
                flat[pos] = flat[pos - 1]
                pos -= 1
            keys[pos] = c
            flat[pos] = k * nd + d
            count += 1
    for p in range(count):
        k, d = divmod(flat[p], nd)
        if pick[k] < 0 and not taken[d]:
            pick[k] = d
            taken[d] = True


@njit(**_OPTS)
def _ambiguous(k1, n, cost, pick, miss, margin):
    """Whether track ``k1``'s assignment (of tracks ``0 .. n-1``) a swap with another track
    changes by < ``margin``."""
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
def kalman_observer(i, lane, dt, vis, bms, tqs, rr, f, pinhole, pose, trk, cov, ap, perms, work):
    """Steps 1-4 of the Kalman associator (module docstring) for observer ``i``, whose odometry
    pose has moved: ``work[4]`` the detection each track took, ``work[5]`` whether it did."""
    n, nd = trk.shape[1], vis.shape[0]
    m = max(n, nd)
    cost, d2, sinv, res, pick, matched = work[:6]
    gate2, margin, speed = ap[0], ap[1], ap[2]
    pix, extra, sig_w, marker = ap[4], ap[5], ap[6], ap[7]
    if dt > 0:
        _predict(i, lane, dt, trk, cov, ap, work[8])
    ox, oy, oth = pose[0, i, lane], pose[1, i, lane], pose[2, i, lane]
    for k in range(m):  # the reference's padding: rows of no track cost 0
        for d in range(m):
            cost[k, d] = gate2 if k < n else 0.0
    for k in range(n):
        for d in range(nd):
            d2[k, d] = np.inf
    for d in range(nd):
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
    if m <= MAX_PERMUTATION_SIZE:
        permutation_assign(cost, m, perms, pick, work[9], work[10], work[11], work[12])
    else:
        shortest_path_assign(cost, m, m, pick, *work[13:22])
    taken = work[9]  # the pairs below the clip are kept, then the rest re-acquire by d^2 alone
    for d in range(nd):
        taken[d] = False
    for k in range(n):
        d = pick[k]
        keep = d < nd and cost[k, d] < gate2
        pick[k] = d if keep else -1
        if keep:
            taken[d] = True
    _cheapest_first(d2, n, nd, pick, taken, gate2, work[22], work[23])
    for k in range(n):
        matched[k] = pick[k] >= 0
    if margin > 0:
        for k in range(n):
            matched[k] = matched[k] and not _ambiguous(k, n, cost, pick, gate2, margin)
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


@njit(**_OPTS)
def _greedy_predict(i, dt, vis, bms, pose, trk, ap, near, pred):
    """Observer ``i``'s greedy tracks moved on their velocities over ``dt``, in every lane, and
    each track's predicted bearing, range, spread and widened gate ``pred (4, N, L)``; ``near (N,
    D, L)``: the detections within a track's bearing gate (``|wrap(beta_d - beta_k)| <= gate *
    _GATE_SLACK``, a superset of the pairs of cost ``<= 1``), by branch-free passes over lanes."""
    n, nd, lanes = trk.shape[1], vis.shape[0], vis.shape[1]
    gate = ap[0]
    for k in range(n):
        if k == i:
            continue
        for lane in range(lanes):
            x = trk[0, i, k, lane] + trk[2, i, k, lane] * dt  # the track moves on its velocity
            y = trk[1, i, k, lane] + trk[3, i, k, lane] * dt
            coast = trk[4, i, k, lane] + dt
            trk[0, i, k, lane], trk[1, i, k, lane], trk[4, i, k, lane] = x, y, coast
            rx, ry = x - pose[0, i, lane], y - pose[1, i, lane]
            pred[0, k, lane] = math.atan2(ry, rx) - pose[2, i, lane]
            rho = max(math.hypot(rx, ry), 1e-6)
            spread = GROWTH_MPS * coast / rho
            pred[1, k, lane] = rho
            pred[2, k, lane] = spread
            # atan(s) <= s: the widened gate is the gate itself unless the spread exceeds it
            pred[3, k, lane] = max(gate, math.atan(spread)) if spread > gate else gate
        for d in range(nd):
            if d == i:  # (the scratch is shared by the observers: clear the own column)
                for lane in range(lanes):
                    near[k, d, lane] = False
                continue
            for lane in range(lanes):
                w = wrap_angle(bms[d, lane] - pred[0, k, lane])
                near[k, d, lane] = vis[d, lane] & (abs(w) <= pred[3, k, lane] * _GATE_SLACK)


@njit(**_OPTS)
def greedy_observer(
    i, lane, dt, vis, bms, rr, pose, trk, ap, cost, pick, matched, taken, keys, flat, near, pred
):
    """The greedy associator (module docstring) for observer ``i`` in ``lane``, whose odometry
    pose has moved: ``pick`` the detection each track took, ``matched`` whether it did; ``cost,
    taken, keys, flat``: scratch; ``near, pred``: :func:`_greedy_predict`'s, for every lane."""
    n, nd = trk.shape[1], vis.shape[0]
    gate_log = ap[1]
    ox, oy, oth = pose[0, i, lane], pose[1, i, lane], pose[2, i, lane]
    for d in range(nd):
        taken[d] = False
    for k in range(n):
        pick[k] = -1
        matched[k] = False
        for d in range(nd):
            cost[k, d] = np.inf
        if k == i:
            continue
        beta, rho, spread, gate_b = (
            pred[0, k, lane],
            pred[1, k, lane],
            pred[2, k, lane],
            pred[3, k, lane],
        )
        for d in range(nd):
            if not near[k, d, lane]:  # (not seen, or out of the bearing gate: c > 1)
                continue
            w = wrap_angle(bms[d, lane] - beta)
            db = w / gate_b
            db2 = db * db
            if not db2 <= 1.0:  # then c >= db^2 > 1 (or NaN): no logarithm
                continue
            dl = math.log(rr[d, lane] / rho) / (gate_log + spread)
            c = db2 + dl * dl
            if c <= 1.0:
                cost[k, d] = c
    _cheapest_first(cost, n, nd, pick, taken, np.inf, keys, flat)
    for k in range(n):
        if k == i:
            continue
        d = pick[k]
        if d >= 0:  # alpha-beta correction, the line of sight trusted RADIAL_FACTOR as much
            matched[k] = True
            ang = oth + bms[d, lane]
            c, s = math.cos(ang), math.sin(ang)
            srho = rr[d, lane]
            ex = (ox + srho * c) - trk[0, i, k, lane]
            ey = (oy + srho * s) - trk[1, i, k, lane]
            along = ex * c + ey * s
            rx, ry = along * c, along * s
            tx, ty = ex - rx, ey - ry
            trk[0, i, k, lane] = trk[0, i, k, lane] + ALPHA * tx + RADIAL_FACTOR * ALPHA * rx
            trk[1, i, k, lane] = trk[1, i, k, lane] + ALPHA * ty + RADIAL_FACTOR * ALPHA * ry
            if dt > 0:
                trk[2, i, k, lane] = trk[2, i, k, lane] + (BETA / dt) * (tx + RADIAL_FACTOR * rx)
                trk[3, i, k, lane] = trk[3, i, k, lane] + (BETA / dt) * (ty + RADIAL_FACTOR * ry)
            trk[4, i, k, lane] = 0.0
        vx, vy = trk[2, i, k, lane], trk[3, i, k, lane]
        if abs(vx) + abs(vy) > 0.5 * MAX_SPEED_MPS:  # else |v| < the cap: the scale is 1
            scale = min(1.0, MAX_SPEED_MPS / max(math.hypot(vx, vy), 1e-12))
            trk[2, i, k, lane] = vx * scale
            trk[3, i, k, lane] = vy * scale
