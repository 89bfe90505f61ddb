"""The camera sensor fused with laws (17), (21) and the pursuit law, trials in SIMD lanes.

Chunks of ``L`` trials are laid out ``(N, L)`` (robot ``i`` of every trial of the chunk side by
side, as :mod:`~circform.fast.kernels_lanes` does for the ideal sensor); every pass over lanes is
branch-free, so LLVM vectorises it. What :func:`~circform.sensing.camera_view.camera_view` and
``CameraSensor.detect`` do per observer-target pair, done without libm calls (which stop
vectorisation):

- the angle off the optical axis is ``atan2(cross, dot)`` of the target's direction with the
  axis (:func:`~circform.fast.trig.atan2_fast`, about one ulp), the field of view ``|a| <= fov/2``;
- occlusion: for every third robot ``m`` the reference's test ``0 < t < rho`` and
  ``|perp| < r`` multiplied through by ``rho`` (no square root, no division), or-ed over ``m``
  without early exit;
- the pixel ``u = c + f a`` (omni) or ``c + f cross/dot`` (pinhole: ``tan a`` without a tangent),
  the pixel rounding ``(floor(u/q) + 1/2) q``, the measured angle back (pinhole: ``atan``);
- false detections (columns ``N .. N+F-1`` of the image: a capped Poisson count, a uniform
  pixel and width) and colour-coded markers (each detection's read code; robot ``j``'s slot takes
  the widest detection read as ``j``), in :func:`_false_detection`, :func:`_marker_reads` and
  :func:`_marker_slots`;
- the marker's blob width ``2 asin(d / 2 rho) du/da`` by the arcsine's series where every lane
  of the pair allows it (markers beyond four diameters), else by the general arcsine
  (:func:`half_sine`, :func:`marker_width`);
- the law's ``cos`` and ``sin`` of the measured bearing by :func:`~circform.fast.trig.sincos`,
  the detection probability's ``exp`` by :func:`~circform.fast.trig.exp_fast`, inlined.

Random draws are hashed in the lanes (:mod:`~circform.fast.camera_draws`: counter-based, the
same function the reference evaluates with NumPy) from the trial's own index (padding lanes take
the last trial's and are never recorded), so a trial's numbers do not depend on its lane. The
detection uniforms and the pixel (and width) normals of an image are drawn for every pair in one
call per stream (:func:`_image_draws`, ``(N, D, L)`` arrays), not pair by pair, and the per-pair
helpers take scalars: no array views or array arguments (each an incref and a decref) in the
per-pair loop. Every kernel asks LLVM for 512-bit vectors (the same results at any width;
:func:`~circform.fast.camera_draws.wide_vectors`), and chunks are 32 to 128 trials wide
(:func:`~circform.fast.camera_loop.chunk_lanes`).
Laws sum their detections in index order (the reference sums them right to left in the image: the
same set, so equal to round-off); the pursuit law's choice does not depend on the order (equal
keys are equal bearings).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic

from circform.dynamics import ARC_SMALL_TURN
from circform.fast.camera_associate import associate_observer, associate_work
from circform.fast.camera_draws import (
    DETECTION,
    FALSE,
    FALSE_WIDTH_SPAN_PX,
    MARKER,
    PIXEL,
    STREAMS,
    WIDTH,
    bases_lanes,
    below_lanes,
    normal_image,
    uniform_image,
    uniform_lanes,
    wide_vectors,
)
from circform.fast.camera_record import slot_record
from circform.fast.trig import (
    ASIN_SERIES_LIMIT,
    EXACT_MATH,
    asin_fast,
    asin_series,
    atan2_fast,
    atan_fast,
    exp_fast,
    sincos,
    wrap_angle,
)
from circform.sensing.base import COINCIDENT_DISTANCE

LAW17, LAW21, PURSUIT, PURSUIT_AVOID = 0, 1, 2, 3
ANONYMOUS, IDENTIFIED, MARKER_IDS = 0, 1, 2
"""Identity codes (``cam[20]``): detections as a set, the true identities, colour codes."""
CAM_FALSE = 19
"""``cam[19:]``: false detections per image at most ``F``, the identity code, ``misid_rate`` and
the ``F`` thresholds ``P(X <= k)`` of the Poisson count."""
_ENTRY = {"cache": True, "fastmath": EXACT_MATH, "error_model": "numpy"}
"""``njit`` options of the entry point (:func:`camera_chunks`)."""
_OPTS = {**_ENTRY, "forceinline": True}
"""``njit`` options of every kernel that another kernel calls: inlined by LLVM into its caller,
so that no call crosses compiled libraries and a run's bits do not depend on what Numba's cache
held (as :data:`circform.fast.trig.INLINED` for the ideal kernels; ``tests/test_cache_bits.py``).
"""
_TWO_PI = 2.0 * math.pi
_COINCIDENT2 = COINCIDENT_DISTANCE * COINCIDENT_DISTANCE


@njit(inline="always", **_OPTS)
def marker_range(width, tq, f, pinhole, marker):
    """Monocular range from a measured blob width at ``tq`` (pinhole ``tan a``, omni ``a``), as
    ``CameraModel.range_from_width`` (``du/da = f (1 + tan^2 a)`` pinhole, ``f`` omni)."""
    ppm = f * (1.0 + tq * tq) if pinhole else f
    hh = min(max(0.5 * max(width, 1e-3) / ppm, 1e-9), 0.5 * math.pi)
    sh, _ = sincos(hh)
    return 0.5 * marker / sh


@njit(**_OPTS)
def _evaluate(
    px, py, th, lane_b, e, cam, flags, law_kind, lawp, keys, scratch, om, nvis, adj, assoc, dt_a,
    v,
):  # fmt: skip
    """One image per robot and the law: ``om (N, L)`` and ``nvis (N, L)`` from ``(N, L)`` state.

    ``adj (N, N)``: how many of robot ``i``'s neighbour slots hold robot ``j`` (the graph; the
    law sums identified detections over the slots, anonymous ones over all detections).
    ``assoc``: ``(mode, pose, trk, cov, ap, perms, work)`` of association mode (0: off; the
    associators of :mod:`~circform.fast.camera_associate`; ``dt_a`` seconds since the last
    image)."""
    wide_vectors()
    n, lanes = px.shape
    fov_tol, yaw, fwd, left, radius, marker = cam[0], cam[1], cam[2], cam[3], cam[4], cam[5]
    f, c, width_px, q = cam[6], cam[7], cam[8], cam[9]
    half_px, slope, full, pinhole, omax = cam[10], cam[11], cam[12] > 0, cam[13] > 0, cam[14]
    sig_c, sig_w, sig_b, q_inv = cam[15], cam[16], cam[17], cam[18]
    inv_slope, inv_f = 1.0 / slope, 1.0 / f  # divisions once: the results differ by round-off
    cyaw, syaw = math.cos(yaw), math.sin(yaw)
    radius2 = radius * radius
    occlusion, detect, centroid, widthn, noise, limit, share = (
        flags[0], flags[1], flags[2], flags[3], flags[4], flags[5], flags[6],
    )  # fmt: skip
    ranges = (law_kind == LAW21) | (law_kind == PURSUIT_AVOID)
    pursuit = (law_kind == PURSUIT) | (law_kind == PURSUIT_AVOID)
    omega0, kappa, kappa_s, d0 = lawp[0], lawp[1], lawp[2], lawp[3]
    target, cut, search, sgn = lawp[4], lawp[5], lawp[6], lawp[7]
    inv_safety, kappa_c, split, arc = lawp[8], lawp[9], lawp[10], lawp[11] > 0
    associate, pose, trk, cov, ap, perms, work = assoc
    det_rho, saw, src = work[7], scratch[23], scratch[29]
    cx, cy, ax, ay, dxs, dys, rho2, ang, tan_a, other, vis, rows, wid, tqs, bms, ends = scratch[:16]
    bases, draws = scratch[17], scratch[18]
    ent, ent_v, read, m_lanes = scratch[19], scratch[20], scratch[21], scratch[22]
    n_false, ident, misid = int(cam[CAM_FALSE]), int(cam[CAM_FALSE + 1]), cam[CAM_FALSE + 2]
    thresholds = cam[CAM_FALSE + 3 : CAM_FALSE + 3 + n_false]
    n_det = n + n_false
    markers = ident == MARKER_IDS
    entries = n_det if ident == ANONYMOUS else n  # what the law sums over
    u_det, z_spare = draws[0], draws[4]
    sum_c, sum_s, best_key, best_b, cnt, uu = (
        rows[0],
        rows[1],
        rows[2],
        rows[3],
        rows[4],
        rows[5],
    )
    if detect:
        bases_lanes(keys[DETECTION], e, lane_b, bases[DETECTION])
    if centroid or noise:
        bases_lanes(keys[PIXEL], e, lane_b, bases[PIXEL])
    if widthn:
        bases_lanes(keys[WIDTH], e, lane_b, bases[WIDTH])
    if n_false > 0:
        bases_lanes(keys[FALSE], e, lane_b, bases[FALSE])
    if markers:
        bases_lanes(keys[MARKER], e, lane_b, bases[MARKER])
    u_img, zp_img, zb_img, zw_img, zs_img = scratch[24:29]
    w_pair, d_pair = scratch[30], scratch[31]
    # an omni lens at the body's centre: the marker's width (and its detection factor) depends
    # on the pair's range alone, and rho_ij == rho_ji to the bit (the camera is the body's
    # position exactly, and -dx, -dy square as dx, dy): observer i computes it for targets
    # j > i and stores it at w_pair[j, i], observer j reads it there (same bits, half the work)
    symmetric = share and (not pinhole) and fwd == 0.0 and left == 0.0
    _image_draws(bases, detect, centroid or noise, widthn, u_img, zp_img, zb_img, zw_img, zs_img)
    for i in range(n):
        for lane in range(lanes):
            s, co = sincos(th[i, lane])
            cx[i, lane] = px[i, lane] + fwd * co - left * s
            cy[i, lane] = py[i, lane] + fwd * s + left * co
            ax[i, lane] = co * cyaw - s * syaw
            ay[i, lane] = s * cyaw + co * syaw
    for i in range(n):
        for j in range(n):
            if j == i:
                continue
            for lane in range(lanes):
                dx = px[j, lane] - cx[i, lane]
                dy = py[j, lane] - cy[i, lane]
                dxs[j, lane] = dx
                dys[j, lane] = dy
                r2 = dx * dx + dy * dy
                ok = r2 >= _COINCIDENT2
                other[j, lane] = ok
                rho2[j, lane] = r2
                dot = dx * ax[i, lane] + dy * ay[i, lane]
                crs = dy * ax[i, lane] - dx * ay[i, lane]
                a = atan2_fast(crs, dot)
                ang[j, lane] = a
                tan_a[j, lane] = crs
                ends[j, lane] = dot
                vis[j, lane] = ok & (full | (abs(a) <= fov_tol))
            if pinhole:  # tan a = cross / dot
                for lane in range(lanes):
                    tan_a[j, lane] = tan_a[j, lane] / ends[j, lane]
        if occlusion and n > 2:
            for j in range(n):
                if j == i:
                    continue
                for m in range(n):
                    if m == i or m == j:
                        continue
                    for lane in range(lanes):
                        # 0 < t < rho and |perp| < radius, multiplied through by rho > 0
                        r2 = rho2[j, lane]
                        t = dxs[j, lane] * dxs[m, lane] + dys[j, lane] * dys[m, lane]
                        p = dxs[j, lane] * dys[m, lane] - dys[j, lane] * dxs[m, lane]
                        blocks = (t > 0.0) & (t < r2) & (p * p < radius2 * r2) & other[m, lane]
                        vis[j, lane] = vis[j, lane] & (not blocks)
        for j in range(n_det):
            if j == i:
                continue
            if j >= n:  # a false detection: its pixel, width and bearing noise
                _false_detection(
                    bases[FALSE], i, j - n, thresholds, width_px, half_px, u_det, z_spare, uu,
                    vis[j], wid[j],
                )  # fmt: skip
            widths = j < n and (detect or ranges or markers or associate)
            if widths and symmetric and j < i:  # the pair's width as observer j computed it
                for lane in range(lanes):
                    wid[j, lane] = w_pair[i, j, lane]
                if detect:
                    for lane in range(lanes):
                        ok = u_img[i, j, lane] * d_pair[i, j, lane] < 1.0
                        vis[j, lane] = vis[j, lane] & ok
            elif widths:
                far = True  # the arcsine's series in every lane (markers beyond 4 diameters)
                for lane in range(lanes):
                    x = half_sine(rho2[j, lane], marker)
                    uu[lane] = x
                    far &= x <= ASIN_SERIES_LIMIT
                if far:
                    for lane in range(lanes):
                        w = marker_width(uu[lane], tan_a[j, lane], f, pinhole, False)
                        wid[j, lane] = w
                        w_pair[j, i, lane] = w  # for observer j (used where symmetric)
                else:  # a marker nearer than 4 diameters in some lane
                    for lane in range(lanes):
                        x = uu[lane]
                        general = x > ASIN_SERIES_LIMIT
                        w = marker_width(x, tan_a[j, lane], f, pinhole, general)
                        wid[j, lane] = w
                        w_pair[j, i, lane] = w
                if detect:
                    for lane in range(lanes):
                        fac = detection_factor(wid[j, lane], half_px, inv_slope)
                        d_pair[j, i, lane] = fac
                        vis[j, lane] = vis[j, lane] & (u_img[i, j, lane] * fac < 1.0)
            if j < n:  # the marker's pixel with centroid noise, its width with width noise
                for lane in range(lanes):  # (the image's normals: zeros for a noise that is off)
                    u = c + f * tan_a[j, lane] if pinhole else c + ang[j, lane] * f
                    uu[lane] = u + sig_c * zp_img[i, j, lane]
                if widthn:
                    for lane in range(lanes):
                        wid[j, lane] = wid[j, lane] + sig_w * zw_img[i, j, lane]
            if q_inv > 0:  # a power-of-two quantum: u / q is u * (1/q), exactly
                for lane in range(lanes):
                    uu[lane] = (math.floor(uu[lane] * q_inv) + 0.5) * q
            elif q > 0:
                for lane in range(lanes):
                    uu[lane] = (math.floor(uu[lane] / q) + 0.5) * q
            if full:  # the image wraps: np.mod(u, W)
                for lane in range(lanes):
                    u = uu[lane]
                    uu[lane] = u - math.floor(u / width_px) * width_px
            else:
                for lane in range(lanes):
                    u = uu[lane]
                    vis[j, lane] = vis[j, lane] & (u >= 0.0) & (u <= width_px)
            # the measured angle (pinhole tan a, omni a) and bearing wrap(a + yaw + sig_b z),
            # z the image's bearing normal (zero without noise); the angle needs no wrap of its
            # own: |a| < pi/2 pinhole, -fov/2 <= a <= fov/2 omni ([-pi, pi) on a full circle)
            if pinhole:
                for lane in range(lanes):
                    t = (uu[lane] - c) * inv_f
                    tqs[j, lane] = t
                    bms[j, lane] = wrap_angle((atan_fast(t) + yaw) + sig_b * zb_img[i, j, lane])
            else:
                for lane in range(lanes):
                    t = (uu[lane] - c) * inv_f
                    tqs[j, lane] = t
                    bms[j, lane] = wrap_angle((t + yaw) + sig_b * zb_img[i, j, lane])
        if markers:
            _marker_reads(bases[MARKER], i, n, n_det, misid, u_det, m_lanes, read)
            _marker_slots(i, n, n_det, read, vis, bms, tqs, wid, ent, ent_v, z_spare, src)
        if associate:  # detections -> tracks: column k is robot k's, as identified ones
            for j in range(n_det):  # markers and false detections
                if j == i:
                    continue
                for lane in range(lanes):
                    det_rho[j, lane] = marker_range(wid[j, lane], tqs[j, lane], f, pinhole, marker)
            associate_observer(
                associate, i, dt_a, v, om, vis, bms, wid, tqs, det_rho, f, pinhole, pose, trk,
                cov, ap, perms, work, src,
            )  # fmt: skip
        slot_record(i, vis, src, markers or associate, saw)  # what i saw of j, for the record
        for lane in range(lanes):
            sum_c[lane] = 0.0
            sum_s[lane] = 0.0
            best_key[lane] = np.inf
            best_b[lane] = 0.0
            cnt[lane] = 0.0
        for j in range(entries):
            w_ij = adj[i, j] if j < n else 1.0  # slots of robot i holding robot j (0: none)
            if j == i or w_ij == 0.0:
                continue
            for lane in range(lanes):
                cnt[lane] += w_ij if vis[j, lane] else 0.0
            if pursuit:
                for lane in range(lanes):
                    bm = bms[j, lane]
                    key = sgn * bm - cut
                    key = key - math.floor(key / _TWO_PI) * _TWO_PI
                    old = best_key[lane]
                    better = vis[j, lane] & (key < old)
                    best_key[lane] = key if better else old
                    best_b[lane] = bm if better else best_b[lane]
            else:
                for lane in range(lanes):
                    _, cb = sincos(bms[j, lane])
                    sum_c[lane] += w_ij * cb if vis[j, lane] else 0.0
            if ranges:
                for lane in range(lanes):
                    sb, cb = sincos(bms[j, lane])
                    rr = marker_range(wid[j, lane], tqs[j, lane], f, pinhole, marker)
                    if law_kind == PURSUIT_AVOID:  # one-sided repulsion inside d_s
                        phi = max(0.0, 1.0 / rr - inv_safety)
                        away = -sgn if sgn * bms[j, lane] >= split else sgn
                        term = phi * (0.5 * (1.0 + cb)) * away
                    else:
                        term = (1.0 / rr - d0 / (rr * rr)) * sb
                    sum_s[lane] += w_ij * term if vis[j, lane] else 0.0
        if pursuit:
            _pursuit_error(best_b, target, cut, sgn, arc, uu)
            for lane in range(lanes):
                steer = omega0 + kappa * uu[lane]
                steer = steer if cnt[lane] > 0.0 else search
                om[i, lane] = steer + kappa_c * sum_s[lane] if ranges else steer
        else:
            for lane in range(lanes):
                w = omega0 + (-sgn * kappa * sum_c[lane])
                om[i, lane] = w + kappa_s * sum_s[lane] if ranges else w
        for lane in range(lanes):
            w = om[i, lane]
            om[i, lane] = min(max(w, -omax), omax) if limit else w
            nvis[i, lane] = cnt[lane]


@njit(**_OPTS)
def _pursuit_error(best_b, target, cut, sgn, arc, err):
    """``err (L)``: the pursued bearing's error from ``target`` (``BearingPursuitLaw.
    bearing_error``): wrapped to ``(-pi, pi]``, or (``arc``) on the arc counter-clockwise from
    the cut, ``s (((s beta - cut) mod 2 pi) + cut) - target``. Python's float ``%`` is NumPy's
    ``np.mod`` (``fmod``, then ``+ 2 pi`` if negative), so the arc is the reference's to the bit."""
    wide_vectors()
    lanes = err.shape[0]
    if arc:
        for lane in range(lanes):
            err[lane] = sgn * (((sgn * best_b[lane] - cut) % _TWO_PI) + cut) - target
    else:
        for lane in range(lanes):
            err[lane] = wrap_angle(best_b[lane] - target)


