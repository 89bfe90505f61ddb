"""Scene frames as Foxglove messages (``foxglove.SceneUpdate``, ``foxglove.FrameTransforms``).

The messages are the SDK's protobuf types; topics:

- ``/scene`` (``foxglove.SceneUpdate``): entity ``robot{i}`` (body, heading arrow, label) per
  robot, ``trails``, ``edges`` (graph edges; the visible ones when sensing is limited; in red
  over them the seen slots that held another robot's detection, for a camera that can get an
  identity wrong),
  ``design_circle`` (the circle, the robots' circle centres and their mean);
- ``/tf`` (``foxglove.FrameTransforms``): ``world -> robot{i}`` for every robot;
- ``/metrics`` (JSON, :data:`METRICS_SCHEMA`): ``t``, ``order_parameter``, ``center_spread_m``,
  ``potential_energy``.

Every message of a frame carries the frame's simulated time (``timestamp`` fields and log time).
"""

from __future__ import annotations

import math
from typing import Any

from circform.errors import MissingExtraError
from circform.scene import palette
from circform.scene.model import METRIC_NAMES, ROOT_FRAME, SceneFrame, robot_frame

SCENE_TOPIC = "/scene"
TF_TOPIC = "/tf"
METRICS_TOPIC = "/metrics"

METRICS_SCHEMA = {
    "title": "circform.Metrics",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "simulated time, s"},
        "order_parameter": {"type": "number", "description": "|p|, 0 balanced"},
        "center_spread_m": {"type": "number", "description": "largest centre offset, m"},
        "potential_energy": {"type": "number", "description": "eq. (18) summed over robots"},
    },
}


def sdk() -> Any:
    """The ``foxglove`` module, or MissingExtraError naming ``circform[foxglove]``."""
    try:
        import foxglove
        import foxglove.messages  # noqa: F401
    except ImportError:
        raise MissingExtraError("Foxglove scenes", "foxglove") from None
    return foxglove


def _stamp(frame: SceneFrame) -> Any:
    from foxglove.messages import Timestamp

    sec, nsec = divmod(frame.stamp_ns, 1_000_000_000)
    return Timestamp(sec, nsec)


def _color(rgba: tuple[float, float, float, float]) -> Any:
    from foxglove.messages import Color

    r, g, b, a = rgba
    return Color(r=r, g=g, b=b, a=a)


def _pose(x: float, y: float, z: float = 0.0, yaw: float = 0.0) -> Any:
    from foxglove.messages import Pose, Quaternion, Vector3

    return Pose(
        position=Vector3(x=float(x), y=float(y), z=float(z)),
        orientation=Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
    )


def _points(xy: Any, z: float = 0.0) -> list:
    from foxglove.messages import Point3

    return [Point3(x=float(px), y=float(py), z=z) for px, py in xy]


def _line_list(xy: Any, pairs: Any, thickness: float, z: float, **color: Any) -> Any:
    """A line list joining the robots of each pair ``(i, j)`` at height ``z``; ``color`` is
    ``color=`` (one for all) or ``colors=`` (one per point)."""
    from foxglove.messages import LinePrimitive, LinePrimitiveLineType

    return LinePrimitive(
        type=LinePrimitiveLineType.LineList,
        thickness=thickness,
        points=_points(xy[pairs.ravel()], z),
        **color,
    )


