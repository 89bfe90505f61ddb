"""The launcher's recorder: every topic of a run into an MCAP file, and the run as arrays.

The MCAP file has the ``ros2`` profile (schemas ``ros2msg``, messages ``cdr``, as ``ros2 bag``
writes them), so Foxglove and ``ros2 bag`` read it; log times are simulated time in ``sim`` mode.
Messages are stored as received (raw CDR, no re-encoding).

:class:`RunRecord` keeps what the summary needs: the ground truth of every step (states,
applied turn rates), how many neighbours each robot was shown, message counts, and the command
latencies measured by the controllers and by the recorder (odometry received to the robot's next
``cmd_vel`` received: the whole tracker-controller loop). In a camera launch also what each
robot's camera saw and which of it held another robot's detection (the camera node's
:data:`~circform.ros.camera_node.IDENTITIES_TOPIC`: the launch's ``Trajectory.seen`` and
``Trajectory.mislabeled``), and every robot's detections go into the recording.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from circform.ros import topic
from circform.ros.camera_node import IDENTITIES_TOPIC
from circform.ros.fleet_sim import APPLIED_TOPIC, CONTACTS_TOPIC, STATS_TOPIC
from circform.ros.messages import message_definition, pose_xyt, type_name

RECORDING_CHUNK_BYTES = 256 * 1024
"""MCAP chunk size of the recording. Small chunks, and a flush every second by the launcher,
bound what a SIGKILL loses: the file stays readable up to its last complete chunk
(:func:`circform.ros.recording.read_messages`)."""

RECORDED_TOPIC = "/circform_recorder/recorded"
"""``rosgraph_msgs/Clock``: the newest step the recorder holds every robot's odometry of (the
fleet simulator's ``recorder_topic``: it does not run ahead of the recorder)."""

RECORDER_DEPTH = 100_000
"""History of each recorder subscription: the recorder may fall behind a fast simulation (rclpy
costs about a millisecond per message) but must not lose messages; it catches up at the end."""