@njit(inline="always", **_OPTS)
def _image_draws(bases, detect, pixel, width, u_img, zp_img, zb_img, zw_img, zs_img):
    """The image's draws, every pair at once (``(N, D, L)``; :mod:`~circform.fast.camera_draws`):
    the detection uniform (stream ``detection``), the centroid and bearing noise (``pixel``), the
    width noise (``width``). Arrays of a stream not drawn keep their zeros."""
    if detect:
        uniform_image(bases[DETECTION], 0, u_img)
    if pixel:
        normal_image(bases[PIXEL], zp_img, zb_img)
    if width:
        normal_image(bases[WIDTH], zw_img, zs_img)


@njit(inline="always", **_OPTS)
def half_sine(rho2, marker):
    """``min(1, d / 2 rho)``: the sine of half the angle a marker of diameter ``d`` subtends."""
    return min(1.0, 0.5 * marker / math.sqrt(rho2))


@njit(inline="always", **_OPTS)
def marker_width(x, tan_a, f, pinhole, general):
    """A marker's blob width in pixels, ``2 asin(x) du/da`` (``x``: :func:`half_sine`; pinhole
    ``du/da = f (1 + tan^2 a)``, omni ``f``), as ``CameraModel.marker_width_px``: the arcsine by
    its series (no division) for ``x <= 1/8``, by :func:`asin_fast` where ``general``: a lane
    loop passes False where every lane allows the series (a vectorised loop computes both
    arcsines where ``general`` varies by lane), else ``x > 1/8``."""
    ppr = f * (1.0 + tan_a * tan_a) if pinhole else f
    return 2.0 * (asin_fast(x) if general else asin_series(x)) * ppr


