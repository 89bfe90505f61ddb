"""``circform-camera``: every robot's on-board camera, simulated from ground truth, as a ROS 2 node.

Subscribes every robot's ground truth ``/<robot>/odom`` and, for each complete set of one time
stamp (as the tracker's ``sync`` mode does), runs the camera model of the run
(:class:`circform.sensing.camera.CameraSensor`: field of view, occlusion, pixel noise, detection
probability, identities) and publishes to each robot only what its own camera measured, on
``/<robot>/detections`` (``geometry_msgs/PoseArray``, stamped with the ground truth's time):

- one pose per measurement slot (the graph's neighbour slots; for anonymous detections the
  detections right to left);
- ``position.x`` = bearing (rad, body frame), ``position.y`` = range (m; NaN when the model
  gives none), ``position.z`` = 1 for a detection, 0 for an empty slot;
- ``orientation`` = the bearing as a yaw (for viewers).

The controller (``input = "detections"``) turns these into the law's ``(bearing, valid, range)``
with :func:`decode_detections`. The robot's odometry ``[v, omega]`` from the ``odom`` twists is
handed to the camera model (the association mode dead-reckons with it). After each set it
publishes the stamp on ``/circform/measured`` (:data:`circform.ros.MEASURED_TOPIC`): the fleet
simulator does not take the next step before the camera has measured this one.

The camera knows the truth, so it also says, for the run's record only, which slots each robot
saw and which of those held another robot's detection (a misread marker, a track that took
another robot): one ``std_msgs/Float64MultiArray`` per image set on
:data:`IDENTITIES_TOPIC` (:func:`encode_slot_record`). The launcher's recorder turns it into the
launch's ``Trajectory.seen`` and ``Trajectory.mislabeled`` (``summary.json``'s ``mislabeled``),
as ``circform run`` records them; it is in ``recording.mcap`` too. No controller subscribes to
it: the law sees the detections only.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from circform.errors import ConfigError, require_positive
from circform.graphs import make_graph
from circform.ros import PUBLISH_DEPTH, measured_publisher, measurement_qos, require_ros, topic
from circform.ros.messages import pose_xyt, yaw_quaternion
from circform.ros.params import REQUIRED, declare, run_node

IDENTITIES_TOPIC = "/circform_camera/identities"
"""``std_msgs/Float64MultiArray``, the truth of each image set (:func:`encode_slot_record`):
``[t, N, K, identities, flag_0_0, ..., flag_{N-1}_{K-1}]``, for the recorder, not the robots."""

SLOT_UNSEEN, SLOT_SEEN, SLOT_MISLABELED = 0, 1, 2
"""The flag of a robot's neighbour slot in an :data:`IDENTITIES_TOPIC` message: not seen; seen
(its detection came from the slot's own robot, or claims no identity); seen holding another
robot's detection."""

PARAMETERS = {
    "robots": ("str_list", REQUIRED),
    "graph": ("str", "complete"),
    "edges": ("int_list", []),
    "directed": ("bool", False),
    "camera": ("str", "{}"),
    "with_range": ("bool", False),
    "speed": ("float", 0.0),
    "seed": ("int", 0),
    "stale_timeout": ("float", 0.5),
}
"""name -> (kind, default). ``camera`` is the run's ``[sensing]`` section as a JSON object
(``kind = "camera"`` keys, see docs/CAMERAS.md); ``with_range``: the law needs ranges (eq. 21);
``speed``: the robots' forward speed (m/s, for the association's start-up handshake);
``seed``: the run's ``init.seed`` (the camera draws from the stream `circform run` gives its
sensor); ``stale_timeout`` in seconds of stamp time."""


def camera_sensor(text: str, speed: float) -> Any:
    """The camera model of the ``camera`` parameter (a ``[sensing]`` section as JSON)."""
    from circform.sensing.camera import CameraSensor

    try:
        params = json.loads(text or "{}")
    except json.JSONDecodeError as exc:
        raise ConfigError("camera", text, f"expected a JSON object ({exc.msg})") from None
    if not isinstance(params, dict):
        raise ConfigError("camera", text, "expected a JSON object of [sensing] keys")
    params = {k: v for k, v in params.items() if k not in ("kind", "delay_s")}

    class _Run:  # what from_config reads of a run config
        v = speed
        data: dict = {}

    return CameraSensor.from_config(params, _Run())


def use_camera(params: dict[str, dict[str, Any]], cfg: Any, common: dict[str, Any]) -> None:
    """Rewire ``circform ros launch``'s node parameters for a ``[sensing] kind = "camera"`` run:
    the camera node replaces the tracker and the controllers take ``input = "detections"``."""
    sensing = dict(cfg.section("sensing"))
    if sensing.get("kind") != "camera":
        return
    tracker = params.pop("circform_tracker")
    sensing.pop("kind", None)
    if sensing.pop("delay_s", 0.0):
        raise ConfigError("sensing.delay_s", sensing, "the ROS camera node has no delay model")
    params["circform_camera"] = {
        **common,
        "robots": tracker["robots"],
        "graph": tracker["graph"],
        "edges": tracker["edges"],
        "directed": tracker["directed"],
        "camera": json.dumps(sensing),
        "with_range": bool(cfg.make_law().needs_range),
        "speed": float(cfg.v),
        "seed": int(cfg.section("init")["seed"]),
        "stale_timeout": tracker["stale_timeout"],
    }
    for name, p in params.items():
        if name.endswith("_controller"):
            p["input"] = "detections"


def encode_detections(bearing: np.ndarray, valid: np.ndarray, rng: np.ndarray | None) -> list:
    """``(x, y, z)`` per slot: bearing, range (NaN: none), 1/0 detected (module docstring)."""
    out = []
    for k in range(len(bearing)):
        r = math.nan if rng is None or not valid[k] else float(rng[k])
        out.append((float(bearing[k]) if valid[k] else 0.0, r, 1.0 if valid[k] else 0.0))
    return out


def encode_slot_record(
    stamp_ns: int, valid: np.ndarray, mislabeled: np.ndarray | None
) -> list[float]:
    """The :data:`IDENTITIES_TOPIC` data of one image set: ``[t (s), N, K, identities, flags]``
    with ``valid`` ``(N, K)`` the slots each robot saw and ``mislabeled`` ``(N, K)`` those that
    held another robot's detection (None: the camera claims no identity it could get wrong,
    ``identities`` = 0); flags row by row (:data:`SLOT_SEEN` ...)."""
    valid = np.asarray(valid, dtype=bool)
    flags = valid.astype(np.float64)
    if mislabeled is not None:
        flags[np.asarray(mislabeled, dtype=bool) & valid] = SLOT_MISLABELED
    n, k = valid.shape
    head = [stamp_ns * 1e-9, float(n), float(k), 0.0 if mislabeled is None else 1.0]
    return head + flags.ravel().tolist()


def decode_slot_record(data: list[float], n: int) -> tuple[int, np.ndarray, bool]:
    """``(stamp_ns, flags (N, K) int8, identities)`` of an :data:`IDENTITIES_TOPIC` message of a
    run of ``n`` robots; ValueError naming the field for one that breaks the encoding."""
    arr = np.asarray(data, dtype=float)
    if arr.size < 4 or not np.all(np.isfinite(arr[:4])) or arr[0] < 0:
        raise ValueError(
            f"identities: got a header {arr[:4].tolist()}; expected [t >= 0, N, K, 0|1]"
        )
    count, slots, identities = int(arr[1]), int(arr[2]), arr[3]
    if count != n or slots < 0 or arr.size != 4 + count * slots or identities not in (0.0, 1.0):
        raise ValueError(
            f"identities: got N = {arr[1]:g}, K = {arr[2]:g}, {arr.size - 4} flags, identities "
            f"= {identities:g}; expected N = {n}, N * K flags, identities 0 or 1"
        )
    flags = arr[4:].reshape(count, slots)
    allowed = (SLOT_UNSEEN, SLOT_SEEN) + ((SLOT_MISLABELED,) if identities else ())
    bad = ~np.isin(flags, allowed)
    if bad.any():
        i, k = np.argwhere(bad)[0]
        raise ValueError(
            f"identities: flag of robot {i}, slot {k} is {flags[i, k]:g}; allowed: {allowed}"
        )
    return int(round(arr[0] * 1e9)), flags.astype(np.int8), bool(identities)


def decode_detections(rows: list[tuple[float, float, float]]) -> tuple[np.ndarray, ...]:
    """``(bearing, valid, range)`` arrays ``(K,)`` from :func:`encode_detections` rows; an
    undetected slot is invalid, a missing range (NaN, or inf) is ``inf``.

    A message that breaks the encoding is refused, never read as missing neighbours: ConfigError
    naming the slot's field and value for a detection flag other than 0 or 1, a detected slot
    whose bearing is not finite, or a range that is not NaN, inf or > 0.
    """
    arr = np.asarray(rows, dtype=float).reshape(-1, 3)
    flag = arr[:, 2]
    for k in np.flatnonzero((flag != 0.0) & (flag != 1.0)):
        raise ConfigError(
            f"detections.poses[{k}].position.z", float(flag[k]), "expected 1 (detected) or 0"
        )
    valid = flag == 1.0
    for k in np.flatnonzero(valid & ~np.isfinite(arr[:, 0])):
        raise ConfigError(
            f"detections.poses[{k}].position.x",
            float(arr[k, 0]),
            "a detected slot needs a finite bearing (rad); an empty slot has position.z = 0",
        )
    r = arr[:, 1]
    for k in np.flatnonzero(valid & ~(np.isnan(r) | (r > 0.0))):
        raise ConfigError(
            f"detections.poses[{k}].position.y",
            float(r[k]),
            "expected a range > 0 (m), or NaN for none",
        )
    bearing = np.where(valid, arr[:, 0], 0.0)
    rng = np.where(valid & np.isfinite(r), r, np.inf)
    return bearing, valid, rng


def make_node():
    """Build the camera node (after ``rclpy.init``); raises ConfigError for bad parameters."""
    require_ros("circform-camera")
    from geometry_msgs.msg import Pose, PoseArray
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from std_msgs.msg import Float64MultiArray

    class Camera(Node):
        def __init__(self) -> None:
            super().__init__("circform_camera")
            p = declare(self, PARAMETERS)
            self.robots = p["robots"]
            n = len(self.robots)
            if len(set(self.robots)) != n or n < 2:
                raise ConfigError("robots", self.robots, "need at least 2 distinct robot names")
            edges = p["edges"]
            if len(edges) % 2:
                raise ConfigError("edges", edges, "expected a flat list [i0, j0, i1, j1, ...]")
            pairs = np.asarray(edges, dtype=np.int64).reshape(-1, 2) if edges else None
            self.graph = make_graph(p["graph"], n, pairs, directed=p["directed"])
            speed = require_positive("speed", p["speed"], allow_zero=True)
            self.sensor = camera_sensor(p["camera"], speed)
            self.with_range = bool(p["with_range"])
            self.rng = np.random.default_rng([p["seed"], 1])  # as `circform run` seeds it
            self.stale_ns = int(require_positive("stale_timeout", p["stale_timeout"]) * 1e9)
            self.stamp_ns = np.full(n, -1, dtype=np.int64)
            self.pose = np.full((n, 3), np.nan)
            self.twist = np.zeros((n, 2))
            self.arrived = np.zeros(n, dtype=bool)
            self.last_ns = -1
            self.last_msgs: list = []
            self.last_record: Any = None
            self.started = False
            qos = measurement_qos()  # the newest odometry, never a backlog (a hang, resumed)
            pub_qos = QoSProfile(depth=PUBLISH_DEPTH)  # the recorder may lag: keep its messages
            self.pubs = [
                self.create_publisher(PoseArray, topic(r, "detections"), pub_qos)
                for r in self.robots
            ]
            self.identities = self.create_publisher(Float64MultiArray, IDENTITIES_TOPIC, pub_qos)
            for i, robot in enumerate(self.robots):
                self.create_subscription(
                    Odometry, topic(robot, "odom"), lambda m, i=i: self.on_odom(i, m), qos
                )
            self.measured = measured_publisher(self)  # lock-step: this stamp is out
            self.get_logger().info(f"camera: {self.sensor.describe()}")

        def on_odom(self, i: int, msg: Odometry) -> None:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if stamp < self.stamp_ns[i]:
                return
            self.stamp_ns[i], self.pose[i] = stamp, pose_xyt(msg.pose.pose)
            self.twist[i] = msg.twist.twist.linear.x, msg.twist.twist.angular.z
            self.arrived[i] = True
            newest = int(self.stamp_ns.max())
            if np.all(self.stamp_ns == newest) and np.all(self.arrived):
                self.publish(newest)
                self.measured(newest)

        def publish(self, stamp_ns: int) -> None:
            """One image per robot of the poses of ``stamp_ns``; each robot gets its own."""
            self.arrived[:] = False
            x = self.pose[None].copy()
            if not self.started:
                self.sensor.reset(x, self.graph, self.rng, with_range=self.with_range)
                self.started = True
            if stamp_ns <= self.last_ns:
                # a re-sent initial state (for controllers that started late): the same images
                if stamp_ns == self.last_ns:
                    for pub, msg in zip(self.pubs, self.last_msgs, strict=True):
                        pub.publish(msg)
                    if self.last_record is not None:
                        self.identities.publish(self.last_record)
                return
            u = None if self.last_ns < 0 else self.twist[None].copy()
            self.last_ns = stamp_ns
            meas = self.sensor.measure(stamp_ns * 1e-9, x, u)
            self.last_msgs = []
            for i, pub in enumerate(self.pubs):
                msg = PoseArray()
                msg.header.frame_id = f"{self.robots[i]}/camera"
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
                rng = None if meas.range is None else meas.range[0, i]
                for bx, by, bz in encode_detections(meas.bearing[0, i], meas.valid[0, i], rng):
                    pose = Pose()
                    pose.position.x, pose.position.y, pose.position.z = bx, by, bz
                    q = pose.orientation
                    q.x, q.y, q.z, q.w = yaw_quaternion(bx)
                    msg.poses.append(pose)
                self.last_msgs.append(msg)
                pub.publish(msg)
            # the truth of these images, for the run's record (before the stamp is out)
            record = encode_slot_record(stamp_ns, meas.valid[0], _first(meas.mislabeled))
            self.last_record = Float64MultiArray(data=record)
            self.identities.publish(self.last_record)

    return Camera()


def _first(a: np.ndarray | None) -> np.ndarray | None:
    return None if a is None else a[0]


def main(args: list[str] | None = None) -> int:
    """Entry point of ``circform-camera``."""
    return run_node("circform-camera", make_node, args)


if __name__ == "__main__":
    raise SystemExit(main())
