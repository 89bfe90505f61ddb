"""``circform-fleet-sim``: N kinematic differential-drive robots and the simulation clock.

The contract of Gazebo's diff-drive plugin, for every robot: subscribes ``/<robot>/cmd_vel``
(``geometry_msgs/Twist``: ``linear.x`` forward speed, ``angular.z`` turn rate), publishes
``/<robot>/odom`` (``nav_msgs/Odometry``, ground truth) every step, and stops a robot whose last
command is older than ``cmd_timeout`` seconds of simulated time. The state advances by the exact
arc of a unicycle under the held command (:func:`circform.dynamics.arc_step`, eq. 15), or, given
a ``run_config`` (JSON), by that config's actuator and plant (:mod:`circform.ros.fleet_engine`:
MuJoCo bodies with ``[plant] kind = "mujoco"``, whose wheel odometry is the published twist and
whose robot-robot contacts go to ``/fleet_sim/contacts``).

It owns ``/clock`` (``rosgraph_msgs/Clock``): nodes started with ``use_sim_time`` run on it.
Simulated time advances as fast as the robots are commanded:

- ``lockstep = true``: at every ``lockstep_every``-th step the simulator waits (at most
  ``lockstep_timeout`` seconds of wall time) until every live robot (one whose command is not
  stale, or whose controller was heard within ``alive_timeout`` wall seconds: a controller that
  is slow, not dead, is waited for even once simulated time has made its command stale) has
  answered the odometry just published: a ``cmd_vel_stamped``
  (``geometry_msgs/TwistStamped``) stamped at or after the current time. The stamped command is
  the one applied (it pairs the command with the step it answers); a robot that only ever sends
  ``cmd_vel`` (a third-party controller) is driven by that and not waited for. With a perfect
  tracker this is the sampled-data loop of ``circform run``, step for step.
- ``stamped = true`` (the launcher: every controller is a circform controller): a robot is
  waited for until its first ``cmd_vel_stamped`` arrives, before the first step too. Without it a
  robot that has sent only ``cmd_vel`` so far counts as a third-party controller and is not
  waited for, and a ``cmd_vel`` subscription that matched before the ``cmd_vel_stamped`` one let
  the simulation start unpaced (seen: 1 s of simulated time ahead of the controllers, whose
  measurements then went stale and stopped the robots at the start).
- ``real_time_factor > 0`` caps the speed at that multiple of wall time (0: no cap).
- While a robot whose commands are live is held stopped by its controller (a zero command: the
  controller's stale-measurement stop), simulated time runs no faster than wall time: the
  robots stand still in real time, and a node that fell behind (a tracker that hung, then
  resumed) can catch up instead of being outrun by a clock that nothing paces any more.
- ``t_final`` (seconds, default no end): the simulator stops stepping there and holds the last
  state, so that a recorder that lags behind never sees the run go past its end (not with
  ``wall_clock``).
- ``wall_clock = true`` makes it a stand-in for real robots: stamps are wall-clock time, there
  is no ``/clock``, no lock-step, and it runs in real time (``circform ros launch --real``).

With ``measured_topic`` set (``rosgraph_msgs/Clock``, :data:`circform.ros.MEASURED_TOPIC`: the
newest stamp whose measurements the tracker or camera node has published to every robot),
lock-step includes that node: before the first step until it has measured the initial state,
and at every lock-step step, before waiting for the controllers, until it has measured the state
just published, at most ``measured_timeout`` wall seconds. A node slow to measure (a loaded
machine) is waited for and the run stays the same; one that did not measure within the timeout
is hung or dead: it is counted (``measured_misses``) and not waited for again until it measures
a newer stamp, so simulated time goes on (in real time, the controllers' stale-measurement stop
holds the robots) as it would with a real tracker that stopped.

Before the first step it publishes the initial state until every robot has sent a first command
and every ``odom`` topic has ``odom_subscribers`` subscribers (the tracker, a recorder), at most
``startup_timeout`` seconds of wall time, so that late-starting nodes miss nothing.

With ``recorder_topic`` set (``rosgraph_msgs/Clock``: the newest step a recorder holds for every
robot) it waits for the recorder too: before the first step until the recorder holds the
initial state (a subscription counted on this side may not have matched on the subscriber's
side yet: its first messages would be lost), and before every step until the recorder is
within ``recorder_lag`` seconds of simulated time (at most ``recorder_timeout`` wall seconds):
a recorder that falls behind on a loaded machine would otherwise lose messages or stall the
publishers, and the launcher would see convergence or ``t_final`` late.
"""