@dataclass
class RunRecord:
    """Ground truth and statistics of a run, keyed by the odometry stamps (nanoseconds)."""

    n: int
    by_stamp: bool = True
    """True: a step is the set of odometry messages with one stamp (simulation)."""
    states: dict[int, np.ndarray] = field(default_factory=dict)
    applied_omega: dict[int, np.ndarray] = field(default_factory=dict)
    applied_v: dict[int, np.ndarray] = field(default_factory=dict)
    visible: dict[int, np.ndarray] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    cmd_counts: dict[int, int] = field(default_factory=dict)
    controller_stats: dict[int, list[float]] = field(default_factory=dict)
    fleet_stats: list[float] = field(default_factory=list)
    loop_latency_s: list[float] = field(default_factory=list)
    commanded_v: dict[int, np.ndarray] = field(default_factory=dict)
    """Stamp (ns) -> forward speed each robot was commanded from then on (/fleet_sim/applied)."""
    contact_rows: list[tuple[float, int, int, float]] = field(default_factory=list)
    """``(t, i, j, impulse)`` of every robot-robot contact the fleet simulator reported."""
    slot_flags: dict[int, np.ndarray] = field(default_factory=dict)
    """Stamp (ns) -> ``(N, K)`` flags of the camera's neighbour slots at that step
    (:func:`circform.ros.camera_node.decode_slot_record`): unseen, seen, seen and mislabelled."""
    identities: bool = False
    """Whether the camera claims identities it can get wrong (marker IDs, association)."""
    refused: list[str] = field(default_factory=list)
    """Why each refused camera record was refused (a message that broke the encoding)."""
    pending_odom_wall: dict[int, float] = field(default_factory=dict)
    wall_start: float = field(default_factory=time.monotonic)

    latest: np.ndarray | None = None
    latest_omega: np.ndarray | None = None
    latest_v: np.ndarray | None = None

    first_step: tuple[int, float] | None = None
    """``(stamp_ns, wall)`` of the first odometry after the start (simulated time > 0)."""
    last_step: tuple[int, float] | None = None

    def add_odom(
        self, i: int, stamp_ns: int, xyt: np.ndarray, omega: float, wall: float, v: float = np.nan
    ) -> None:
        """Robot ``i``'s odometry: pose ``xyt``, reported forward speed ``v`` and turn rate."""
        self.pending_odom_wall.setdefault(i, wall)
        if stamp_ns > 0 or not self.by_stamp:
            self.first_step = self.first_step or (stamp_ns, wall)
            self.last_step = (stamp_ns, wall)
        if not self.by_stamp:
            if self.latest is None:
                self.latest, self.latest_omega = np.full((self.n, 3), np.nan), np.zeros(self.n)
                self.latest_v = np.full(self.n, np.nan)
            self.latest[i], self.latest_omega[i], self.latest_v[i] = xyt, omega, v
            return
        row = self.states.setdefault(stamp_ns, np.full((self.n, 3), np.nan))
        row[i] = xyt
        self.applied_omega.setdefault(stamp_ns, np.full(self.n, np.nan))[i] = omega
        self.applied_v.setdefault(stamp_ns, np.full(self.n, np.nan))[i] = v

    def snapshot(self, t_ns: int) -> None:
        """Take the latest odometry of every robot as the step at ``t_ns`` (real robots)."""
        if self.latest is not None and np.all(np.isfinite(self.latest)):
            self.states[t_ns] = self.latest.copy()
            self.applied_omega[t_ns] = self.latest_omega.copy()
            self.applied_v[t_ns] = self.latest_v.copy()

    def running(self) -> tuple[float, float]:
        """``(simulated, wall)`` seconds between the first and the last step after the start."""
        if self.first_step is None or self.last_step is None:
            return 0.0, 0.0
        return (
            1e-9 * (self.last_step[0] - self.first_step[0]),
            self.last_step[1] - self.first_step[1],
        )

    def add_cmd(self, i: int, wall: float) -> None:
        sent = self.pending_odom_wall.pop(i, None)
        if sent is not None:
            self.loop_latency_s.append(wall - sent)

    def add_contacts(self, flat: list[float]) -> None:
        """A step's contacts from ``/fleet_sim/contacts``: flat ``[t, i, j, impulse, ...]``."""
        for k in range(0, len(flat) - 3, 4):
            t, i, j, impulse = flat[k : k + 4]
            self.contact_rows.append((float(t), int(i), int(j), float(impulse)))

    def contacts(self, t_end: float) -> np.ndarray:
        """The contacts up to ``t_end`` (s) as ``Trajectory.contacts`` rows (trial 0), in time
        order (:data:`circform.plants.CONTACT_DTYPE`)."""
        from circform.plants import CONTACT_DTYPE

        rows = sorted(r for r in self.contact_rows if r[0] <= t_end + 1e-9)
        out = np.zeros(len(rows), dtype=CONTACT_DTYPE)  # trial 0
        for k, name in enumerate(("t", "i", "j", "impulse")):
            out[name] = [r[k] for r in rows]
        return out

    def add_tracked(self, i: int, stamp_ns: int, n_visible: int) -> None:
        self.visible.setdefault(stamp_ns, np.zeros(self.n, dtype=np.int64))[i] = n_visible

    def add_slots(self, data: list[float]) -> None:
        """The camera's record of one image set (:data:`~circform.ros.camera_node.
        IDENTITIES_TOPIC`); also each robot's neighbour count of that step (a camera launch
        has no tracker whose ``tracked`` would give it). A record that breaks the encoding is
        refused and said (:attr:`refused`), never read as slots that were not seen."""
        from circform.ros.camera_node import decode_slot_record

        try:
            stamp, flags, identities = decode_slot_record(data, self.n)
        except ValueError as exc:
            self.refused.append(str(exc))
            return
        self.slot_flags[stamp] = flags
        self.identities = self.identities or identities
        self.visible[stamp] = (flags > 0).sum(axis=1).astype(np.int64)

    def slots_due(self) -> bool:
        """Whether the newest complete step has no camera record yet (a camera launch, once the
        camera has sent its first): the launcher's drain waits for it while the camera runs."""
        if not self.slot_flags:
            return False
        stamps = self.complete_stamps(after=max(self.slot_flags))
        return bool(stamps)

    def slot_records(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """``(seen, mislabeled)`` of the complete steps (as :meth:`samples`), bit-packed
        ``(T, N, ceil(K/8))`` as ``Trajectory.seen`` and ``Trajectory.mislabeled`` of one trial:
        ``(None, None)`` without a camera record, ``mislabeled`` None for a camera that claims
        no identity it could get wrong. A step whose record did not reach the recorder (the
        run stopped before it came) counts as nothing seen."""
        if not self.slot_flags:
            return None, None
        shape = next(iter(self.slot_flags.values())).shape
        stamps = self.complete_stamps()
        none = np.zeros(shape, dtype=np.int8)
        flags = np.stack([self.slot_flags.get(s, none) for s in stamps]) if stamps else None
        if flags is None:
            flags = np.zeros((0, *shape), dtype=np.int8)
        seen = np.packbits(flags > 0, axis=-1)
        if not self.identities:
            return seen, None
        from circform.ros.camera_node import SLOT_MISLABELED

        return seen, np.packbits(flags == SLOT_MISLABELED, axis=-1)

    def count(self, kind: str, log_time_ns: int) -> None:
        """Count a message; the start-up re-sends of the initial state (time 0) do not count."""
        if log_time_ns > 0:
            self.counts[kind] = self.counts.get(kind, 0) + 1

    def complete_stamps(self, after: int | None = None) -> list[int]:
        """Stamps (ns) of the steps with every robot's pose, in order (only those later than
        ``after``, when given)."""
        later = self.states if after is None else (s for s in self.states if s > after)
        return sorted(s for s in later if np.all(np.isfinite(self.states[s])))

    def add_commanded(self, flat: list[float]) -> None:
        """``/fleet_sim/applied``: ``[t, v_0, ..., v_{N-1}]``."""
        if len(flat) == self.n + 1:
            self.commanded_v[int(round(flat[0] * 1e9))] = np.asarray(flat[1:], dtype=float)

    def speeds(self) -> np.ndarray:
        """``(T, N)`` forward speed applied from each complete step on (as :meth:`samples`).

        The speed the fleet simulator commanded (``/fleet_sim/applied``) where it reported it,
        else the speed the odometry reported (real robots).
        """
        stamps = self.complete_stamps()
        if not stamps:
            return np.zeros((0, self.n))
        nan = np.full(self.n, np.nan)
        if self.commanded_v:
            return np.stack([self.commanded_v.get(s, nan) for s in stamps])
        reported = np.stack([self.applied_v.get(s, nan) for s in stamps])
        return np.concatenate([reported[1:], reported[-1:]]) if len(stamps) > 1 else reported

    def samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``t (T,)``, ``x (T, N, 3)``, ``omega (T, N)``, ``n_visible (T, N)`` of complete steps.

        ``omega[k]`` is the turn rate applied from sample ``k`` on (what the odometry of the next
        step reports); the last sample repeats the one before.
        """
        stamps = self.complete_stamps()
        if not stamps:
            empty = np.zeros((0, self.n))
            return np.zeros(0), np.zeros((0, self.n, 3)), empty, empty.astype(np.int64)
        t = np.array(stamps, dtype=float) * 1e-9
        x = np.stack([self.states[s] for s in stamps])
        reported = np.stack([self.applied_omega[s] for s in stamps])
        omega = np.concatenate([reported[1:], reported[-1:]]) if len(stamps) > 1 else reported
        zero = np.zeros(self.n, dtype=np.int64)
        vis = np.stack([self.visible.get(s, zero) for s in stamps])
        return t, x, np.nan_to_num(omega), vis


def make_recorder(
    robots: list[str],
    path: Path,
    *,
    use_sim_time: bool,
    context: Any = None,
    scene: Any = None,
    camera: bool = False,
):
    """A node recording ``/clock`` and every robot's topics to ``path`` (after ``rclpy.init``).

    ``camera``: the launch runs the camera node; its record of each image set
    (:data:`~circform.ros.camera_node.IDENTITIES_TOPIC`) and every robot's ``detections`` are
    recorded too.

    Without ``use_sim_time`` (real robots) the steps are snapshots of the latest odometry of every
    robot, taken by the caller with ``record.snapshot(t_ns)``.

    ``scene``: a :class:`~circform.scene.SceneBuilder`; the recorder then also writes the scene
    (``/scene``, ``/tf``, ``/metrics/*``, see :mod:`circform.scene.ros`) of every complete step,
    stamped with the step's time, as the recording goes: a simulated step when its last
    odometry arrives (0.6 ms of CPU a step for 5 robots, spread over the run: no pause that
    would stall the fleet), a snapshot of real robots at the next ``flush()``, anything left at
    ``close()``.
    A flush closes the chunk, so a recording killed by SIGKILL keeps its scene up to its last
    complete chunk.

    Returns ``(node, record)``; call ``node.close()`` to finish the MCAP file.
    """
    from geometry_msgs.msg import PoseArray, Twist, TwistStamped
    from mcap.writer import Writer
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    class Recorder(Node):
        def __init__(self) -> None:
            super().__init__(
                "circform_recorder",
                context=context,
                parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, use_sim_time)],
            )
            self.record = RunRecord(len(robots), by_stamp=use_sim_time)
            self.file = open(path, "wb")
            self.writer = Writer(self.file, chunk_size=RECORDING_CHUNK_BYTES)
            self.writer.start(profile="ros2", library="circform")
            self.scene = attach_scene(self.writer, scene)
            self.schemas: dict[str, int] = {}
            self.recorded_pub = self.create_publisher(Clock, RECORDED_TOPIC, QoSProfile(depth=10))
            qos = QoSProfile(depth=RECORDER_DEPTH)
            self.watch("/clock", Clock, None, qos)
            self.watch(STATS_TOPIC, Float64MultiArray, self.on_fleet_stats, qos)
            self.watch(CONTACTS_TOPIC, Float64MultiArray, self.on_contacts, qos)
            self.watch(APPLIED_TOPIC, Float64MultiArray, self.on_applied, qos)
            for i, robot in enumerate(robots):
                self.watch(topic(robot, "odom"), Odometry, lambda m, i=i: self.on_odom(i, m), qos)
                self.watch(topic(robot, "cmd_vel"), Twist, lambda m, i=i: self.on_cmd(i, m), qos)
                self.watch(
                    topic(robot, "tracked"), PoseArray, lambda m, i=i: self.on_tracked(i, m), qos
                )
                self.watch(topic(robot, "cmd_vel_stamped"), TwistStamped, None, qos)
                self.watch(
                    topic(robot, "controller_stats"),
                    Float64MultiArray,
                    lambda m, i=i: self.on_ctrl_stats(i, m),
                    qos,
                )
                if camera:
                    self.watch(topic(robot, "detections"), PoseArray, None, qos)
            if camera:
                self.watch(IDENTITIES_TOPIC, Float64MultiArray, self.on_identities, qos)

        def watch(self, name: str, msg_type: Any, handler: Any, qos: Any) -> None:
            schema_name = type_name(msg_type)
            if schema_name not in self.schemas:
                text = message_definition(schema_name).encode()
                self.schemas[schema_name] = self.writer.register_schema(
                    schema_name, "ros2msg", text
                )
            channel = self.writer.register_channel(name, "cdr", self.schemas[schema_name])
            kind = name.rsplit("/", 1)[-1]

            def on_raw(data: bytes) -> None:
                now = self.get_clock().now().nanoseconds
                self.writer.add_message(channel, log_time=now, data=data, publish_time=now)
                self.record.count(kind, now)
                if handler is not None:
                    handler(deserialize_message(data, msg_type))

            self.create_subscription(msg_type, name, on_raw, qos, raw=True)

        def on_odom(self, i: int, msg: Any) -> None:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            xyt = pose_xyt(msg.pose.pose)
            twist = msg.twist.twist
            self.record.add_odom(i, stamp, xyt, twist.angular.z, time.monotonic(), v=twist.linear.x)
            row = self.record.states.get(stamp)
            if row is not None and np.all(np.isfinite(row)):  # every robot of this step is in
                done = Clock()
                done.clock.sec, done.clock.nanosec = divmod(stamp, 1_000_000_000)
                self.recorded_pub.publish(done)
                if self.scene is not None:  # its frame now: no backlog to draw at a flush
                    self.scene.write(stamp, row)

        def on_cmd(self, i: int, msg: Any) -> None:
            self.record.add_cmd(i, time.monotonic())
            if self.get_clock().now().nanoseconds > 0:
                self.record.cmd_counts[i] = self.record.cmd_counts.get(i, 0) + 1

        def on_tracked(self, i: int, msg: Any) -> None:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            seen = sum(1 for p in msg.poses[1:] if np.isfinite(p.position.x))
            self.record.add_tracked(i, stamp, seen)

        def on_ctrl_stats(self, i: int, msg: Any) -> None:
            self.record.controller_stats[i] = list(msg.data)

        def on_identities(self, msg: Any) -> None:
            self.record.add_slots(list(msg.data))

        def on_applied(self, msg: Any) -> None:
            self.record.add_commanded(list(msg.data))

        def on_contacts(self, msg: Any) -> None:
            self.record.add_contacts(list(msg.data))

        def on_fleet_stats(self, msg: Any) -> None:
            self.record.fleet_stats = list(msg.data)

        def flush(self) -> None:
            """Write the scene of the steps completed since the last flush, close the chunk in
            progress and hand it to the OS (survives a SIGKILL)."""
            if not self.file.closed:
                write_recorded_scene(self.scene, self.record)
                self.writer.flush()

        def close(self) -> None:
            if self.file.closed:
                return
            write_recorded_scene(self.scene, self.record)
            self.writer.finish()
            self.file.close()

    node = Recorder()
    return node, node.record


def attach_scene(writer: Any, scene: Any) -> Any:
    """A :class:`~circform.scene.ros.RosSceneWriter` on the recorder's MCAP writer (or None)."""
    if scene is None:
        return None
    from circform.scene.ros import RosSceneWriter

    return RosSceneWriter(writer, scene)


def write_recorded_scene(scene: Any, record: RunRecord) -> int:
    """The scene of every complete step of ``record`` not written yet, in time order (simulated
    steps, or the snapshots of real robots); returns how many frames the scene holds (0 without
    a scene). Called at every flush and at close."""
    if scene is None:
        return 0
    for stamp in record.complete_stamps(after=scene.last_ns):
        scene.write(stamp, record.states[stamp])
    return scene.frames
