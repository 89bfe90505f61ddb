"""ROS 2 runtime: thin rclpy nodes around circform's shared law (extra ``circform[ros]``).

The paper's Section V stack as ROS 2 processes (every topic name is absolute):

| topic | type | publisher -> subscriber |
|---|---|---|
| ``/clock`` | ``rosgraph_msgs/Clock`` | fleet sim -> every node (``use_sim_time``) |
| ``/<robot>/odom`` | ``nav_msgs/Odometry`` | fleet sim (or a real robot) -> tracker, recorder |
| ``/<robot>/tracked`` | ``geometry_msgs/PoseArray`` | tracker -> that robot's controller only |
| ``/<robot>/cmd_vel`` | ``geometry_msgs/Twist`` | controller -> fleet sim (or a real robot) |
| ``/<robot>/cmd_vel_stamped`` | ``geometry_msgs/TwistStamped`` | controller -> fleet sim |
| ``/<robot>/controller_stats`` | ``std_msgs/Float64MultiArray`` | controller -> recorder |
| ``/circform/measured`` | ``rosgraph_msgs/Clock`` | tracker or camera -> fleet sim |

``tracked`` is the tracking system's view handed to one robot (the paper hides the global state
and gives each robot "the current state of the robot as well as the positions of each robot's set
of neighbors"): ``header.stamp`` is the time of the ground truth it was made from, ``poses[0]`` is
the robot's own pose (position and yaw) and ``poses[1 + k]`` the position of the ``k``-th name of
the robot's neighbour list, in the order of the graph's neighbour table. A neighbour the tracker
does not currently see has NaN coordinates. ``controller_stats`` holds
``[commands, mean_latency_s, max_latency_s, stops]`` (see :mod:`circform.ros.control`).
``cmd_vel_stamped`` is the same command as ``cmd_vel``, stamped with the measurement it answers
(the node's time for a stop); the fleet simulator uses it to step in lock-step with the
controllers, a real robot ignores it. A controller sends it only once it has had a measurement
(before that only ``cmd_vel`` stops), so that a robot's first ``cmd_vel_stamped`` answers the
initial state. ``/circform/measured`` (:data:`MEASURED_TOPIC`) is the newest odometry stamp whose
measurements the tracker or camera node has published to every robot: the fleet simulator waits
for it too, so that lock-step includes the node between it and the controllers.

Nothing here imports rclpy at import time; the nodes call :func:`require_ros` first.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from circform.errors import MissingExtraError

PUBLISH_DEPTH = 1000
"""History of every node's publishers. The recorder subscribes reliably and may fall behind on a
loaded machine; a publisher keeping only the last 10 messages would drop the older ones for it
(KEEP_LAST), leaving holes in the recording and the trajectory. Subscriptions of the nodes keep
a depth of 10 (a node that fell behind works on fresh data, not a backlog)."""

MEASUREMENT_DEPTH = 10
"""History of the subscriptions to measurements (the tracker's and camera's odometry, the
controllers' ``tracked`` and ``detections``): :func:`measurement_qos`."""


def measurement_qos():
    """QoS of a subscription to measurements: best effort, the last :data:`MEASUREMENT_DEPTH`.

    A node that consumes measurements wants the newest, not a backlog (the ROS convention for
    sensor data). A reliable subscriber that stopped (SIGSTOP, a debugger, a long GC pause) and
    resumes is made to wait for the messages it missed: the publisher re-sends the gap only when
    its next heartbeat comes (Fast DDS: every 3 s), and the subscriber delivers nothing newer
    before the gap is filled, so a resumed tracker fed its controllers stale data for 3 s, 6 s,
    ... and the robots stood still that long (to the end of a short run). Best effort has no
    gap to fill: the first message after the resume is delivered. In lock-step nothing is lost
    on one host (every publisher waits for the answers of a step before the next one); the
    recorder, which must have every message, subscribes reliably.
    """
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=MEASUREMENT_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)


MEASURED_TOPIC = "/circform/measured"
"""``rosgraph_msgs/Clock``: the newest ground-truth stamp whose measurements (``tracked`` or
``detections``) the tracker or the camera node has published to every robot."""


def measured_publisher(node: Any) -> Callable[[int], None]:
    """For a tracker or camera node: ``done(stamp_ns)`` publishes on :data:`MEASURED_TOPIC`
    that every robot's measurement of ``stamp_ns`` is out (call it after publishing them)."""
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock

    pub = node.create_publisher(Clock, MEASURED_TOPIC, QoSProfile(depth=PUBLISH_DEPTH))

    def done(stamp_ns: int) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        pub.publish(msg)

    return done


ROBOT_PREFIX = "robot"
"""Robots of a config are named ``robot0 .. robot{N-1}``."""


def robot_names(n: int) -> list[str]:
    """The names of ``n`` robots: ``["robot0", "robot1", ...]``."""
    return [f"{ROBOT_PREFIX}{i}" for i in range(n)]


def topic(robot: str, name: str) -> str:
    """The absolute topic ``/<robot>/<name>``."""
    return f"/{robot}/{name}"


def require_ros(feature: str = "the ROS 2 runtime") -> None:
    """Raise :class:`~circform.errors.MissingExtraError` unless rclpy and the messages import."""
    try:
        import geometry_msgs.msg  # noqa: F401
        import nav_msgs.msg  # noqa: F401
        import rclpy  # noqa: F401
    except ImportError:
        raise MissingExtraError(feature, "ros") from None