from __future__ import annotations

import math
import time

import numpy as np

from circform.dynamics import saturate
from circform.errors import ConfigError, require_positive
from circform.ros import PUBLISH_DEPTH, require_ros, topic
from circform.ros.messages import set_pose, set_stamp
from circform.ros.params import REQUIRED, declare, run_node

PARAMETERS = {
    "robots": ("str_list", REQUIRED),
    "initial_poses": ("float_list", REQUIRED),
    "dt": ("float", 0.1),
    "real_time_factor": ("float", 0.0),
    "cmd_timeout": ("float", 0.5),
    "lockstep": ("bool", True),
    "lockstep_every": ("int", 1),
    "lockstep_timeout": ("float", 0.5),
    "stamped": ("bool", False),
    "startup_timeout": ("float", 60.0),
    "odom_subscribers": ("int", 1),
    "recorder_topic": ("str_or_empty", ""),
    "recorder_lag": ("float", 2.0),
    "recorder_timeout": ("float", 30.0),
    "measured_topic": ("str_or_empty", ""),
    "measured_timeout": ("float", 5.0),
    "wall_clock": ("bool", False),
    "t_final": ("float", math.inf),
    "alive_timeout": ("float", 2.0),
    "omega_max": ("float", math.inf),
    "v_max": ("float", math.inf),
    "run_config": ("str", "{}"),
}
"""name -> (kind, default). ``initial_poses`` is flat ``[x0, y0, theta0, x1, ...]``; times in
seconds (``cmd_timeout`` simulated, ``lockstep_timeout`` and ``startup_timeout`` wall)."""

STATS_TOPIC = "/fleet_sim/stats"
"""``std_msgs/Float64MultiArray`` ``[steps, lockstep_misses, sim_time_s, measured_misses]``."""

CONTACTS_TOPIC = "/fleet_sim/contacts"
"""``std_msgs/Float64MultiArray`` ``[t, i, j, impulse, t, i, j, ...]``: a step's contacts."""

APPLIED_TOPIC = "/fleet_sim/applied"
"""``std_msgs/Float64MultiArray`` ``[t, v_0, ..., v_{N-1}]``: the forward speed each robot is
commanded from ``t`` on, after the simulator's own rules (zero for a stale command), before the
actuator and the plant. With bodies the odometry's twist is what the wheels did (a robot pushed
against another stands still without any safety stop); this is what the robot was told."""

STATS_EVERY = 10
"""Steps between two messages on :data:`STATS_TOPIC`."""

MEASURED_REPUBLISH_S = 0.5
"""While waiting for a step's measurements, the state is re-sent this often (wall s): the
measuring node subscribes best effort, and a node that was stopped (SIGSTOP, a debugger, a
loaded machine's scheduler) may have lost it; Fast DDS drops what a stopped process's
shared-memory port did not take in time (seen: a camera node stopped for 3 s never got the
odometry of the step it was stopped at). The tracker and the camera node answer a re-sent stamp
with the same measurements; the controllers with the same command."""

STARTUP_REPUBLISH_S = 0.1
"""While waiting for the first commands, the initial state is re-sent this often (wall s)."""


def initial_state(robots: list[str], flat: list[float]) -> np.ndarray:
    """``(1, N, 3)`` states from the flat ``initial_poses`` parameter."""
    if len(robots) < 1 or len(set(robots)) != len(robots):
        raise ConfigError("robots", robots, "need distinct robot names")
    if len(flat) != 3 * len(robots) or not np.all(np.isfinite(flat)):
        raise ConfigError(
            "initial_poses", flat, f"expected 3 x {len(robots)} finite numbers [x, y, theta, ...]"
        )
    return np.asarray(flat, dtype=float).reshape(1, len(robots), 3)


