"""The scene in a ROS 2 recording: ``visualization_msgs/MarkerArray``, ``tf2_msgs/TFMessage``
and ``std_msgs/Float64`` metrics, CDR-encoded with ``ros2msg`` schemas, as ``ros2 bag`` stores
them (so the recording stays a plain ROS 2 bag and Foxglove's 3D and Plot panels read it).

- ``/scene`` (``visualization_msgs/MarkerArray``): the markers below, frame ``world``;
- ``/tf`` (``tf2_msgs/TFMessage``): ``world -> robot{i}``;
- ``/metrics/<name>`` (``std_msgs/Float64``): ``order_parameter``, ``center_spread_m``,
  ``potential_energy``.

Marker namespaces (id = robot index unless said): ``robots`` (cylinder), ``headings`` (arrow),
``labels`` (text), ``trails`` (line strip), ``edges`` (id 0 graph edges, id 1 visible edges,
id 2 the seen slots that held another robot's detection, red, for a camera that can get an
identity wrong),
``design_circle`` (id 0 the circle, id 1 the circle centres and their mean). A marker with nothing
to draw is sent as DELETE. tf2_msgs has no wheel: its one-line definition is written here. The
messages are serialized by :mod:`circform.scene.cdr` (the generic Python CDR encoder of
mcap-ros2-support takes about 20 ms per MarkerArray, too slow beside a running fleet).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from circform.ros.messages import SEPARATOR, message_definition, yaw_quaternion
from circform.scene import palette
from circform.scene.cdr import CdrWriter
from circform.scene.model import METRIC_NAMES, ROOT_FRAME, SceneBuilder, SceneFrame, robot_frame

SCENE_TOPIC = "/scene"
TF_TOPIC = "/tf"
METRICS_PREFIX = "/metrics/"

MARKER_ARRAY = "visualization_msgs/MarkerArray"
TF_MESSAGE = "tf2_msgs/TFMessage"
FLOAT64 = "std_msgs/Float64"

ARROW, CYLINDER, LINE_STRIP, LINE_LIST, SPHERE_LIST, TEXT_VIEW_FACING = 0, 3, 4, 5, 7, 9
ADD, DELETE = 0, 2


def tf_message_definition() -> str:
    """``tf2_msgs/msg/TFMessage`` with its dependencies (the package ships no wheel)."""
    main = "geometry_msgs/TransformStamped[] transforms\n"
    dep = message_definition("geometry_msgs/TransformStamped")
    return f"{main}{SEPARATOR}\nMSG: geometry_msgs/TransformStamped\n{dep}"


def definitions() -> dict[str, str]:
    """``ros2msg`` definitions of the scene's message types."""
    return {
        MARKER_ARRAY: message_definition(MARKER_ARRAY),
        TF_MESSAGE: tf_message_definition(),
        FLOAT64: message_definition(FLOAT64),
    }


def _header(w: CdrWriter, stamp_ns: int, frame_id: str = ROOT_FRAME) -> None:
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    w.int32(sec)
    w.uint32(nanosec)
    w.string(frame_id)


def _pose(w: CdrWriter, x: float, y: float, z: float = 0.0, yaw: float = 0.0) -> None:
    w.float64s(float(x), float(y), float(z), *yaw_quaternion(float(yaw)))


@dataclass
class Marker:
    """One ``visualization_msgs/Marker`` of the scene (the fields the scene sets)."""

    ns: str
    id: int
    type: int
    pose: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    """``(x, y, z, yaw)``."""
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    color: tuple[float, float, float, float] = palette.EDGE
    points: np.ndarray | None = None
    """``(K, 3)`` for lists and strips."""
    colors: np.ndarray | None = None
    """``(K, 4)`` per-point RGBA."""
    text: str = ""

    @property
    def action(self) -> int:
        """DELETE when a line has fewer than two points (nothing to draw), else ADD."""
        return DELETE if self.points is not None and len(self.points) < 2 else ADD

    def write(self, w: CdrWriter, stamp_ns: int) -> None:
        _header(w, stamp_ns)
        w.string(self.ns)
        w.int32(self.id)
        w.int32(self.type)
        w.int32(self.action)
        _pose(w, *self.pose)
        w.float64s(*self.scale)
        w.float32s(*self.color)
        w.int32(0)  # lifetime: 0 = until replaced
        w.uint32(0)
        w.boolean(False)  # frame_locked
        empty = np.zeros((0, 3))
        w.rows(self.points if self.action == ADD and self.points is not None else empty, "<f8")
        colors = self.colors if self.colors is not None and self.action == ADD else np.zeros((0, 4))
        w.rows(colors, "<f4")
        w.raw(_marker_tail(self.text), align=4)  # 4-aligned: after a uint32 or float32 rows