def scene_update(frame: SceneFrame) -> Any:
    """The ``foxglove.SceneUpdate`` of a frame: one entity per robot, then the shared ones.

    Entities keep their ids from frame to frame, so each update replaces the previous one.
    """
    from foxglove.messages import (
        ArrowPrimitive,
        CylinderPrimitive,
        LinePrimitive,
        LinePrimitiveLineType,
        SceneEntity,
        SceneUpdate,
        SpherePrimitive,
        TextPrimitive,
        Vector3,
    )

    stamp = _stamp(frame)
    r = frame.body_radius
    entities = []
    for i, (px, py, th) in enumerate(frame.poses):
        body = CylinderPrimitive(
            pose=_pose(px, py, 0.5 * r, th),
            size=Vector3(x=2 * r, y=2 * r, z=r),
            top_scale=1.0,
            bottom_scale=1.0,
            color=_color(palette.robot_rgba(i)),
        )
        heading = ArrowPrimitive(
            pose=_pose(px, py, r, th),
            shaft_length=1.5 * r,
            shaft_diameter=0.3 * r,
            head_length=0.8 * r,
            head_diameter=0.7 * r,
            color=_color(palette.robot_rgba(i)),
        )
        label = TextPrimitive(
            pose=_pose(px, py, 2.5 * r),
            billboard=True,
            font_size=14.0,
            scale_invariant=True,
            color=_color(palette.TEXT),
            text=str(i),
        )
        entities.append(
            SceneEntity(
                timestamp=stamp,
                frame_id=ROOT_FRAME,
                id=robot_frame(i),
                cylinders=[body],
                arrows=[heading],
                texts=[label],
            )
        )
    trails = [
        LinePrimitive(
            type=LinePrimitiveLineType.LineStrip,
            thickness=0.25 * r,
            points=_points(trail),
            color=_color(palette.robot_rgba(i, 0.7)),
        )
        for i, trail in enumerate(frame.trails)
        if len(trail) >= 2
    ]
    entities.append(SceneEntity(timestamp=stamp, frame_id=ROOT_FRAME, id="trails", lines=trails))
    xy = frame.poses[:, :2]
    edge_lines = []
    if len(frame.edges):
        edge_lines.append(_line_list(xy, frame.edges, 0.1 * r, 0.02, color=_color(palette.EDGE)))
    if frame.visible is not None and len(frame.visible):
        observers = frame.visible[:, 0]
        colors = [_color(palette.robot_rgba(int(i), 0.8)) for i in observers for _ in "ab"]
        edge_lines.append(_line_list(xy, frame.visible, 0.2 * r, 0.04, colors=colors))
    if frame.mislabeled is not None and len(frame.mislabeled):  # identity errors, in red
        red = _color(palette.MISLABEL)
        edge_lines.append(_line_list(xy, frame.mislabeled, 0.35 * r, 0.06, color=red))
    entities.append(SceneEntity(timestamp=stamp, frame_id=ROOT_FRAME, id="edges", lines=edge_lines))
    cx, cy = frame.design_center
    circle = frame.circle_points()
    centres = [
        SpherePrimitive(
            pose=_pose(c[0], c[1]),
            size=Vector3(x=0.5 * r, y=0.5 * r, z=0.5 * r),
            color=_color(palette.robot_rgba(i, 0.8)),
        )
        for i, c in enumerate(frame.centers)
    ]
    centres.append(
        SpherePrimitive(
            pose=_pose(cx, cy),
            size=Vector3(x=0.8 * r, y=0.8 * r, z=0.8 * r),
            color=_color(palette.DESIGN),
        )
    )
    entities.append(
        SceneEntity(
            timestamp=stamp,
            frame_id=ROOT_FRAME,
            id="design_circle",
            lines=[
                LinePrimitive(
                    type=LinePrimitiveLineType.LineLoop,
                    thickness=0.15 * r,
                    points=_points(circle),
                    color=_color(palette.DESIGN),
                )
            ],
            spheres=centres,
        )
    )
    return SceneUpdate(entities=entities)


def frame_transforms(frame: SceneFrame) -> Any:
    """The ``foxglove.FrameTransforms`` ``world -> robot{i}`` of a frame."""
    from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Vector3

    stamp = _stamp(frame)
    return FrameTransforms(
        transforms=[
            FrameTransform(
                timestamp=stamp,
                parent_frame_id=ROOT_FRAME,
                child_frame_id=robot_frame(i),
                translation=Vector3(x=float(px), y=float(py), z=0.0),
                rotation=Quaternion(x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2)),
            )
            for i, (px, py, th) in enumerate(frame.poses)
        ]
    )


def metrics_message(frame: SceneFrame) -> dict[str, float]:
    """The ``/metrics`` JSON message of a frame."""
    return {"t": frame.t, **{name: frame.metrics[name] for name in METRIC_NAMES}}


class SceneChannels:
    """The three channels of a scene on one SDK context (an MCAP file or a live server)."""

    def __init__(self, context: Any) -> None:
        foxglove = sdk()
        from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel

        self.scene = SceneUpdateChannel(SCENE_TOPIC, context=context)
        self.tf = FrameTransformsChannel(TF_TOPIC, context=context)
        self.metrics = foxglove.Channel(METRICS_TOPIC, schema=METRICS_SCHEMA, context=context)

    def log(self, frame: SceneFrame, *, log_time: int | None = None) -> None:
        """Log one frame on every channel at ``log_time`` ns (default: its simulated time)."""
        when = frame.stamp_ns if log_time is None else log_time
        self.tf.log(frame_transforms(frame), log_time=when)
        self.scene.log(scene_update(frame), log_time=when)
        self.metrics.log(metrics_message(frame), log_time=when)

    def close(self) -> None:
        for channel in (self.scene, self.tf, self.metrics):
            channel.close()