@njit(inline="always", **_OPTS)
def detection_factor(width, half_px, inv_slope):
    """``1 + exp(-z)``: a marker of ``width`` px is detected against the image's uniform ``u``
    where ``u (1 + exp(-z)) < 1``, i.e. with ``P(w) = 1 / (1 + exp(-z))``,
    ``z = (w - w_half) / slope`` clipped to ``+-700`` (``u < 1 / (1 + e)`` without the
    reciprocal's division: both sides positive)."""
    zz = min(max((width - half_px) * inv_slope, -700.0), 700.0)
    return 1.0 + exp_fast(-zz)


@njit(**_OPTS)
def _false_detection(
    base, observer, f, thresholds, width_px, half_px, count_u, draw, uu, vis_row, wid_row
):  # fmt: skip
    """False detection ``f`` of ``observer``'s image (stream ``false``, as
    ``CameraSensor.detect``): present when ``f`` is below the capped Poisson count, at pixel
    ``W u`` with blob width ``half + 10 u``."""
    wide_vectors()
    lanes = uu.shape[0]
    uniform_lanes(base, observer, 0, 0, count_u)
    for lane in range(lanes):
        count = 0.0
        for k in range(thresholds.shape[0]):
            count += 1.0 if count_u[lane] >= thresholds[k] else 0.0
        vis_row[lane] = f < count
    uniform_lanes(base, observer, f, 1, draw)
    for lane in range(lanes):
        uu[lane] = width_px * draw[lane]
    uniform_lanes(base, observer, f, 2, draw)
    for lane in range(lanes):
        wid_row[lane] = half_px + FALSE_WIDTH_SPAN_PX * draw[lane]