@functools.lru_cache(maxsize=256)
def _marker_tail(text: str) -> bytes:
    """The fields of a Marker after ``colors`` (all empty but ``text``), from a 4-aligned offset:
    only 4-byte items and strings, so the bytes do not depend on where the marker sits."""
    w = CdrWriter()
    w.string("")  # texture_resource
    _header(w, 0, "")  # texture: sensor_msgs/CompressedImage, empty
    w.string("")
    w.uint32(0)
    w.rows(np.zeros((0, 2)), "<f4")  # uv_coordinates
    w.string(text)
    w.string("")  # mesh_resource
    w.string("")  # mesh_file: filename, data
    w.uint32(0)
    w.boolean(False)  # mesh_use_embedded_materials
    return bytes(w.buffer)


def _xyz(xy: np.ndarray, z: float) -> np.ndarray:
    return np.column_stack([xy, np.full(len(xy), z)])


def scene_markers(frame: SceneFrame) -> list[Marker]:
    """The markers of a frame (namespaces in the module docstring)."""
    r = frame.body_radius
    out: list[Marker] = []
    for i, (px, py, th) in enumerate(frame.poses):
        color = palette.robot_rgba(i)
        out.append(Marker("robots", i, CYLINDER, (px, py, 0.5 * r, th), (2 * r, 2 * r, r), color))
        out.append(
            Marker("headings", i, ARROW, (px, py, r, th), (2.3 * r, 0.3 * r, 0.3 * r), color)
        )
        out.append(
            Marker(
                "labels", i, TEXT_VIEW_FACING, (px, py, 2.5 * r, 0.0), (1.0, 1.0, 1.5 * r),
                palette.TEXT, text=str(i),
            )
        )  # fmt: skip
        out.append(
            Marker(
                "trails", i, LINE_STRIP, scale=(0.25 * r, 1.0, 1.0),
                color=palette.robot_rgba(i, 0.7), points=_xyz(frame.trails[i], 0.0),
            )
        )  # fmt: skip
    xy = frame.poses[:, :2]
    out.append(
        Marker(
            "edges", 0, LINE_LIST, scale=(0.1 * r, 1.0, 1.0),
            points=_xyz(xy[frame.edges.ravel()], 0.02),
        )
    )  # fmt: skip
    if frame.visible is not None:
        seers = frame.visible[:, [0, 0]].ravel()  # a line's two ends take the seer's colour
        out.append(
            Marker(
                "edges", 1, LINE_LIST, scale=(0.2 * r, 1.0, 1.0),
                points=_xyz(xy[frame.visible.ravel()], 0.04),
                colors=np.array([palette.robot_rgba(int(i), 0.8) for i in seers]).reshape(-1, 4),
            )
        )  # fmt: skip
    if frame.mislabeled is not None:  # identity errors, in red (DELETE when there are none)
        out.append(
            Marker(
                "edges", 2, LINE_LIST, scale=(0.35 * r, 1.0, 1.0), color=palette.MISLABEL,
                points=_xyz(xy[frame.mislabeled.ravel()], 0.06),
            )
        )  # fmt: skip
    circle = frame.circle_points()
    out.append(
        Marker(
            "design_circle", 0, LINE_STRIP, scale=(0.15 * r, 1.0, 1.0), color=palette.DESIGN,
            points=_xyz(np.vstack([circle, circle[:1]]), 0.0),
        )
    )  # fmt: skip
    centres = np.vstack([frame.centers, frame.design_center])
    colors = [palette.robot_rgba(i, 0.8) for i in range(frame.n)] + [palette.DESIGN]
    out.append(
        Marker(
            "design_circle", 1, SPHERE_LIST, scale=(0.5 * r, 0.5 * r, 0.5 * r),
            color=palette.DESIGN, points=_xyz(centres, 0.0), colors=np.array(colors),
        )
    )  # fmt: skip
    return out


