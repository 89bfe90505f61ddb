"""``circform-tracker``: the overhead tracking system of the paper's Section V as a ROS 2 node.

Subscribes every robot's ground truth ``/<robot>/odom``, adds the configured tracking noise (the
paper's system: about 2 cm in position and 5 degrees in heading) and publishes to each robot only
what it may see on ``/<robot>/tracked``: its own pose and its graph neighbours' positions (NaN for
a neighbour whose ground truth is older than ``stale_timeout``, i.e. one the tracker lost).

Publication:

- ``sync = true`` (simulation): as soon as every robot that is still reporting has sent its pose
  of the newest time stamp, the whole set is published with that stamp; the controllers then see
  exactly the state the simulator would sense.
- ``sync = false`` (real robots): a robot's view is published whenever its own odometry arrives,
  with the latest positions of its neighbours.
  Then it publishes the stamp on ``/circform/measured`` (:data:`circform.ros.MEASURED_TOPIC`):
  the fleet simulator's lock-step waits for it.
- ``rate > 0``: also a timer that publishes every view at ``rate`` Hz.
"""

from __future__ import annotations

import numpy as np

from circform.errors import ConfigError, require_positive
from circform.graphs import make_graph
from circform.ros import PUBLISH_DEPTH, measured_publisher, measurement_qos, require_ros, topic
from circform.ros.messages import pose_xyt, set_pose
from circform.ros.params import REQUIRED, declare, run_node

PARAMETERS = {
    "robots": ("str_list", REQUIRED),
    "graph": ("str", "complete"),
    "edges": ("int_list", []),
    "directed": ("bool", False),
    "position_noise": ("float", 0.0),
    "heading_noise": ("float", 0.0),
    "seed": ("int", 0),
    "stale_timeout": ("float", 0.5),
    "sync": ("bool", True),
    "rate": ("float", 0.0),
}
"""name -> (kind, default). ``edges`` is flat ``[i0, j0, i1, j1, ...]`` for ``graph = "edges"``;
noise standard deviations in metres and radians; ``stale_timeout`` in seconds of stamp time."""


def neighbor_names(robots: list[str], graph: str, edges: list[int], directed: bool) -> list[list]:
    """Each robot's neighbour names in the order of the graph's neighbour table."""
    if len(set(robots)) != len(robots) or len(robots) < 2:
        raise ConfigError("robots", robots, "need at least 2 distinct robot names")
    if len(edges) % 2:
        raise ConfigError("edges", edges, "expected a flat list of pairs [i0, j0, i1, j1, ...]")
    pairs = np.asarray(edges, dtype=np.int64).reshape(-1, 2) if edges else None
    table = make_graph(graph, len(robots), pairs, directed=directed).neighbor_table()
    return [[robots[j] for j in row if j >= 0] for row in table]


def make_node():
    """Build the tracker node (after ``rclpy.init``); raises ConfigError for bad parameters."""
    require_ros("circform-tracker")
    from geometry_msgs.msg import Pose, PoseArray
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rclpy.qos import QoSProfile

    class Tracker(Node):
        def __init__(self) -> None:
            super().__init__("circform_tracker")
            p = declare(self, PARAMETERS)
            self.robots = p["robots"]
            names = neighbor_names(self.robots, p["graph"], p["edges"], p["directed"])
            index = {name: i for i, name in enumerate(self.robots)}
            self.neighbors = [np.array([index[m] for m in row], dtype=np.int64) for row in names]
            self.sigma = np.array(
                [require_positive("position_noise", p["position_noise"], allow_zero=True)] * 2
                + [require_positive("heading_noise", p["heading_noise"], allow_zero=True)]
            )
            self.stale_ns = int(require_positive("stale_timeout", p["stale_timeout"]) * 1e9)
            self.rng = np.random.default_rng(p["seed"])
            self.sync = p["sync"]
            n = len(self.robots)
            self.stamp_ns = np.full(n, -1, dtype=np.int64)
            self.pose = np.full((n, 3), np.nan)
            self.arrived = np.zeros(n, dtype=bool)
            self.sent_ns, self.sent = -1, []  # the last synced set: (publisher, message)
            qos = measurement_qos()  # the newest odometry, never a backlog (a hang, resumed)
            pub_qos = QoSProfile(depth=PUBLISH_DEPTH)
            self.pubs = [
                self.create_publisher(PoseArray, topic(r, "tracked"), pub_qos) for r in self.robots
            ]
            for i, robot in enumerate(self.robots):
                self.create_subscription(
                    Odometry, topic(robot, "odom"), lambda m, i=i: self.on_odom(i, m), qos
                )
            self.measured = measured_publisher(self)  # lock-step: this stamp is out
            rate = require_positive("rate", p["rate"], allow_zero=True)
            if rate > 0:
                self.create_timer(1.0 / rate, self.on_timer)

        def on_odom(self, i: int, msg: Odometry) -> None:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if stamp < self.stamp_ns[i]:
                return
            self.stamp_ns[i], self.pose[i] = stamp, pose_xyt(msg.pose.pose)
            self.arrived[i] = True
            if not self.sync:  # real robots: a robot's view follows its own odometry
                self.publish(int(self.stamp_ns[i]), only=i)
                return
            newest = int(self.stamp_ns.max())
            fresh = self.stamp_ns >= newest - self.stale_ns
            # the whole set of this stamp is in (again: a state the simulator re-sent, for
            # controllers that started late or a node that lost it, gets the same views again;
            # controllers ignore stamps they have seen)
            if np.all(self.stamp_ns[fresh] == newest) and np.all(self.arrived[fresh]):
                if newest == self.sent_ns:
                    self.arrived[:] = False
                    for pub, msg in self.sent:
                        pub.publish(msg)
                else:
                    self.publish(newest)
                self.measured(newest)

        def on_timer(self) -> None:
            if self.stamp_ns.max() >= 0:
                self.publish(int(self.stamp_ns.max()))

        def publish(self, newest_ns: int, only: int | None = None) -> None:
            """Each robot's view (or robot ``only``'s) of the latest poses, with noise."""
            self.arrived[:] = False
            self.sent_ns, self.sent = newest_ns, []
            seen = (self.stamp_ns >= 0) & (self.stamp_ns >= newest_ns - self.stale_ns)
            noisy = self.pose + self.sigma * self.rng.standard_normal(self.pose.shape)
            for i, pub in enumerate(self.pubs):
                if not seen[i] or (only is not None and i != only):
                    continue
                msg = PoseArray()
                msg.header.frame_id = "map"
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(
                    int(self.stamp_ns[i]), 1_000_000_000
                )
                own = Pose()
                set_pose(own, *noisy[i])
                msg.poses.append(own)
                for j in self.neighbors[i]:
                    other = Pose()
                    if seen[j]:
                        set_pose(other, noisy[j, 0], noisy[j, 1], 0.0)
                    else:
                        other.position.x = other.position.y = float("nan")
                    msg.poses.append(other)
                pub.publish(msg)
                self.sent.append((pub, msg))

    return Tracker()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``circform-tracker``."""
    return run_node("circform-tracker", make_node, args)


if __name__ == "__main__":
    raise SystemExit(main())