@njit(**_OPTS)
def _marker_reads(base, observer, n, n_det, misid, u, m_lanes, read):
    """``read (D, L)``: the colour code each detection of ``observer`` is read as (stream
    ``marker``, as ``CameraSensor._read_markers``): right, or with probability ``misid`` another
    robot's other than the observer and the truth; a false detection as any other robot's."""
    wide_vectors()
    lanes = u.shape[0]
    draw = read[observer]  # the observer's own row is never read: scratch
    for d in range(n_det):
        if d == observer:
            continue
        false = d >= n
        m = n - 1 if false else max(n - 2, 1)
        for lane in range(lanes):
            m_lanes[lane] = m
        below_lanes(base, observer, d, 1, m_lanes, draw)
        if false:
            for lane in range(lanes):
                read[d, lane] = draw[lane] + (1 if draw[lane] >= observer else 0)
            continue
        uniform_lanes(base, observer, d, 0, u)
        lo, hi = min(observer, d), max(observer, d)
        for lane in range(lanes):
            alt = draw[lane] + (1 if draw[lane] >= lo else 0)
            alt = alt + (1 if alt >= hi else 0)
            alt = alt if n > 2 else d
            read[d, lane] = alt if u[lane] < misid else d


@njit(**_OPTS)
def _marker_slots(observer, n, n_det, read, vis, bms, tqs, wid, ent, ent_v, best, src):
    """Rows ``j < N`` of ``vis, bms, tqs, wid`` become robot ``j``'s slot: the widest valid
    detection read as ``j`` (the first of equal widths), as ``camera._by_identity``; ``src[j]``
    the detection column it came from (for the record, :mod:`~circform.fast.camera_record`)."""
    wide_vectors()
    lanes = best.shape[0]
    e_b, e_t, e_w = ent[0], ent[1], ent[2]
    for j in range(n):
        if j == observer:
            continue
        for lane in range(lanes):
            best[lane] = -1.0
            e_b[j, lane] = 0.0
            e_t[j, lane] = 0.0
            e_w[j, lane] = 0.0
            src[j, lane] = j
        for d in range(n_det):
            if d == observer:
                continue
            for lane in range(lanes):
                match = vis[d, lane] & (read[d, lane] == j)
                score = max(wid[d, lane], 1e-3) if match else -1.0
                better = score > best[lane]
                best[lane] = score if better else best[lane]
                e_b[j, lane] = bms[d, lane] if better else e_b[j, lane]
                e_t[j, lane] = tqs[d, lane] if better else e_t[j, lane]
                e_w[j, lane] = wid[d, lane] if better else e_w[j, lane]
                src[j, lane] = d if better else src[j, lane]
        for lane in range(lanes):
            ent_v[j, lane] = best[lane] > -1.0
    for j in range(n):
        if j == observer:
            continue
        for lane in range(lanes):
            vis[j, lane] = ent_v[j, lane]
            bms[j, lane] = e_b[j, lane]
            tqs[j, lane] = e_t[j, lane]
            wid[j, lane] = e_w[j, lane]


