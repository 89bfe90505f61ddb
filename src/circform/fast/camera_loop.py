"""Compiled twin of the camera sensor fused with the laws that declare a camera variant.

:func:`run_camera` runs ``simulate`` problems whose sensor is a
:class:`~circform.sensing.camera.CameraSensor` (identity ``anonymous`` on the complete graph;
``marker`` with its misreads and ``identified`` on any graph: the law sums the detections of the
robot's neighbour slots, for markers those read as a neighbour's ID; false detections too;
``associate`` with either associator, Kalman or greedy, on any graph, any number of robots,
false detections too:
:mod:`~circform.fast.camera_associate` turns detections into tracks first), whose law's
registration declares a camera variant (``camera=`` in :mod:`circform.laws.registry`: laws (17),
(21), bearing pursuit and pursuit with avoidance, :mod:`circform.fast.camera_laws`), with the
``|omega| <= omega_max`` limit, the kinematic plant and the sampled integrator. Anything else
returns None (the reference path runs it; :func:`unsupported` says why).

Random numbers: the camera's draws (detection, centroid, width and bearing noise, false
detections, marker misreads) are
counter-based (:mod:`~circform.fast.camera_draws`): each is a hash of the sensor's stream key, the
evaluation, the trial, the observer and the target, which the kernel computes in the lanes, in
parallel, and the reference computes with NumPy over whole arrays, to the same bits (tested). So
the compiled run equals the reference run to round-off, noise included, in one parallel launch
(a CLI run: in spans sized by work, a stop request acted on between two, the same bits;
:func:`camera_span_steps`).

The kernel (:mod:`~circform.fast.camera_lanes`) runs a chunk of trials side by side in SIMD lanes
(:func:`chunk_lanes`: 32 to 128 by batch size), chunks in parallel.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import get_num_threads

from circform import stop
from circform.dynamics import OmegaLimit
from circform.fast import backend as fast_backend
from circform.fast.backend import threads_allowed
from circform.fast.cache import ensure_fresh_cache
from circform.fast.camera_associate import (
    MODES,
    OFF,
    associate_params,
    chunk_tracks,
    detection_columns,
    permutations,
)
from circform.fast.camera_draws import poisson_thresholds
from circform.fast.camera_lanes import (
    ANONYMOUS,
    IDENTIFIED,
    MARKER_IDS,
    camera_chunks,
    chunk_steps,
)
from circform.fast.camera_laws import camera_law, law_unsupported
from circform.fast.camera_record import slot_records
from circform.fast.kernels_lanes import LANES
from circform.plants.base import no_contacts
from circform.sensing.camera import CameraSensor
from circform.sensing.visibility import BOUNDARY_TOL
from circform.trajectory import Trajectory

IDENTITY_CODES = {
    "anonymous": ANONYMOUS,
    "identified": IDENTIFIED,
    "marker": MARKER_IDS,
    "associate": IDENTIFIED,  # detections by robot, then tracks (camera_associate)
}


def unsupported(problem) -> str | None:
    """Why :func:`run_camera` cannot run ``problem`` (None: it can; then the reference runs)."""
    s, law = problem.sensor, problem.law
    if type(s) is not CameraSensor:
        return f"sensor {type(s).__name__} (only CameraSensor)"
    if not getattr(problem.plant, "stateless_kinematic", False):
        return f"plant {type(problem.plant).__name__} (only the kinematic unicycle)"
    if s.identity not in IDENTITY_CODES:
        return f"identity '{s.identity}'"
    reason = law_unsupported(law)
    if reason is not None:
        return reason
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


SHARE_PAIR_WIDTHS = True
"""Whether the kernel computes a pair's marker width and detection factor once for both of its
robots where that gives the same bits (an omni lens at the body's centre:
:mod:`~circform.fast.camera_lanes`); False computes every ordered pair (for the test that the
two agree)."""
CHUNK_LANES = (LANES, 2 * LANES, 4 * LANES)
"""Trials per chunk the camera kernel takes (32, 64, 128): a wider chunk spreads each image's
fixed work (the draws' per-trial bases, loop set-up, reference counts) over more trials."""
CHUNKS_PER_THREAD = 4
"""The widest chunk is taken that still leaves this many chunks per thread (load balance)."""


def chunk_lanes(batch: int, threads: int = 2) -> int:
    """Trials per chunk for ``batch`` trials: the widest of :data:`CHUNK_LANES` giving at least
    ``CHUNKS_PER_THREAD`` chunks per thread (else the narrowest, least padding). A trial's result
    does not depend on it, to the bit: lanes are independent, and the marker width's arcsine is
    the series or the general one by the lane's own marker, whatever its chunk mates
    (``tests/test_camera_fast.py::test_chunk_width_does_not_change_a_trial``)."""
    for lanes in reversed(CHUNK_LANES):
        if batch >= lanes * CHUNKS_PER_THREAD * threads:
            return lanes
    return CHUNK_LANES[0]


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
    rec_saw = np.zeros((batch, len(record), n, n), dtype=np.uint8)  # camera_record's bytes
    lanes = chunk_lanes(batch, get_num_threads() if threads_allowed() else 1)
    states = _chunks(x0, lanes)
    hold = np.zeros((states.shape[0], n, lanes))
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
            SHARE_PAIR_WIDTHS,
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
    lawp, kind = camera_law(law)
    adj = neighbour_counts(p.graph.neighbor_table(), n)
    assoc = _association(sensor, batch, states.shape[0], lanes)
    ce = p.control_every
    keys = sensor.draw_keys()
    common = (
        camp, flags, kind, lawp, adj, float(p.v), float(p.dt), keys, rec_slot, rec_x, rec_om,
        rec_vis, rec_saw,
    )  # fmt: skip
    k1 = p.n_steps + 1  # the draws are hashed in the kernel: one launch for the whole run ...
    most = camera_span_steps(p, states.shape[0] * lanes) if stop.armed() else k1
    for k0, k_end in step_spans(k1, ce, most):  # ... or, in a CLI run, spans (the same bits)
        stop.check()  # a stop requested (its exception perhaps lost) ends the run here
        _camera_span(states, hold, nvis, batch, k0, k_end, ce, common, assoc)
    seen, mislabeled = slot_records(sensor, p.graph.neighbor_table(), rec_vis, rec_saw)
    return Trajectory(
        t=record * p.dt,
        x=rec_x,
        omega=rec_om,
        n_visible=rec_vis,
        seen=seen,
        mislabeled=mislabeled,
        coincident_events=np.zeros(batch, dtype=np.int64),
        config=p.config,
        status="ok",
        wall_time_s=time.perf_counter() - started,
        speed=np.full(rec_om.shape, float(p.v)),  # the omega limit applies v as commanded
        contacts=no_contacts(),
    )


CAMERA_PAIR_COST = 7.0
"""The CPU cost of one observer-target pair of a camera image (projection, pixel model, draws,
the law's terms), in ideal-kernel pair evaluations, the unit of
:data:`~circform.fast.backend.STOP_SPAN_PAIRS` (measured, B = 2048, N = 5, 180 deg omni: 3.0
noiseless, 6.5-7.1 with centroid noise, detection probability and 1 deg noise; ``python
bench/camera_cases.py --spans``)."""
CAMERA_OCCLUSION_COST = 0.25
"""One occlusion test (observer, target, a third body) in the same unit (measured
at N = 5: 0.6 a pair, 0.2 a test)."""
CAMERA_ASSOCIATE_COST = 160.0
"""The Kalman associator per observer-track pair (predict, gate, the joint assignment over the
permutation table) in the same unit (measured at N = 5: 155)."""


def camera_span_steps(problem, lanes_total: int) -> int:
    """Steps of a span of a CLI camera run: about :data:`~circform.fast.backend.STOP_SPAN_PAIRS`
    ideal pair evaluations of work (:data:`CAMERA_PAIR_COST` and the occlusion and association
    costs per image, over every lane computed, padding included), a whole number of control
    periods (a span starts where the law is evaluated), at least one."""
    p = problem
    n, cam = p.x0.shape[1], p.sensor.camera
    detections = n + (int(cam.max_false) if cam.false_rate > 0 else 0)
    pairs = n * (detections - 1) * CAMERA_PAIR_COST
    if cam.occlusion and n > 2:
        pairs += n * (n - 1) * (n - 2) * CAMERA_OCCLUSION_COST
    if p.sensor.identity == "associate":
        pairs += n * (n - 1) * CAMERA_ASSOCIATE_COST
    per_step = lanes_total * (pairs / p.control_every + n)  # + the integration of each robot
    periods = int(fast_backend.STOP_SPAN_PAIRS // max(per_step * p.control_every, 1.0))
    return p.control_every * max(1, periods)


def step_spans(k1: int, control_every: int, most: int) -> list[tuple[int, int]]:
    """Step ranges ``[k0, k_end)`` covering ``0 .. k1 - 1``, each of at most ``most`` steps
    (``most`` a whole number of control periods) and starting at a control step, so that each
    span evaluates the law at its first step as one call would: the state, the held command,
    the counts and the associator's tracks are carried in place between spans."""
    if most >= k1:
        return [(0, k1)]
    if most % control_every:
        raise ValueError(f"span of {most} steps is not a whole number of {control_every}")
    return [(k0, min(k0 + most, k1)) for k0 in range(0, k1, most)]


def _camera_span(states, hold, nvis, batch, k0, k1, ce, common, assoc) -> None:
    """Steps ``k0 .. k1 - 1`` of every chunk, in place: in parallel, or (a forked worker, where
    Numba's threads do not survive fork) the same kernel chunk by chunk."""
    if threads_allowed():
        camera_chunks(states, hold, nvis, batch, k0, k1, ce, *common, *assoc)
        return
    pose, trk, cov = assoc[1:4]
    for ch in range(states.shape[0]):
        chunk_steps(
            states[ch], hold[ch], nvis[ch], ch * states.shape[3], batch, k0, k1, ce, *common,
            assoc[0],
            pose[ch], trk[ch], cov[ch], *assoc[4:],
        )  # fmt: skip


def _identity_params(sensor: CameraSensor) -> list[float]:
    """``cam[CAM_FALSE:]``: ``[F, identity code, misid_rate, P(X <= 0 .. F-1)]``."""
    cam = sensor.camera
    n_false = int(cam.max_false) if cam.false_rate > 0 else 0
    thresholds = poisson_thresholds(cam.false_rate, n_false)
    return [float(n_false), float(IDENTITY_CODES[sensor.identity]), sensor.misid_rate, *thresholds]


def _exact_inverse(q: float) -> float:
    """``1/q`` when it is exact (``q`` a power of two, so ``u * (1/q) == u / q``), else 0."""
    return 1.0 / q if q > 0 and math.frexp(q)[0] == 0.5 else 0.0


def _association(sensor, batch: int, chunks: int, lanes: int) -> tuple:
    """``(mode, pose, trk, cov, ap, perms)`` for the kernel: the associator (either, any number
    of robots, false detections too) and its start-up tracks by chunk
    (:mod:`~circform.fast.camera_associate`), or placeholders when not associating."""
    if sensor.identity != "associate":
        return (
            OFF, np.zeros((chunks, 1, 1, 1)), np.zeros((chunks, 1, 1, 1, 1)),
            np.zeros((chunks, 1, 1, 1, 1, 1)), np.zeros(9), np.zeros((1, 1), dtype=np.int64),
        )  # fmt: skip
    pose, trk, cov = chunk_tracks(sensor, batch, lanes)
    perms = permutations(detection_columns(sensor))  # the padded assignment is D x D
    return MODES[sensor.association], pose, trk, cov, associate_params(sensor), perms


def neighbour_counts(table: np.ndarray, n: int) -> np.ndarray:
    """``(N, N)``: how many neighbour slots of robot ``i`` (rows of ``table``, ``-1`` padding)
    hold robot ``j`` (a slot listed twice counts twice)."""
    counts = np.zeros((n, n))
    rows = np.repeat(np.arange(n), table.shape[1])
    cols = table.reshape(-1)
    keep = cols >= 0
    np.add.at(counts, (rows[keep], cols[keep]), 1.0)
    return counts
