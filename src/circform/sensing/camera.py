"""Camera sensor: what an on-board camera reports, as :class:`~circform.sensing.Measurements`.

Per image, robot ``i``'s camera (:class:`~circform.sensing.camera_model.CameraModel`) sees the
markers that are in view and not occluded (:mod:`circform.sensing.camera_view`), detects each
with a probability that falls with its blob size, measures its centroid (noise, pixel
quantisation) and, when the law needs ranges (eq. 21), its blob width (monocular range). Optional
false detections appear uniformly over the image. Then the detections are given identities:

- ``"anonymous"``: bearings only; the slots hold the detections right to left and
  ``neighbors = -1``. For the complete graph (laws 17 and 21 use only the set of bearings) and
  the anonymous bearing pursuit law.
- ``"marker"``: each marker's colour code, read wrong with probability ``misid_rate`` (then as a
  uniformly random other robot's code). Any graph; a wrong read feeds a wrong neighbour.
- ``"associate"``: identities known at the start (a start-up handshake), then kept by matching
  detections to tracks predicted from the last estimate and the robot's odometry
  (:mod:`~circform.sensing.camera_association`). Any graph, while a neighbour is not lost for
  long (a track coasts on its constant-velocity prediction).
- ``"identified"``: the true identities (the reference for tests). Any graph.

On the complete graph laws (17) and (21) sum over neighbours, so anonymous detections give the
same command as identified ones (tested). Ring and other graphs need identities.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from circform.angles import wrap
from circform.errors import ConfigError, require_positive
from circform.fast import camera_draws as draws
from circform.graphs import Graph
from circform.registry import take_params
from circform.sensing.base import Measurements
from circform.sensing.camera_association import Associator, KalmanAssociator
from circform.sensing.camera_model import CameraModel
from circform.sensing.camera_view import camera_view
from circform.sensing.delay import with_delay
from circform.sensing.slot import SlotSensor
from circform.sensing.visibility import check_probability

IDENTITIES = ("anonymous", "marker", "associate", "identified")
CAMERA_KEYS = tuple(f.name for f in dataclasses.fields(CameraModel))
SENSOR_KEYS = (
    "identity",
    "misid_rate",
    "association",
    "gate_sigma",
    "ambiguity",
    "gate_deg",
    "gate_log_range",
)
ASSOCIATIONS = ("kalman", "greedy")
DEFAULT_BODY_RADIUS_M = CameraModel.body_radius_m


def footprint_radius(ctx: Any) -> float | None:
    """The robot profile's footprint radius (``[body] footprint_radius_m``), if the run has one."""
    data = getattr(ctx, "data", None) or {}
    for section in ("body", "plant"):
        value = (data.get(section) or {}).get("footprint_radius_m")
        if value is not None:
            return float(value)
    return None


