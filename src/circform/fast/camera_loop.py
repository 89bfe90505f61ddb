"""Compiled twin of the camera sensor fused with laws (17), (21) and the bearing pursuit law.

:func:`run_camera` runs ``simulate`` problems whose sensor is a
:class:`~circform.sensing.camera.CameraSensor` (identity ``anonymous``, ``identified`` or
``marker`` with its misreads, on the complete graph; false detections too), whose law is
:class:`~circform.laws.BearingOnlyLaw`, :class:`~circform.laws.BearingAvoidanceLaw` or
:class:`~circform.laws.bearing_pursuit.BearingPursuitLaw`, with the ``|omega| <= omega_max``
limit, the kinematic plant and the sampled integrator. Anything else returns None (the reference
path runs it; :func:`unsupported` says why).

Random numbers: the camera's draws (detection, centroid, width and bearing noise, false
detections, marker misreads) are
counter-based (:mod:`~circform.fast.camera_draws`): each is a hash of the sensor's stream key, the
evaluation, the trial, the observer and the target, which the kernel computes in the lanes, in
parallel, and the reference computes with NumPy over whole arrays, to the same bits (tested). So
the compiled run equals the reference run to round-off, noise included, in one parallel launch.

The kernel (:mod:`~circform.fast.camera_lanes`) runs ``LANES`` trials side by side in SIMD lanes,
chunks of them in parallel.
"""

from __future__ import annotations

import math
import time

import numpy as np

from circform.dynamics import OmegaLimit
from circform.fast.backend import threads_allowed
from circform.fast.cache import ensure_fresh_cache
from circform.fast.camera_draws import poisson_thresholds
from circform.fast.camera_lanes import (
    ANONYMOUS,
    IDENTIFIED,
    LAW17,
    LAW21,
    MARKER_IDS,
    PURSUIT,
    camera_chunks,
    chunk_steps,
)
from circform.fast.kernels_lanes import LANES
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw
from circform.laws.bearing_pursuit import BearingPursuitLaw
from circform.sensing.camera import CameraSensor
from circform.sensing.visibility import BOUNDARY_TOL
from circform.trajectory import Trajectory

LAWS = (BearingOnlyLaw, BearingAvoidanceLaw, BearingPursuitLaw)
IDENTITY_CODES = {"anonymous": ANONYMOUS, "identified": IDENTIFIED, "marker": MARKER_IDS}


def unsupported(problem) -> str | None:
    """Why :func:`run_camera` cannot run ``problem`` (None: it can; then the reference runs)."""
    s, law = problem.sensor, problem.law
    if type(s) is not CameraSensor:
        return f"sensor {type(s).__name__} (only CameraSensor)"
    if not getattr(problem.plant, "stateless_kinematic", False):
        return f"plant {type(problem.plant).__name__} (only the kinematic unicycle)"
    if s.identity not in IDENTITY_CODES:
        return f"identity '{s.identity}' (association is not compiled)"
    if problem.graph.kind != "complete":
        return f"graph '{problem.graph.kind}' (only the complete graph)"
    if type(law) not in LAWS:
        return f"law {type(law).__name__} (only eq. 17, eq. 21 and the bearing pursuit law)"
    if getattr(law, "error", "wrap") != "wrap":
        return f"law.error '{law.error}' (the compiled pursuit wraps the bearing error)"
    if type(problem.actuator) is not OmegaLimit:
        return f"actuator {type(problem.actuator).__name__} (only the omega limit)"
    if problem.integrator != "sampled":
        return f"integrator '{problem.integrator}' (only 'sampled')"
    if problem.x0.dtype != np.float64:
        return f"dtype {problem.x0.dtype}"
    return None


def supported(problem) -> bool:
    """Whether :func:`run_camera` runs this problem (else the reference path does)."""
    return unsupported(problem) is None