def encode_markers(frame: SceneFrame) -> bytes:
    """The CDR ``visualization_msgs/MarkerArray`` of a frame."""
    markers = scene_markers(frame)
    w = CdrWriter()
    w.uint32(len(markers))
    for marker in markers:
        marker.write(w, frame.stamp_ns)
    return w.message()


def encode_transforms(frame: SceneFrame) -> bytes:
    """The CDR ``tf2_msgs/TFMessage`` ``world -> robot{i}`` of a frame."""
    w = CdrWriter()
    w.uint32(frame.n)
    for i, (px, py, th) in enumerate(frame.poses):
        _header(w, frame.stamp_ns)
        w.string(robot_frame(i))
        w.float64s(float(px), float(py), 0.0, *yaw_quaternion(float(th)))
    return w.message()


def encode_float64(value: float) -> bytes:
    """The CDR ``std_msgs/Float64``."""
    w = CdrWriter()
    w.float64s(float(value))
    return w.message()


class RosSceneWriter:
    """Writes scene frames into an open ``mcap.writer.Writer`` (ros2 profile).

    Args:
        writer: the recorder's MCAP writer (started).
        builder: frames from states.
    """

    def __init__(self, writer: Any, builder: SceneBuilder) -> None:
        self.writer = writer
        self.builder = builder
        schemas = {
            name: writer.register_schema(name, "ros2msg", text.encode())
            for name, text in definitions().items()
        }
        topics = {SCENE_TOPIC: MARKER_ARRAY, TF_TOPIC: TF_MESSAGE}
        topics |= {METRICS_PREFIX + name: FLOAT64 for name in METRIC_NAMES}
        self.channels = {
            topic: writer.register_channel(topic, "cdr", schemas[kind])
            for topic, kind in topics.items()
        }
        self.last_ns: int | None = None
        self.frames = 0

    def _add(self, topic: str, data: bytes, stamp_ns: int) -> None:
        channel = self.channels[topic]
        self.writer.add_message(channel, log_time=stamp_ns, data=data, publish_time=stamp_ns)

    def write(self, stamp_ns: int, x: np.ndarray) -> bool:
        """Write the frame of state ``x`` ``(N, 3)`` at ``stamp_ns``; False if skipped.

        Skipped: a state with a missing robot (NaN) or a stamp not after the last one written.
        """
        x = np.asarray(x, dtype=float)
        if not np.all(np.isfinite(x)):
            return False
        if self.last_ns is not None and stamp_ns <= self.last_ns:
            return False
        frame = self.builder.step(stamp_ns * 1e-9, x)
        self._add(TF_TOPIC, encode_transforms(frame), stamp_ns)
        self._add(SCENE_TOPIC, encode_markers(frame), stamp_ns)
        for name in METRIC_NAMES:
            self._add(METRICS_PREFIX + name, encode_float64(frame.metrics[name]), stamp_ns)
        self.last_ns = stamp_ns
        self.frames += 1
        return True


def scene_builder_for_config(cfg: Any) -> SceneBuilder:
    """The scene builder of a :class:`~circform.config.RunConfig` (what the ROS launch runs)."""
    from circform.sim import run_description

    kw = cfg.simulate_kwargs()
    description = run_description(
        kw["graph"], kw["law"], kw["sensor"], kw["actuator"], kw["config"]
    )
    description["sim"] = {"v": kw["v"]}
    return SceneBuilder.from_description(description)


__all__ = [
    "RosSceneWriter",
    "definitions",
    "encode_markers",
    "encode_transforms",
    "scene_builder_for_config",
]