class CameraSensor(SlotSensor):
    """An on-board camera per robot (all alike), measuring the markers of the other robots.

    Args:
        camera: the camera model.
        identity: how detections get identities (module docstring).
        misid_rate: probability that a marker's colour code is read as another robot's.
        association: ``"kalman"`` (Kalman tracks, joint assignment; gate ``gate_sigma``
            standard deviations) or ``"greedy"`` (alpha-beta tracks, greedy matching within
            ``gate_deg`` and ``gate_log_range``), for ``identity = "associate"``.
        speed_mps: the robots' common forward speed, which the association's start-up
            handshake assumes along each robot's initial heading (config: ``robots.v``).
    """

    streams = len(draws.STREAMS)  # keys of the counter-based draws (circform.fast.camera_draws)

    def __init__(
        self,
        camera: CameraModel | None = None,
        *,
        identity: str = "anonymous",
        misid_rate: float = 0.0,
        association: str = "kalman",
        gate_sigma: float = 4.0,
        ambiguity: float = 4.0,
        gate_deg: float = 15.0,
        gate_log_range: float = 0.4,
        speed_mps: float = 0.0,
    ) -> None:
        super().__init__()
        self.camera = camera if camera is not None else CameraModel()
        if identity not in IDENTITIES:
            raise ConfigError("sensing.identity", identity, f"allowed: {', '.join(IDENTITIES)}")
        self.identity = identity
        self.misid_rate = check_probability("sensing.misid_rate", misid_rate)
        if self.misid_rate > 0 and identity != "marker":
            raise ConfigError(
                "sensing.misid_rate", misid_rate, "applies to identity = 'marker' only"
            )
        if association not in ASSOCIATIONS:
            raise ConfigError(
                "sensing.association", association, f"allowed: {', '.join(ASSOCIATIONS)}"
            )
        self.association = association
        self.associator: Associator | KalmanAssociator
        if association == "kalman":
            self.associator = KalmanAssociator(
                self.camera, gate_sigma=gate_sigma, ambiguity=ambiguity
            )
        else:
            self.associator = Associator(gate_deg=gate_deg, gate_log_range=gate_log_range)
        self.speed_mps = require_positive("sensing.speed_mps", speed_mps, allow_zero=True)
        cam = self.camera
        self.stateless = (
            identity != "associate"
            and cam.centroid_noise_px == 0
            and cam.noise_deg == 0
            and cam.detect_half_px == 0
            and cam.false_rate == 0
            and cam.width_noise_px == 0
            and self.misid_rate == 0
        )
        self._n = 0
        self._keys: np.ndarray | None = None
        self._evaluation = 0

    @classmethod
    def from_config(cls, params: dict[str, Any], ctx: Any) -> Any:
        """``[sensing] kind = "camera"``: every :class:`CameraModel` field (``offset_m`` as
        ``[forward, left]``), ``identity``, ``misid_rate``, ``gate_deg``, ``gate_log_range`` and
        ``delay_s``. ``body_radius_m`` defaults to the profile's footprint radius."""
        p = take_params(params, "sensing", "camera", (*CAMERA_KEYS, *SENSOR_KEYS, "delay_s"))
        delay = p.pop("delay_s", 0.0)
        sensor_kw = {k: p.pop(k) for k in SENSOR_KEYS if k in p}
        if "offset_m" in p:
            offset = p["offset_m"]
            if not isinstance(offset, list | tuple) or len(offset) != 2:
                raise ConfigError("sensing.offset_m", offset, "[forward, left] in metres")
            p["offset_m"] = tuple(offset)
        if "body_radius_m" not in p:
            radius = footprint_radius(ctx)
            if radius is not None:
                p["body_radius_m"] = radius
        if sensor_kw.get("identity") == "associate":
            sensor_kw["speed_mps"] = ctx.v
        return with_delay(cls(CameraModel(**p), **sensor_kw), delay)

    def reset(
        self,
        x0: np.ndarray,
        graph: Graph,
        rng: np.random.Generator | None = None,
        *,
        with_range: bool,
    ) -> None:
        if self.identity == "anonymous" and graph.kind != "complete":
            raise ConfigError(
                "sensing.identity",
                "anonymous",
                f"anonymous detections carry no identity, so they serve the complete graph only "
                f"(graph is '{graph.kind}'); use identity = 'marker' or 'associate'",
            )
        self._n = graph.n
        super().reset(x0, graph, rng, with_range=with_range)
        self._keys = draws.stream_keys(self._rngs)
        self._evaluation = 0

    def start(self, x0: np.ndarray) -> None:
        if self.identity == "associate":
            x0 = np.asarray(x0, dtype=float)
            self.associator.start(x0, self.table(), self.speed_mps)

    @property
    def records_identities(self) -> bool:
        """Whether the camera can give a neighbour slot another robot's detection (``marker``:
        misreads, false detections read as a code; ``associate``: track swaps, false
        detections taken by a track), so that a run records which seen slots it mislabelled
        (``Trajectory.mislabeled``). Anonymous detections claim no identity; identified ones
        are the truth."""
        return self.identity in ("marker", "associate")

    @property
    def slots(self) -> int:
        """Slots per robot in the measurements: the graph's, or detections when anonymous."""
        if self.identity == "anonymous":
            extra = self.camera.max_false if self.camera.false_rate > 0 else 0
            return self._n - 1 + extra
        return self.table().shape[1]

    # -- one image per robot ----------------------------------------------------------------
    def detect(self, x: np.ndarray, evaluation: int = 0) -> dict[str, np.ndarray]:
        """Detections of one image per robot, ``(B, N, D)`` with ``D = N + max_false``.

        Column ``j < N`` is robot ``j``'s marker, the rest false detections. Keys: ``valid``,
        ``bearing`` (body frame, measured), ``angle`` (camera frame, measured), ``width_px``
        (measured), ``truth`` (robot index, -1 for a false detection). The random draws are
        those of image number ``evaluation`` (:mod:`circform.fast.camera_draws`: a pure
        function of the stream, the evaluation, the trial, the observer and the target).
        """
        cam = self.camera
        keys, e = self.draw_keys(), evaluation
        view = camera_view(x, cam)
        b, n = x.shape[0], x.shape[1]
        false_cols = cam.max_false if cam.false_rate > 0 else 0
        valid = view.visible.copy()
        if cam.detect_half_px > 0:
            draw = draws.uniforms(keys[draws.DETECTION], e, (b, n, n))
            valid &= draw < cam.detection_probability(view.width_px)
        u = cam.project(view.angle)
        bearing_z = None
        if cam.centroid_noise_px > 0 or cam.noise_deg > 0:
            pixel_z, bearing_z = draws.normals(keys[draws.PIXEL], e, (b, n, n + false_cols))
            if cam.centroid_noise_px > 0:
                u = u + cam.centroid_noise_px * pixel_z[..., :n]
        width = view.width_px
        if cam.width_noise_px > 0 and self._with_range:
            width_z, _ = draws.normals(keys[draws.WIDTH], e, (b, n, n))
            width = width + cam.width_noise_px * width_z
        truth = np.broadcast_to(np.arange(n), (b, n, n))
        if false_cols:
            f = false_cols
            thresholds = draws.poisson_thresholds(cam.false_rate, f)
            count_u = draws.uniforms(keys[draws.FALSE], e, (b, n, 1))[..., 0]
            count = draws.capped_poisson(count_u, thresholds)
            fvalid = np.arange(f)[None, None] < count[..., None]
            fu = cam.resolution_px * draws.uniforms(keys[draws.FALSE], e, (b, n, f), 1)
            span = draws.FALSE_WIDTH_SPAN_PX
            fw = cam.detect_half_px + span * draws.uniforms(keys[draws.FALSE], e, (b, n, f), 2)
            valid = np.concatenate([valid, fvalid], axis=-1)
            u = np.concatenate([u, fu], axis=-1)
            width = np.concatenate([width, fw], axis=-1)
            truth = np.concatenate([truth, np.full((b, n, f), -1)], axis=-1)
        uq = cam.quantise(u)
        if cam.full_circle:
            uq = np.mod(uq, cam.resolution_px)
        else:
            valid &= (uq >= 0) & (uq <= cam.resolution_px)
        angle = wrap(cam.unproject(uq))
        bearing = angle + cam.yaw
        if cam.noise_deg > 0:
            bearing = bearing + math.radians(cam.noise_deg) * bearing_z
        bearing = wrap(bearing)
        return {
            "valid": valid,
            "bearing": np.where(valid, bearing, 0.0),
            "angle": np.where(valid, angle, 0.0),
            "width_px": np.where(valid, np.maximum(width, 1e-3), 0.0),
            "truth": np.asarray(truth),
        }

    def draw_keys(self) -> np.ndarray:
        """The 64-bit keys of the camera's streams (:data:`~circform.fast.camera_draws.STREAMS`),
        from the child generators of the last :meth:`reset`; the compiled path hashes the same
        draws from them."""
        if self._keys is None:
            raise RuntimeError("CameraSensor.detect called before reset")
        return self._keys

    def measure(self, t: float, x: np.ndarray, u_applied: np.ndarray | None = None) -> Measurements:
        table = self.table()
        x = np.asarray(x, dtype=float)
        evaluation = self._evaluation
        self._evaluation += 1
        det = self.detect(x, evaluation)
        rho = None
        if self._with_range or self.identity == "associate":
            rho = np.where(
                det["valid"],
                self.camera.range_from_width(
                    det["angle"], np.where(det["valid"], det["width_px"], 1.0)
                ),
                np.inf,
            )
        source = None  # the robot whose detection fills each slot (-1: a false detection)
        if self.identity == "anonymous":
            bearing, valid, srho, neighbors = self._anonymous(det, rho)
        elif self.identity == "associate":
            bearing, valid, srho = self.associator.update(t, det, rho, u_applied)
            neighbors = table
            source = _by_slot(self.associator.assigned, table)
        else:
            read = det["truth"]
            if self.identity == "marker":
                read = self._read_markers(det["truth"], evaluation)
            bearing, valid, srho, pick = _by_identity(det, rho, read, table)
            neighbors = table
            source = np.take_along_axis(det["truth"], pick, -1)
        out_rho = srho if self._with_range else None
        mislabeled = None
        if self.records_identities:
            mislabeled = valid & (source != table[None])
        coincident = np.zeros(x.shape[0], np.int64)
        return Measurements(bearing, valid, out_rho, neighbors, coincident, mislabeled)

    def _anonymous(self, det: dict, rho: np.ndarray | None):
        k = self.slots
        key = np.where(det["valid"], det["angle"], np.inf)
        order = np.argsort(key, axis=-1, kind="stable")[..., :k]
        valid = np.take_along_axis(det["valid"], order, -1)
        bearing = np.where(valid, np.take_along_axis(det["bearing"], order, -1), 0.0)
        srho = None
        if rho is not None:
            srho = np.where(valid, np.take_along_axis(rho, order, -1), np.inf)
        neighbors = np.full((self._n, k), -1, dtype=np.int64)
        return bearing, valid, srho, neighbors

    def _read_markers(self, truth: np.ndarray, evaluation: int = 0) -> np.ndarray:
        """The colour code each detection ``(B, N, D)`` is read as: right, or another robot's.

        Stream ``marker``: slot 0 decides a misread (probability ``misid_rate``), slot 1 picks
        the code read instead, uniformly among the robots other than the observer and the truth
        (a false detection: other than the observer)."""
        key = self.draw_keys()[draws.MARKER]
        b, n, d = truth.shape
        observer = np.arange(n)[None, :, None]
        false = truth < 0
        wrong = draws.uniforms(key, evaluation, truth.shape) < self.misid_rate
        choices = np.where(false, n - 1, max(n - 2, 1))
        draw = draws.integers_below(key, evaluation, truth.shape, 1, choices)
        other = np.where(draw >= observer, draw + 1, draw)  # != observer
        lo = np.minimum(observer, truth)
        hi = np.maximum(observer, truth)
        alt = draw + (draw >= lo)
        alt = alt + (alt >= hi)
        alt = np.where(n > 2, alt, truth)
        read = np.where(wrong, alt, truth)
        return np.where(false, other, read)

    def describe(self) -> dict[str, Any]:
        out = {"kind": "camera", **self.camera.describe(), "identity": self.identity}
        if self.identity == "marker":
            out["misid_rate"] = self.misid_rate
        if self.identity == "associate":
            out.update(self.associator.describe())
        return out