@njit(**_OPTS)
def chunk_steps(
    st, hold, nvis, b0, batch, k0, k1, control_every, cam, flags, law_kind, lawp, adj, v, dt,
    keys, rec_slot, rec_x, rec_om, rec_vis, rec_saw, associate, pose, trk, cov, ap, perms,
):  # fmt: skip
    """Steps ``k0 .. k1 - 1`` of one chunk ``st (3, N, L)`` (trials ``b0 ..``), in place."""
    wide_vectors()
    px, py, th = st[0], st[1], st[2]
    n, lanes = px.shape
    lane_b = np.empty(lanes, dtype=np.int64)
    for lane in range(lanes):
        lane_b[lane] = min(b0 + lane, batch - 1)
    d = n + int(cam[CAM_FALSE])  # detections per image: markers and false detections
    scratch = (
        np.empty((n, lanes)), np.empty((n, lanes)), np.empty((n, lanes)), np.empty((n, lanes)),
        np.empty((n, lanes)), np.empty((n, lanes)), np.empty((n, lanes)), np.empty((n, lanes)),
        np.empty((n, lanes)), np.empty((n, lanes), dtype=np.bool_),
        np.empty((d, lanes), dtype=np.bool_), np.empty((7, lanes)), np.empty((d, lanes)),
        np.empty((d, lanes)), np.empty((d, lanes)), np.empty((n, lanes)),
        np.empty(lanes, dtype=np.int64), np.empty((len(STREAMS), lanes), dtype=np.uint64),
        np.empty((5, lanes)), np.empty((3, n, lanes)), np.empty((n, lanes), dtype=np.bool_),
        np.empty((d, lanes), dtype=np.int64), np.empty(lanes, dtype=np.int64),
        np.zeros((n, n, lanes), dtype=np.uint8),
        np.zeros((n, d, lanes)), np.zeros((n, d, lanes)), np.zeros((n, d, lanes)),
        np.zeros((n, d, lanes)), np.zeros((n, d, lanes)), np.zeros((n, lanes), dtype=np.int64),
        np.zeros((n, n, lanes)), np.zeros((n, n, lanes)),
    )  # fmt: skip
    assoc = (associate, pose, trk, cov, ap, perms, associate_work(n, d, lanes))
    real = min(lanes, batch - b0)
    last = rec_slot.shape[0] - 1
    for k in range(k0, k1):
        if k % control_every == 0:
            dt_a = k * dt - (k - control_every) * dt if k > 0 else 0.0  # as t - t_last
            _evaluate(
                px, py, th, lane_b, k // control_every, cam, flags, law_kind, lawp, keys,
                scratch, hold, nvis, adj, assoc, dt_a, v,
            )  # fmt: skip
        slot = rec_slot[k]
        if slot >= 0:
            for i in range(n):
                for lane in range(real):
                    b = b0 + lane
                    rec_x[b, slot, i, 0] = px[i, lane]
                    rec_x[b, slot, i, 1] = py[i, lane]
                    rec_x[b, slot, i, 2] = th[i, lane]
                    rec_om[b, slot, i] = hold[i, lane]
                    rec_vis[b, slot, i] = int(nvis[i, lane])
                    for j in range(n):
                        rec_saw[b, slot, i, j] = scratch[23][i, j, lane]
        if k == last:
            break
        for i in range(n):  # the exact arc of circform.dynamics.arc_step
            for lane in range(lanes):
                a = hold[i, lane] * dt
                half = 0.5 * a
                sh, _ = sincos(half)
                sm, cm = sincos(th[i, lane] + half)
                factor = 1.0 - half * half / 6.0 if abs(a) < ARC_SMALL_TURN else sh / half
                chord = v * dt * factor
                px[i, lane] = px[i, lane] + chord * cm
                py[i, lane] = py[i, lane] + chord * sm
                th[i, lane] = wrap_angle(th[i, lane] + a)


