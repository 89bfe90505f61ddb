"""Compiled twin of the camera sensor fused with laws (17), (21) and the bearing pursuit law.

:func:`run_camera` runs ``simulate`` problems whose sensor is a
:class:`~circform.sensing.camera.CameraSensor` (identity ``anonymous`` or ``identified``, on the
complete graph; no false detections), whose law is :class:`~circform.laws.BearingOnlyLaw`,
:class:`~circform.laws.BearingAvoidanceLaw` or
:class:`~circform.laws.bearing_pursuit.BearingPursuitLaw`, with the ``|omega| <= omega_max``
limit, the kinematic plant and the sampled integrator. Anything else returns None (the reference
path runs it).

Random numbers: the camera's draws (detection, centroid, width and bearing noise) are made by
NumPy from the sensor's own child streams, in blocks of evaluations, exactly the numbers the
reference draws one evaluation at a time (a block of ``m`` draws of shape ``s`` from a Generator
equals ``m`` successive draws of ``s``; tested), and handed to the kernel. So the compiled run
equals the reference run to round-off, noise included.

Per evaluation the kernel does, for every observer and target, what
:func:`~circform.sensing.camera_view.camera_view` and ``CameraSensor.detect`` do (in the same
order of operations), then the law on the detected bearings; trials run in parallel.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit, prange

from circform.dynamics import ARC_SMALL_TURN, OmegaLimit
from circform.fast.cache import ensure_fresh_cache
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw
from circform.laws.bearing_pursuit import BearingPursuitLaw
from circform.sensing.base import COINCIDENT_DISTANCE
from circform.sensing.camera import CameraSensor
from circform.sensing.visibility import BOUNDARY_TOL
from circform.trajectory import Trajectory

LAW17, LAW21, PURSUIT = 0, 1, 2
BLOCK_EVALUATIONS = 16
"""Evaluations per block of pre-drawn noise (memory: 4 streams x 16 x B N^2 doubles)."""

_TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def _wrap(a):
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.pi if w == -np.pi else w


@njit(cache=True, inline="always")
def _wrap_near(a):
    """Wrap an angle within one turn of (-pi, pi] (cheaper than :func:`_wrap`; equal to it up
    to round-off)."""
    if a > np.pi:
        return a - 2.0 * np.pi
    if a <= -np.pi:
        return a + 2.0 * np.pi
    return a


@njit(cache=True, parallel=True)
def camera_block(
    x, hold, k0, k1, control_every, e0, cam, flags, law_kind, lawp, v, dt,
    det_u, cen_z, wid_z, noi_z, rec_slot, rec_x, rec_om, rec_vis,
):  # fmt: skip
    """Advance every trial from step ``k0`` to ``k1`` (exclusive), recording where asked.

    ``cam``: ``[fov, yaw, fwd, left, body_radius, marker_d, f, c, W, quantum, detect_half,
    detect_slope, full_circle, pinhole, omax, fov_tol]``; ``flags``: ``[occlusion, detect,
    centroid, width, noise, limit, anonymous]``; ``lawp``: ``[omega0, kappa, kappa_s, d0,
    target, cut, search, sgn]``.
    Noise arrays are ``(E, B, N, N)``, evaluation ``e`` at index ``e - e0``.
    """
    batch, n = x.shape[0], x.shape[1]
    fov, yaw, fwd, left, radius, marker = cam[0], cam[1], cam[2], cam[3], cam[4], cam[5]
    f, c, width_px, q = cam[6], cam[7], cam[8], cam[9]
    half_px, slope, full, pinhole, omax = cam[10], cam[11], cam[12] > 0, cam[13] > 0, cam[14]
    tol = cam[15]
    cyaw = math.cos(yaw)
    syaw = math.sin(yaw)
    cos_lim = math.cos(min(math.pi, 0.5 * fov + tol))
    cos_lim2 = cos_lim * cos_lim
    coincident2 = COINCIDENT_DISTANCE * COINCIDENT_DISTANCE
    ranges = law_kind == LAW21
    occlusion, detect, centroid, widthn, noise, limit, anonymous = (
        flags[0], flags[1], flags[2], flags[3], flags[4], flags[5], flags[6],
    )  # fmt: skip
    omega0, kappa, kappa_s, d0 = lawp[0], lawp[1], lawp[2], lawp[3]
    target, cut, search, sgn = lawp[4], lawp[5], lawp[6], lawp[7]
    for b in prange(batch):
        cx = np.empty(n)
        cy = np.empty(n)
        dxs = np.empty(n)
        dys = np.empty(n)
        rhos = np.empty(n)
        r2s = np.empty(n)
        cts = np.empty(n)
        sts = np.empty(n)
        dots = np.empty(n)
        crs = np.empty(n)
        axc = np.empty(n)
        axs = np.empty(n)
        vis = np.empty(n, dtype=np.bool_)
        om_new = np.empty(n)
        nvis = np.zeros(n, dtype=np.int32)
        det_a = np.empty(n)
        det_b = np.empty(n)
        det_w = np.empty(n)
        for i in range(n):  # the headings' cosines, then carried by angle addition
            cts[i] = math.cos(x[b, i, 2])
            sts[i] = math.sin(x[b, i, 2])
        for k in range(k0, k1):
            if k % control_every == 0:
                e = k // control_every - e0
                for i in range(n):
                    ct = cts[i]
                    st = sts[i]
                    cx[i] = x[b, i, 0] + fwd * ct - left * st
                    cy[i] = x[b, i, 1] + fwd * st + left * ct
                    axc[i] = ct * cyaw - st * syaw
                    axs[i] = st * cyaw + ct * syaw
                for i in range(n):
                    ca = axc[i]
                    sa = axs[i]
                    for j in range(n):
                        dx = x[b, j, 0] - cx[i]
                        dy = x[b, j, 1] - cy[i]
                        dxs[j] = dx
                        dys[j] = dy
                        r2 = dx * dx + dy * dy
                        other = j != i and r2 >= coincident2
                        r2s[j] = r2 if other else np.inf
                        dot = dx * ca + dy * sa
                        dots[j] = dot
                        crs[j] = dy * ca - dx * sa
                        # dot >= cos_lim * r without the square root
                        if not other:
                            inside = False
                        elif full:
                            inside = True
                        elif cos_lim >= 0:
                            inside = dot >= 0 and dot * dot >= cos_lim2 * r2
                        else:
                            inside = dot >= 0 or dot * dot <= cos_lim2 * r2
                        vis[j] = inside
                        rhos[j] = math.sqrt(r2) if inside else np.inf
                    if occlusion and n > 2:
                        for j in range(n):
                            if not vis[j]:
                                continue
                            r = rhos[j]
                            inv = 1.0 / r
                            for m in range(n):
                                if m == j or m == i or r2s[m] == np.inf:
                                    continue
                                t = (dxs[j] * dxs[m] + dys[j] * dys[m]) * inv
                                p = (dxs[j] * dys[m] - dys[j] * dxs[m]) * inv
                                if t > 0 and t < r and abs(p) < radius:
                                    vis[j] = False
                                    break
                    count = 0
                    for j in range(n):
                        if not vis[j]:
                            continue
                        r = rhos[j]
                        if pinhole:
                            tan_a = crs[j] / dots[j]
                            ppr = f * (r * r) / (dots[j] * dots[j])
                            u = c + f * tan_a
                        else:
                            ppr = f
                            u = c + math.atan2(crs[j], dots[j]) * f
                        wpx = 0.0
                        if detect or ranges:
                            wpx = 2.0 * math.asin(min(1.0, 0.5 * marker / r)) * ppr
                        if detect:
                            z = (wpx - half_px) / slope
                            z = min(max(z, -700.0), 700.0)
                            if not det_u[e, b, i, j] < 1.0 / (1.0 + math.exp(-z)):
                                continue
                        if centroid:
                            u = u + cen_z[e, b, i, j]
                        if widthn:
                            wpx = wpx + wid_z[e, b, i, j]
                        if q > 0:
                            u = (math.floor(u / q) + 0.5) * q
                        if full:
                            u = np.mod(u, width_px)
                        elif not (u >= 0 and u <= width_px):
                            continue
                        am = _wrap_near(math.atan((u - c) / f) if pinhole else (u - c) / f)
                        bm = am + yaw
                        if noise:
                            bm = bm + noi_z[e, b, i, j]
                        # insert in slot order: by measured angle (anonymous), else by index
                        pos = count
                        if anonymous:
                            while pos > 0 and det_a[pos - 1] > am:
                                det_a[pos] = det_a[pos - 1]
                                det_b[pos] = det_b[pos - 1]
                                det_w[pos] = det_w[pos - 1]
                                pos -= 1
                        det_a[pos] = am
                        det_b[pos] = _wrap_near(bm)
                        det_w[pos] = wpx
                        count += 1
                    sum_c = 0.0
                    sum_s = 0.0
                    best_key = np.inf
                    best_b = 0.0
                    for m in range(count):
                        bm = det_b[m]
                        if law_kind == PURSUIT:
                            key = np.mod(sgn * bm - cut, _TWO_PI)
                            if key < best_key:
                                best_key = key
                                best_b = bm
                        else:
                            sum_c += math.cos(bm)
                            if law_kind == LAW21:
                                am = det_a[m]
                                wm = max(det_w[m], 1e-3)
                                ppm = f / math.cos(am) ** 2 if pinhole else f
                                hh = min(max(0.5 * wm / ppm, 1e-9), 0.5 * math.pi)
                                rho = 0.5 * marker / math.sin(hh)
                                sum_s += (1.0 / rho - d0 / rho**2) * math.sin(bm)
                    if law_kind == PURSUIT:
                        w = omega0 + kappa * _wrap(best_b - target) if count > 0 else search
                    else:
                        w = omega0 + (-sgn * kappa * sum_c)
                        if law_kind == LAW21:
                            w = w + kappa_s * sum_s
                    if limit:
                        w = min(max(w, -omax), omax)
                    om_new[i] = w
                    nvis[i] = count
                for i in range(n):
                    hold[b, i] = om_new[i]
            slot = rec_slot[k]
            if slot >= 0:
                for i in range(n):
                    rec_x[b, slot, i, 0] = x[b, i, 0]
                    rec_x[b, slot, i, 1] = x[b, i, 1]
                    rec_x[b, slot, i, 2] = x[b, i, 2]
                    rec_om[b, slot, i] = hold[b, i]
                    rec_vis[b, slot, i] = nvis[i]
            if k == k1 - 1 and k1 == rec_slot.shape[0]:
                break
            for i in range(n):
                th = x[b, i, 2]
                a = hold[b, i] * dt
                h = 0.5 * a
                if abs(a) < ARC_SMALL_TURN:
                    fac = 1.0 - h * h / 6.0
                    sh = h * fac
                    ch = 1.0 - 0.5 * h * h
                else:
                    sh = math.sin(h)
                    ch = math.cos(h)
                    fac = sh / h
                chord = v * dt * fac
                # cos, sin of th + h and of th + a by angle addition from those of th
                cm = cts[i] * ch - sts[i] * sh
                sm = sts[i] * ch + cts[i] * sh
                x[b, i, 0] = x[b, i, 0] + chord * cm
                x[b, i, 1] = x[b, i, 1] + chord * sm
                x[b, i, 2] = _wrap(th + a)
                cts[i] = cm * ch - sm * sh
                sts[i] = sm * ch + cm * sh


def supported(problem) -> bool:
    """Whether :func:`run_camera` runs this problem (else the reference path does)."""
    s, law = problem.sensor, problem.law
    return (
        getattr(problem.plant, "stateless_kinematic", False)
        and type(s) is CameraSensor
        and s.identity in ("anonymous", "identified")
        and problem.graph.kind == "complete"
        and s.camera.false_rate == 0
        and type(law) in (BearingOnlyLaw, BearingAvoidanceLaw, BearingPursuitLaw)
        and type(problem.actuator) is OmegaLimit
        and problem.integrator == "sampled"
    )


def run_camera(problem) -> Trajectory | None:
    """Run a camera problem compiled; None when :func:`supported` says no."""
    if not supported(problem):
        return None
    ensure_fresh_cache()
    started = time.perf_counter()
    p = problem
    sensor, law, cam = p.sensor, p.law, p.sensor.camera
    x = p.x0.copy()
    batch, n = x.shape[0], x.shape[1]
    sensor.reset(x, p.graph, p.rng, with_range=law.needs_range)
    det_rng, cen_rng, noise_rng, width_rng, _, _ = sensor.noise_streams()
    record = p.record_steps()
    rec_slot = np.full(p.n_steps + 1, -1, dtype=np.int64)
    rec_slot[record] = np.arange(len(record))
    rec_x = np.empty((batch, len(record), n, 3))
    rec_om = np.empty((batch, len(record), n))
    rec_vis = np.zeros((batch, len(record), n), dtype=np.int32)
    hold = np.zeros((batch, n))
    with_width = law.needs_range and cam.width_noise_px > 0
    flags = np.array(
        [
            cam.occlusion,
            cam.detect_half_px > 0,
            cam.centroid_noise_px > 0,
            with_width,
            cam.noise_deg > 0,
            math.isfinite(p.actuator.omega_max),
            sensor.identity == "anonymous",
        ],
        dtype=np.bool_,
    )
    params = [
        cam.fov, cam.yaw, cam.offset_m[0], cam.offset_m[1], cam.body_radius_m,
        cam.marker_diameter_m, cam.focal_px, 0.5 * cam.resolution_px, float(cam.resolution_px),
        cam.quantum_px, cam.detect_half_px, cam.detect_slope_px, float(cam.full_circle),
        float(cam.lens == "pinhole"), p.actuator.omega_max, BOUNDARY_TOL,
    ]  # fmt: skip
    camp = np.array(params, dtype=np.float64)
    lawp, kind = _law_params(law)
    ce = p.control_every
    n_eval = p.n_steps // ce + 1
    empty = np.empty((0, 0, 0, 0))
    shape = (batch, n, n)
    e0 = 0
    while e0 < n_eval:
        m = min(BLOCK_EVALUATIONS, n_eval - e0)
        size = (m, *shape)
        det_u = det_rng.random(size) if flags[1] else empty
        cen_z = cen_rng.normal(0.0, cam.centroid_noise_px, size) if flags[2] else empty
        wid_z = width_rng.normal(0.0, cam.width_noise_px, size) if flags[3] else empty
        noi_z = noise_rng.normal(0.0, math.radians(cam.noise_deg), size) if flags[4] else empty
        k0 = e0 * ce
        k1 = min(p.n_steps + 1, (e0 + m) * ce)
        camera_block(
            x, hold, k0, k1, ce, e0, camp, flags, kind, lawp, float(p.v), float(p.dt),
            det_u, cen_z, wid_z, noi_z, rec_slot, rec_x, rec_om, rec_vis,
        )  # fmt: skip
        e0 += m
    return Trajectory(
        t=record * p.dt,
        x=rec_x,
        omega=rec_om,
        n_visible=rec_vis,
        coincident_events=np.zeros(batch, dtype=np.int64),
        config=p.config,
        status="ok",
        wall_time_s=time.perf_counter() - started,
    )


def _law_params(law) -> tuple[np.ndarray, int]:
    sgn = math.copysign(1.0, law.omega0)
    if type(law) is BearingPursuitLaw:
        values = [
            law.omega0, law.kappa, 0.0, 0.0, law.target_bearing, math.radians(law.cut_deg),
            law.search_rate, sgn,
        ]  # fmt: skip
        return np.array(values), PURSUIT
    if type(law) is BearingAvoidanceLaw:
        return np.array([law.omega0, law.kappa, law.kappa_s, law.d0, 0, 0, 0, sgn]), LAW21
    return np.array([law.omega0, law.kappa, 0, 0, 0, 0, 0, sgn]), LAW17