def _by_slot(by_robot: np.ndarray, table: np.ndarray) -> np.ndarray:
    """``(B, N, K)``: ``by_robot (B, N, N)``'s entry of each neighbour slot's robot."""
    index = np.broadcast_to(np.where(table >= 0, table, 0), (by_robot.shape[0], *table.shape))
    return np.take_along_axis(by_robot, index, -1)


def _by_identity(det: dict, rho: np.ndarray | None, read: np.ndarray, table: np.ndarray):
    """Slot ``k`` of robot ``i`` takes the widest detection read as ``table[i, k]``; returns
    ``(bearing, valid, range, pick)``, ``pick`` the detection column of each slot."""
    match = det["valid"][:, :, None, :] & (read[:, :, None, :] == table[None, :, :, None])
    match &= (table >= 0)[None, :, :, None]
    score = np.where(match, det["width_px"][:, :, None, :], -1.0)
    pick = np.argmax(score, axis=-1)  # (B, N, K)
    valid = np.take_along_axis(match, pick[..., None], -1)[..., 0]
    bearing = np.where(valid, np.take_along_axis(det["bearing"], pick, -1), 0.0)
    srho = None
    if rho is not None:
        srho = np.where(valid, np.take_along_axis(rho, pick, -1), np.inf)
    return bearing, valid, srho, pick