def make_node():
    """Build the fleet simulator (after ``rclpy.init``); raises ConfigError for bad parameters."""
    require_ros("circform-fleet-sim")
    from geometry_msgs.msg import Twist, TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    class FleetSim(Node):
        def __init__(self) -> None:
            super().__init__("circform_fleet_sim")
            p = declare(self, PARAMETERS)
            self.robots = p["robots"]
            self.x = initial_state(self.robots, p["initial_poses"])
            n = len(self.robots)
            self.dt = require_positive("dt", p["dt"])
            self.dt_ns = int(round(self.dt * 1e9))
            self.rtf = require_positive("real_time_factor", p["real_time_factor"], allow_zero=True)
            self.cmd_timeout_ns = int(require_positive("cmd_timeout", p["cmd_timeout"]) * 1e9)
            self.lockstep = p["lockstep"]
            if p["lockstep_every"] < 1:
                raise ConfigError("lockstep_every", p["lockstep_every"], "must be >= 1")
            self.lockstep_every = p["lockstep_every"]
            self.lockstep_timeout = require_positive("lockstep_timeout", p["lockstep_timeout"])
            self.require_stamped = bool(p["stamped"])
            self.startup_timeout = require_positive("startup_timeout", p["startup_timeout"])
            self.odom_subscribers = p["odom_subscribers"]
            self.follow_recorder = bool(p["recorder_topic"]) and not p["wall_clock"]
            self.recorder_lag_ns = int(require_positive("recorder_lag", p["recorder_lag"]) * 1e9)
            self.recorder_timeout = require_positive("recorder_timeout", p["recorder_timeout"])
            self.recorded_ns = -1
            if self.follow_recorder:
                self.create_subscription(
                    Clock, p["recorder_topic"], self.on_recorded, QoSProfile(depth=10)
                )
            self.follow_measured = bool(p["measured_topic"]) and not p["wall_clock"]
            self.measured_timeout = require_positive("measured_timeout", p["measured_timeout"])
            self.measured_ns = -1
            self.measured_misses = 0
            self.measurer_lost_ns: int | None = None  # the stamp it did not measure in time
            if self.follow_measured:
                self.create_subscription(
                    Clock, p["measured_topic"], self.on_measured, QoSProfile(depth=10)
                )
            self.alive_timeout = require_positive("alive_timeout", p["alive_timeout"])
            if not p["t_final"] > 0:
                raise ConfigError("t_final", p["t_final"], "must be > 0 (or .inf for no end)")
            self.t_final_ns = math.inf if math.isinf(p["t_final"]) else int(p["t_final"] * 1e9)
            self.omega_max = p["omega_max"]
            self.v_max = p["v_max"]
            for name in ("omega_max", "v_max"):
                if not p[name] > 0:
                    raise ConfigError(name, p[name], "must be > 0 (or .inf for no limit)")
            from circform.ros.fleet_engine import FleetEngine

            self.engine = FleetEngine(
                self.x, self.dt, run_config=p["run_config"], omega_max=p["omega_max"]
            )
            self.cmd = np.zeros((n, 2))
            self.cmd_ns = np.full(n, -(2**62), dtype=np.int64)
            self.stamped = np.zeros(n, dtype=bool)
            self.acked_ns = np.full(n, -1, dtype=np.int64)
            self.ever = np.zeros(n, dtype=bool)
            self.heard_wall = np.full(n, -math.inf)
            self.wall_clock = p["wall_clock"]
            if self.wall_clock:  # stand-in for real robots: wall-clock stamps, no /clock, no end
                self.lockstep, self.rtf, self.t_final_ns = False, 1.0, math.inf
            self.t_ns = time.time_ns() if self.wall_clock else 0
            self.lockstep_misses = 0
            self.last_applied: tuple[np.ndarray, np.ndarray] | None = None
            qos = QoSProfile(depth=10)
            pub_qos = QoSProfile(depth=PUBLISH_DEPTH)
            self.clock_pub = self.create_publisher(Clock, "/clock", pub_qos)
            self.stats_pub = self.create_publisher(Float64MultiArray, STATS_TOPIC, pub_qos)
            self.contacts_pub = self.create_publisher(Float64MultiArray, CONTACTS_TOPIC, pub_qos)
            self.applied_pub = self.create_publisher(Float64MultiArray, APPLIED_TOPIC, pub_qos)
            self.odom_pubs = [
                self.create_publisher(Odometry, topic(r, "odom"), pub_qos) for r in self.robots
            ]
            for i, robot in enumerate(self.robots):
                self.create_subscription(
                    Twist, topic(robot, "cmd_vel"), lambda m, i=i: self.on_cmd(i, m), qos
                )
            for i, robot in enumerate(self.robots):
                self.create_subscription(
                    TwistStamped,
                    topic(robot, "cmd_vel_stamped"),
                    lambda m, i=i: self.on_stamped(i, m),
                    qos,
                )
            self.executor_ = SingleThreadedExecutor()
            self.executor_.add_node(self)

        def on_cmd(self, i: int, msg: Twist) -> None:
            if not self.stamped[i]:
                self.hold(i, msg)

        def on_stamped(self, i: int, msg: TwistStamped) -> None:
            self.stamped[i] = True
            self.heard_wall[i] = time.monotonic()
            if self.hold(i, msg.twist):
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                self.acked_ns[i] = max(self.acked_ns[i], stamp)
                self.ever[i] = True

        def hold(self, i: int, msg: Twist) -> bool:
            """Hold robot ``i``'s command; False for a non-finite one (ignored)."""
            v, w = msg.linear.x, msg.angular.z
            if not (math.isfinite(v) and math.isfinite(w)):
                self.get_logger().warning(f"{self.robots[i]}: ignoring non-finite command")
                return False
            self.cmd[i] = min(max(v, -self.v_max), self.v_max), w
            self.cmd_ns[i] = self.t_ns
            if not self.stamped[i]:
                self.ever[i] = True
            return True

        def publish_state(self) -> None:
            clock = Clock()
            set_stamp(clock.clock, self.t_ns)
            if not self.wall_clock:
                self.clock_pub.publish(clock)
            if self.engine.kind != "kinematic":  # the wheels' odometry
                v, w = self.engine.odometry[0].T
            else:  # what drove the last step (before the first: what would drive now)
                v, w = self.last_applied if self.last_applied is not None else self.applied()
            for i, pub in enumerate(self.odom_pubs):
                msg = Odometry()
                set_stamp(msg.header.stamp, self.t_ns)
                msg.header.frame_id = "map"
                msg.child_frame_id = f"{self.robots[i]}/base_link"
                set_pose(msg.pose.pose, *self.x[0, i])
                msg.twist.twist.linear.x, msg.twist.twist.angular.z = float(v[i]), float(w[i])
                pub.publish(msg)

        def answered(self) -> np.ndarray:
            """Robots whose command answers the state just published (or that send no stamps,
            unless ``stamped`` says every controller does)."""
            unstamped = ~self.stamped & (not self.require_stamped)
            return unstamped | (self.acked_ns >= self.t_ns)

        def applied(self) -> tuple[np.ndarray, np.ndarray]:
            """``(v, omega)`` each robot drives now: the held command, zero when stale."""
            live = self.t_ns - self.cmd_ns <= self.cmd_timeout_ns
            v = np.where(live, self.cmd[:, 0], 0.0)
            w = saturate(np.where(live, self.cmd[:, 1], 0.0), self.omega_max)
            return v, w

        def live(self) -> np.ndarray:
            """Robots to wait for: a fresh command, or a controller heard from lately (wall)."""
            fresh = self.t_ns - self.cmd_ns <= self.cmd_timeout_ns
            return fresh | (time.monotonic() - self.heard_wall <= self.alive_timeout)

        def safety_stopped(self) -> bool:
            """Whether a robot whose controller is alive is held stopped (zero command) by it."""
            zero = (self.cmd[:, 0] == 0.0) & (self.cmd[:, 1] == 0.0)
            return bool(np.any(self.live() & zero))

        def wait_for(self, done, timeout_s: float) -> bool:
            deadline = time.monotonic() + timeout_s
            while not done():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.executor_.spin_once(timeout_sec=min(left, 0.01))
            return True

        def on_recorded(self, msg: Clock) -> None:
            stamp = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
            self.recorded_ns = max(self.recorded_ns, stamp)

        def on_measured(self, msg: Clock) -> None:
            stamp = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
            self.measured_ns = max(self.measured_ns, stamp)
            if self.measurer_lost_ns is not None and stamp > self.measurer_lost_ns:
                self.get_logger().info(f"measurements again, of t = {stamp * 1e-9:.3f} s")
                self.measurer_lost_ns = None

        def measured(self) -> bool:
            """The measuring node published the measurements of the state just published (or
            is not followed, or is given up on as hung until it measures again)."""
            if not self.follow_measured or self.measurer_lost_ns is not None:
                return True
            return self.measured_ns >= self.t_ns

        def wait_measured(self) -> None:
            """Wait for :meth:`measured`, at most ``measured_timeout``, re-sending the state every
            :data:`MEASURED_REPUBLISH_S`; then give the node up."""
            deadline = time.monotonic() + self.measured_timeout
            while not self.wait_for(
                self.measured, min(MEASURED_REPUBLISH_S, deadline - time.monotonic())
            ):
                if time.monotonic() >= deadline:
                    break
                self.publish_state()  # again: the node may have lost it
            else:
                return
            self.measured_misses += 1
            self.measurer_lost_ns = self.t_ns
            self.get_logger().warning(
                f"no measurements of t = {self.t_ns * 1e-9:.3f} s within "
                f"{self.measured_timeout} s (last of t = {self.measured_ns * 1e-9:.3f} s): "
                "not waiting for them until they come again"
            )

        def recorder_keeps_up(self) -> bool:
            """The recorder holds the initial state and is within ``recorder_lag`` of now."""
            if not self.follow_recorder:
                return True
            return self.recorded_ns >= max(0, self.t_ns - self.recorder_lag_ns)

        def ready(self) -> bool:
            """Every robot answered the initial state; every odom topic has its subscribers; the
            recorder and the measuring node (if followed) hold the initial state."""
            subs = min(pub.get_subscription_count() for pub in self.odom_pubs)
            answered = bool(self.ever.all()) and subs >= self.odom_subscribers
            if self.require_stamped:  # not on a plain cmd_vel that matched first: lock-step
                answered = answered and bool(self.stamped.all())
            answered = answered and (not self.follow_measured or self.measured_ns >= 0)
            return answered and (not self.follow_recorder or self.recorded_ns >= 0)

        def run(self) -> None:
            start = time.monotonic()
            while (
                self.context.ok()
                and not self.ready()
                and time.monotonic() - start < self.startup_timeout
            ):
                self.publish_state()
                self.wait_for(self.ready, STARTUP_REPUBLISH_S)
            self.get_logger().info(f"starting: {int(self.ever.sum())}/{len(self.robots)} robots")
            self.publish_state()  # once more, now that every subscriber is matched
            wall_next, step = time.monotonic(), 0
            while self.context.ok():
                if self.t_ns >= self.t_final_ns - self.dt_ns // 2:
                    self.get_logger().info(f"reached t_final = {self.t_ns * 1e-9:.3f} s")
                    while self.context.ok():  # hold the last state until stopped
                        self.executor_.spin_once(timeout_sec=0.1)
                    return
                if step == 0:
                    pass  # every robot's first command answered the state at t = 0
                elif self.lockstep and step % self.lockstep_every == 0:
                    self.wait_measured()  # the tracker or camera first: it may be slow
                    live = self.live()
                    if not self.wait_for(
                        lambda live=live: bool(np.all(self.answered() | ~live)),
                        self.lockstep_timeout,
                    ):
                        self.lockstep_misses += 1
                else:
                    self.executor_.spin_once(timeout_sec=0.0)
                if not self.recorder_keeps_up():
                    self.wait_for(self.recorder_keeps_up, self.recorder_timeout)
                rtf = self.rtf
                if self.safety_stopped():  # robots stand still in real time
                    rtf = min(rtf, 1.0) if rtf > 0 else 1.0
                if rtf > 0:  # no faster than rtf, and no catching up after a wait
                    wall_next = max(wall_next + self.dt / rtf, time.monotonic())
                    self.wait_for(lambda: False, wall_next - time.monotonic())
                else:
                    wall_next = time.monotonic()
                v, w = self.last_applied = self.applied()
                if not self.wall_clock:
                    told = [self.t_ns * 1e-9, *(float(s) for s in v)]
                    self.applied_pub.publish(Float64MultiArray(data=told))
                contacts = self.engine.step(v, w)
                self.x = self.engine.x
                if contacts is not None and len(contacts):
                    t = self.t_ns * 1e-9 + self.dt
                    rows = [[t, c["i"], c["j"], c["impulse"]] for c in contacts]
                    self.contacts_pub.publish(Float64MultiArray(data=np.ravel(rows).tolist()))
                self.t_ns = time.time_ns() if self.wall_clock else self.t_ns + self.dt_ns
                step += 1
                self.publish_state()
                if step % STATS_EVERY == 0:
                    misses = float(self.lockstep_misses)
                    stats = [float(step), misses, self.t_ns * 1e-9, float(self.measured_misses)]
                    self.stats_pub.publish(Float64MultiArray(data=stats))

    return FleetSim()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``circform-fleet-sim``."""
    return run_node("circform-fleet-sim", make_node, args)


if __name__ == "__main__":
    raise SystemExit(main())