@intrinsic
def taken_next(typingctx, counter):
    """``counter[0]`` before adding 1 to it, atomically (LLVM ``atomicrmw add``, sequentially
    consistent): the next chunk for the calling thread, each index handed out once."""
    if not (isinstance(counter, types.Array) and counter.dtype == types.int64):
        return None

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        zero = context.get_constant(types.intp, 0)
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [zero])
        one = context.get_constant(types.int64, 1)
        return builder.atomic_rmw("add", ptr, one, "seq_cst")

    return types.int64(counter), codegen


@njit(parallel=True, **_ENTRY)
def camera_chunks(
    states, hold, nvis, batch, k0, k1, control_every, cam, flags, law_kind, lawp, adj, v, dt,
    keys, rec_slot, rec_x, rec_om, rec_vis, rec_saw, associate, pose, trk, cov, ap, perms,
):  # fmt: skip
    """Advance every chunk ``states (C, 3, N, L)`` from step ``k0`` to ``k1`` (exclusive),
    chunks in parallel, recording where ``rec_slot[k] >= 0`` into ``(B, T, N, ...)`` records.

    ``cam``: ``[fov/2 + tol, yaw, fwd, left, body_radius, marker_d, f, c, W, quantum,
    detect_half, detect_slope, full_circle, pinhole, omax, sigma_centroid, sigma_width,
    sigma_bearing, 1/quantum if a power of two else 0, F, identity code, misid_rate,
    P(X <= 0 .. F-1)]`` (:data:`CAM_FALSE`);
    ``flags``: ``[occlusion, detect, centroid, width, noise, limit, share]`` (``share``:
    :data:`~circform.fast.camera_loop.SHARE_PAIR_WIDTHS`);
    ``lawp``: ``[omega0, kappa, kappa_s, d0, target, cut, search, sgn, 1/d_s, kappa_c, split,
    arc]``
    (:data:`circform.fast.camera_laws.LAW_SLOTS`); ``adj (N, N)`` neighbour-slot counts;
    ``rec_saw (B, T, N, N)`` uint8: robot ``i`` saw robot ``j`` (identities applied), and
    whether that was another robot's detection (:mod:`~circform.fast.camera_record`); ``keys``: the
    sensor's stream keys (:mod:`~circform.fast.camera_draws`), hashed at evaluation
    ``k // control_every``, the trial's index and the pair's.

    Chunks are handed out one at a time to whichever thread is free (:func:`taken_next`), not
    split in fixed halves: on a shared machine a thread that loses its core does fewer chunks
    instead of holding the others at the end. A chunk's result does not depend on its thread.
    """
    lanes, chunks = states.shape[3], states.shape[0]
    taken = np.zeros(1, dtype=np.int64)  # chunks handed out so far (taken_next's counter)
    for _ in prange(chunks):  # a thread's first iteration takes chunks while any are left,
        wide_vectors()  # its later ones find none (the parallel body inlines chunk_steps)
        ch = taken_next(taken)
        while ch < chunks:
            chunk_steps(
                states[ch], hold[ch], nvis[ch], ch * lanes, batch, k0, k1, control_every, cam,
                flags, law_kind, lawp, adj, v, dt, keys, rec_slot, rec_x, rec_om, rec_vis,
                rec_saw, associate, pose[ch], trk[ch], cov[ch], ap, perms,
            )  # fmt: skip
            ch = taken_next(taken)