def _chunks(x0: np.ndarray, lanes: int) -> np.ndarray:
    """``(B, N, 3)`` -> ``(C, 3, N, L)``, the last chunk padded with copies of the last trial."""
    batch = x0.shape[0]
    count = -(-batch // lanes)
    padded = np.concatenate([x0, np.repeat(x0[-1:], count * lanes - batch, axis=0)])
    return np.ascontiguousarray(padded.reshape(count, lanes, *x0.shape[1:]).transpose(0, 3, 2, 1))


def run_camera(problem) -> Trajectory | None:
    """Run a camera problem compiled; None when :func:`unsupported` gives a reason."""
    if not supported(problem):
        return None
    ensure_fresh_cache()
    started = time.perf_counter()
    p = problem
    sensor, law, cam = p.sensor, p.law, p.sensor.camera
    x0 = np.ascontiguousarray(p.x0, dtype=np.float64)
    batch, n = x0.shape[0], x0.shape[1]
    sensor.reset(x0, p.graph, p.rng, with_range=law.needs_range)
    record = p.record_steps()
    rec_slot = np.full(p.n_steps + 1, -1, dtype=np.int64)
    rec_slot[record] = np.arange(len(record))
    rec_x = np.empty((batch, len(record), n, 3))
    rec_om = np.empty((batch, len(record), n))
    rec_vis = np.zeros((batch, len(record), n), dtype=np.int32)
    states = _chunks(x0, LANES)
    hold = np.zeros((states.shape[0], n, LANES))
    nvis = np.zeros_like(hold)
    with_width = law.needs_range and cam.width_noise_px > 0
    flags = np.array(
        [
            cam.occlusion,
            cam.detect_half_px > 0,
            cam.centroid_noise_px > 0,
            with_width,
            cam.noise_deg > 0,
            math.isfinite(p.actuator.omega_max),
        ],
        dtype=np.bool_,
    )
    params = [
        0.5 * cam.fov + BOUNDARY_TOL, cam.yaw, cam.offset_m[0], cam.offset_m[1],
        cam.body_radius_m, cam.marker_diameter_m, cam.focal_px, 0.5 * cam.resolution_px,
        float(cam.resolution_px), cam.quantum_px, cam.detect_half_px, cam.detect_slope_px,
        float(cam.full_circle), float(cam.lens == "pinhole"), p.actuator.omega_max,
        cam.centroid_noise_px, cam.width_noise_px, math.radians(cam.noise_deg),
        _exact_inverse(cam.quantum_px),
    ]  # fmt: skip
    params += _identity_params(sensor)
    camp = np.array(params, dtype=np.float64)
    lawp, kind = _law_params(law)
    ce = p.control_every
    keys = sensor.draw_keys()
    common = (
        camp, flags, kind, lawp, float(p.v), float(p.dt), keys, rec_slot, rec_x, rec_om, rec_vis
    )  # fmt: skip
    k1 = p.n_steps + 1  # the draws are hashed in the kernel: one launch for the whole run
    if threads_allowed():
        camera_chunks(states, hold, nvis, batch, 0, k1, ce, *common)
    else:  # a forked worker: Numba's threads do not survive fork; the same kernel, serially
        for ch in range(states.shape[0]):
            chunk_steps(states[ch], hold[ch], nvis[ch], ch * LANES, batch, 0, k1, ce, *common)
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


def _identity_params(sensor: CameraSensor) -> list[float]:
    """``cam[CAM_FALSE:]``: ``[F, identity code, misid_rate, P(X <= 0 .. F-1)]``."""
    cam = sensor.camera
    n_false = int(cam.max_false) if cam.false_rate > 0 else 0
    thresholds = poisson_thresholds(cam.false_rate, n_false)
    return [float(n_false), float(IDENTITY_CODES[sensor.identity]), sensor.misid_rate, *thresholds]


def _exact_inverse(q: float) -> float:
    """``1/q`` when it is exact (``q`` a power of two, so ``u * (1/q) == u / q``), else 0."""
    return 1.0 / q if q > 0 and math.frexp(q)[0] == 0.5 else 0.0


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
