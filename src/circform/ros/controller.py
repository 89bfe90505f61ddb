"""``circform-controller``: one robot's bearing-only controller as a ROS 2 node.

Subscribes ``/<robot>/tracked`` (its own pose and its neighbours' positions, see
:mod:`circform.ros`), publishes ``geometry_msgs/Twist`` on ``/<robot>/cmd_vel``: one command per
control tick of measurement time (the same command also as ``geometry_msgs/TwistStamped`` on
``/<robot>/cmd_vel_stamped``, stamped with the measurement it answers: the simulator's lock-step
handshake),
computed by eq. (17) or (21) through :class:`circform.ros.control.ControllerCore`, and a stop
at every control period while the measurements are stale (before the first measurement on
``cmd_vel`` only: the first ``cmd_vel_stamped`` answers a measurement). It never subscribes to
another robot's ground truth.

Parameters (``--ros-args -p name:=value`` or ``--params-file FILE``): see :data:`PARAMETERS`.
"""

from __future__ import annotations

import math
import time

import numpy as np

from circform.errors import ConfigError
from circform.ros import PUBLISH_DEPTH, measurement_qos, require_ros, topic
from circform.ros.camera_node import decode_detections
from circform.ros.control import ControllerCore, make_settings
from circform.ros.messages import pose_xyt, stamp_seconds
from circform.ros.params import REQUIRED, declare, run_node

PARAMETERS = {
    "robot": ("str", REQUIRED),
    "neighbors": ("str_list", REQUIRED),
    "law": ("str", "bearing_avoidance"),
    "law_params": ("str", "{}"),
    "omega0": ("float", 0.2),
    "kappa": ("float", 0.08),
    "kappa_s": ("float", 0.05),
    "d0": ("float", 1.0),
    "v": ("float", 0.2),
    "omega_max": ("float", math.inf),
    "v_max": ("float", math.inf),
    "control_rate": ("float", 10.0),
    "stale_timeout": ("float", 0.5),
    "stats_period": ("float", 1.0),
    "input": ("str", "tracked"),
}
"""name -> (kind, default). ``law`` is a kind of :data:`circform.laws.LAWS` (``bearing_only``
(17), ``bearing_avoidance`` (21)) or a ``"package.module:Class"``, given the parameters among
``omega0, kappa, kappa_s, d0`` its constructor takes, and ``law_params`` (a JSON object of
further parameters for a law of your own);
``control_rate`` in Hz, ``stale_timeout`` and ``stats_period`` in seconds of the node's clock;
``input`` is ``"tracked"`` (the tracker's poses) or ``"detections"`` (a camera's bearings on
``/<robot>/detections``, :mod:`circform.ros.camera_node`)."""

INPUTS = ("tracked", "detections")


def make_node():
    """Build the controller node (after ``rclpy.init``); raises ConfigError for bad parameters."""
    require_ros("circform-controller")
    from geometry_msgs.msg import PoseArray, Twist, TwistStamped
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from std_msgs.msg import Float64MultiArray

    class Controller(Node):
        def __init__(self) -> None:
            super().__init__("circform_controller")
            self.core = ControllerCore(make_settings(declare(self, PARAMETERS)))
            self.last_cmd: Twist | None = None
            s = self.core.settings
            qos = measurement_qos()  # the newest measurement, never a backlog
            pub_qos = QoSProfile(depth=PUBLISH_DEPTH)
            self.cmd_pub = self.create_publisher(Twist, topic(s.robot, "cmd_vel"), pub_qos)
            self.stamped_pub = self.create_publisher(
                TwistStamped, topic(s.robot, "cmd_vel_stamped"), pub_qos
            )
            self.stats_pub = self.create_publisher(
                Float64MultiArray, topic(s.robot, "controller_stats"), pub_qos
            )
            source = self.get_parameter("input").value
            if source not in INPUTS:
                raise ConfigError("input", source, f"allowed: {', '.join(INPUTS)}")
            if source == "detections":
                self.create_subscription(
                    PoseArray, topic(s.robot, "detections"), self.on_detections, qos
                )
            else:
                self.create_subscription(PoseArray, topic(s.robot, "tracked"), self.on_tracked, qos)
            self.create_timer(s.control_period_s, self.on_watchdog)
            self.create_timer(self.get_parameter("stats_period").value, self.on_stats)
            self.get_logger().info(
                f"{s.robot}: {s.law.describe()} v={s.v} neighbours={list(s.neighbors)}"
            )

        def now_s(self) -> float:
            return self.get_clock().now().nanoseconds * 1e-9

        def on_tracked(self, msg: PoseArray) -> None:
            received = time.perf_counter()
            if not msg.poses:
                return
            pose = pose_xyt(msg.poses[0])
            xy = np.array([[p.position.x, p.position.y] for p in msg.poses[1:]]).reshape(-1, 2)
            stamp = stamp_seconds(msg.header.stamp)
            try:
                due = self.core.measure(stamp, pose, xy)
            except ValueError as exc:
                self.get_logger().warning(f"ignoring measurement: {exc}")
                return
            if due:
                self.publish(self.now_s(), received, msg.header.stamp)
            elif self.core.is_repeat(stamp) and self.last_cmd is not None:
                self.send(self.last_cmd, msg.header.stamp)

        def on_detections(self, msg: PoseArray) -> None:
            received = time.perf_counter()
            rows = [(p.position.x, p.position.y, p.position.z) for p in msg.poses]
            stamp = stamp_seconds(msg.header.stamp)
            try:
                bearing, valid, rng = decode_detections(rows)
                due = self.core.measure_detections(stamp, bearing, valid, rng)
            except ValueError as exc:
                self.get_logger().warning(f"ignoring detections: {exc}")
                return
            if due:
                self.publish(self.now_s(), received, msg.header.stamp)
            elif self.core.is_repeat(stamp) and self.last_cmd is not None:
                self.send(self.last_cmd, msg.header.stamp)

        def on_watchdog(self) -> None:
            if self.core.is_stale(self.now_s()):
                # before the first measurement the stop goes on cmd_vel only: the first
                # cmd_vel_stamped answers a measurement (lock-step starts on it)
                measured = self.core.stamp_s is not None
                answers = self.get_clock().now().to_msg() if measured else None
                self.publish(self.now_s(), None, answers)

        def publish(self, now_s: float, received: float | None, answers) -> None:
            v, omega, note = self.core.command(now_s)
            cmd = Twist()
            cmd.linear.x, cmd.angular.z = v, omega
            self.send(cmd, answers)
            self.last_cmd = cmd
            if received is not None:
                self.core.stats.add(time.perf_counter() - received)
            if note:
                self.get_logger().warning(note) if v == 0.0 else self.get_logger().info(note)

        def send(self, cmd: Twist, answers) -> None:
            """``cmd`` on ``cmd_vel``, and stamped with the measurement it answers (None: no
            stamped copy)."""
            self.cmd_pub.publish(cmd)
            if answers is None:
                return
            stamped = TwistStamped(twist=cmd)
            stamped.header.stamp, stamped.header.frame_id = answers, self.core.settings.robot
            self.stamped_pub.publish(stamped)

        def on_stats(self) -> None:
            self.stats_pub.publish(Float64MultiArray(data=self.core.stats.as_list()))

        def destroy_node(self) -> None:
            try:
                self.on_stats()
            except Exception:  # the context may already be shut down (Ctrl-C)
                pass
            super().destroy_node()

    return Controller()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``circform-controller``."""
    return run_node("circform-controller", make_node, args)


if __name__ == "__main__":
    raise SystemExit(main())
