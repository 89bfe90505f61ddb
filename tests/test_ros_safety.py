"""Safety of the ROS 2 runtime with real nodes: stale data stops and resumes, a dropout stops.

Times are simulated (the fleet simulator's /clock); the wall-clock waits only bound the test.
"""
# ruff: noqa: F811  (pytest fixtures imported from tests.ros_support)

from __future__ import annotations

import json
import math
import os
import signal
import time

import numpy as np
import psutil
import pytest

from circform.config import RunConfig
from circform.ros.launch import LaunchOptions, node_parameters, start_child, write_params_yaml
from circform.ros.messages import stamp_seconds
from tests.ros_support import (  # noqa: F401
    ROOT,
    kill_tree,
    processes,
    read_mcap,
    ros_env,
    start_launch,
    wait_for,
)

FIG8 = ROOT / "examples" / "paper" / "fig8.toml"
ROBOTS = [f"robot{i}" for i in range(5)]
STALE = 0.5
PERIOD = 0.1


class Observer:
    """An in-process node on simulated time that keeps every robot's commands and measurements."""

    def __init__(self) -> None:
        import rclpy
        from geometry_msgs.msg import PoseArray, Twist, TwistStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.parameter import Parameter

        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)
        self.node = Node(
            "test_observer",
            context=self.context,
            parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, True)],
        )
        self.cmds = {r: [] for r in ROBOTS}  # (sim time received, v, omega)
        self.tracked = {r: [] for r in ROBOTS}  # stamps
        self.acks = {r: [] for r in ROBOTS}  # cmd_vel_stamped: what each answered
        for r in ROBOTS:
            self.node.create_subscription(
                Twist,
                f"/{r}/cmd_vel",
                lambda m, r=r: self.cmds[r].append((self.now(), m.linear.x, m.angular.z)),
                100,
            )
            self.node.create_subscription(
                PoseArray,
                f"/{r}/tracked",
                lambda m, r=r: self.tracked[r].append(stamp_seconds(m.header.stamp)),
                100,
            )
            self.node.create_subscription(
                TwistStamped,
                f"/{r}/cmd_vel_stamped",
                lambda m, r=r: self.acks[r].append(stamp_seconds(m.header.stamp)),
                100,
            )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def spin_until(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
            if predicate():
                return True
        return False

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def observer(ros_env):
    obs = Observer()
    try:
        yield obs
    finally:
        obs.close()


def test_stale_measurements_stop_every_robot_and_fresh_ones_resume(
    ros_env, processes, observer, tmp_path
):
    cfg = RunConfig.from_toml(FIG8)
    opts = LaunchOptions(stale_timeout=STALE, lockstep_timeout=0.2, real_time_factor=4.0)
    params = node_parameters(cfg, opts)
    params["circform_fleet_sim"]["odom_subscribers"] = 1
    yaml = write_params_yaml(tmp_path / "params.yaml", params)
    logs = tmp_path / "logs"
    logs.mkdir()

    def start(name, module):
        child = start_child(name, f"circform.ros.{module}", yaml, logs, ros_env, True)
        processes.append(child.proc)
        return child

    start("circform_fleet_sim", "fleet_sim")
    tracker = start("circform_tracker", "tracker")
    controllers = [start(f"{r}_controller", "controller") for r in ROBOTS]

    def driving(since: float):
        return lambda: all(
            sum(1 for t, v, _ in observer.cmds[r] if t > since and v > 0) >= 10
            and sum(1 for t in observer.tracked[r] if t > since) >= 10
            for r in ROBOTS
        )

    assert observer.spin_until(driving(0.0), 60), "controllers never drove"
    # stop the tracking system
    tracker.proc.send_signal(signal.SIGINT)
    tracker.proc.wait(timeout=10)
    observer.spin_until(lambda: False, 0.3)  # what was in flight
    last = {r: observer.tracked[r][-1] for r in ROBOTS}

    def stopped():
        return all(
            observer.cmds[r][-1][1:] == (0.0, 0.0) and observer.acks[r][-1] > last[r]
            for r in ROBOTS
        )

    assert observer.spin_until(stopped, 30), "not every controller stopped"
    for r in ROBOTS:
        # cmd_vel_stamped of a command has the stamp of the measurement it answers; of a stop, the
        # controller's clock. The last answered measurement may be older than the last one the
        # observer saw (the tracker died while sending), never newer.
        used = max(t for t in observer.acks[r] if t <= last[r] + 1e-9)
        first_stop = next(t for t in observer.acks[r] if t > last[r] + 1e-9)
        # at the first control tick after the timeout (ticks every PERIOD; round-off)
        assert last[r] - used <= PERIOD + 1e-9, r
        assert STALE + 1e-6 < first_stop - used <= STALE + PERIOD + 1e-6, r
    for c in controllers:  # each logs why it stopped
        assert wait_for(lambda c=c: "stopping: last measurement is" in c.log.read_text(), 10)
    # stops keep coming while the data is stale, once per control period
    t0 = observer.now()
    observer.spin_until(lambda: observer.now() > t0 + 2.0, 30)
    for r in ROBOTS:
        late = [(v, w) for t, v, w in observer.cmds[r] if t > t0 + 0.2]
        assert len(late) >= 10 and all(c == (0.0, 0.0) for c in late), (
            r,
            observer.now(),
            t0,
            observer.cmds[r][-5:],
            observer.acks[r][-5:],
        )
    # the tracker comes back: every robot drives again
    restart = observer.now()
    tracker = start("circform_tracker", "tracker")
    assert observer.spin_until(driving(restart), 60), "controllers did not resume"
    for c in controllers:
        assert wait_for(
            lambda c=c: "resuming control" in c.log.read_text().split("stopping:")[-1], 10
        )
    for r in ROBOTS:
        assert all(math.isfinite(w) and abs(w) <= 1.5 for _, _, w in observer.cmds[r])


def test_killed_controller_stops_its_robot_others_go_on(ros_env, processes, tmp_path):
    out = tmp_path / "out"
    proc = start_launch(
        ros_env,
        *(str(FIG8), "--out", str(out), "--set", "sim.t_final=25"),
        *("--no-stop-on-convergence", "--lockstep-timeout", "0.2"),
    )
    processes.append(proc)
    log = out / "logs" / "circform_fleet_sim.log"
    assert wait_for(lambda: log.exists() and "starting: 5/5" in log.read_text(), 60)
    time.sleep(2.0)
    pids = json.loads((out / "processes.json").read_text())
    os.kill(pids["robot2_controller"], signal.SIGKILL)
    try:
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        kill_tree(proc)
    assert proc.returncode == 0, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ros"]["exit_codes"]["robot2_controller"] == -signal.SIGKILL
    assert summary["ros"]["stopped_because"] == "t_final"
    messages = read_mcap(out / "recording.mcap")
    t_kill = max(t for t, _ in messages["/robot2/cmd_vel"]) * 1e-9
    t_end = max(t for t, _ in messages["/robot0/cmd_vel"]) * 1e-9
    assert t_end - t_kill > 5.0, "the run went on after the kill"
    # the robot without a controller stops (cmd_vel timeout of the fleet simulator, 0.5 s)
    odom = [(stamp_seconds(m.header.stamp), m) for _, m in messages["/robot2/odom"]]
    after = [m for t, m in odom if t > t_kill + 0.5 + 2 * PERIOD]
    assert len(after) > 40
    xy = np.array([[m.pose.pose.position.x, m.pose.pose.position.y] for m in after])
    assert np.ptp(xy, axis=0).max() < 1e-12
    assert all(m.twist.twist.linear.x == 0.0 == m.twist.twist.angular.z for m in after)
    # every other robot keeps publishing valid commands at the control rate and keeps moving
    for r in ("robot0", "robot1", "robot3", "robot4"):
        cmds = [m for t, m in messages[f"/{r}/cmd_vel"] if t * 1e-9 > t_kill + 1.0]
        assert len(cmds) >= 0.9 * (t_end - t_kill - 1.0) / PERIOD, r
        assert all(m.linear.x == pytest.approx(0.2) for m in cmds)
        assert all(math.isfinite(m.angular.z) and abs(m.angular.z) <= 1.5 for m in cmds)
        moved = [
            m.pose.pose.position.x
            for t, m in ((stamp_seconds(m.header.stamp), m) for _, m in messages[f"/{r}/odom"])
            if t > t_kill + 1.0
        ]
        assert np.ptp(moved) > 0.05, r


def test_ctrl_c_stops_every_process_cleanly(ros_env, processes, tmp_path):
    out = tmp_path / "out"
    proc = start_launch(ros_env, str(FIG8), "--out", str(out))
    processes.append(proc)
    log = out / "logs" / "circform_fleet_sim.log"
    assert wait_for(lambda: log.exists() and "starting: 5/5" in log.read_text(), 60)
    time.sleep(1.0)
    pids = json.loads((out / "processes.json").read_text())
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 1, stderr  # stopped before convergence: not a finished run
    assert "stopped=interrupted" in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ros"]["stopped_because"] == "interrupted"
    assert summary["ros"]["exit_codes"] == {name: 0 for name in pids}  # each node ended cleanly
    assert not any(psutil.pid_exists(pid) for pid in pids.values())
    assert len(read_mcap(out / "recording.mcap")["/robot0/cmd_vel"]) > 10


def test_real_mode_drives_robots_that_publish_odometry(ros_env, processes, tmp_path):
    """`--real`: only controllers and tracker start, on wall time, for robots already there."""
    cfg = RunConfig.from_toml(FIG8)
    robots = node_parameters(cfg, LaunchOptions())["circform_fleet_sim"]
    robots.update(wall_clock=True, odom_subscribers=1)  # a stand-in for five real robots
    yaml = write_params_yaml(tmp_path / "robots.yaml", {"circform_fleet_sim": robots})
    (tmp_path / "logs").mkdir()
    fleet = start_child(
        "circform_fleet_sim", "circform.ros.fleet_sim", yaml, tmp_path / "logs", ros_env, True
    )
    processes.append(fleet.proc)
    out = tmp_path / "out"
    proc = start_launch(
        ros_env,
        str(FIG8),
        "--out",
        str(out),
        "--real",
        "--discovery",
        "LOCALHOST",
        "--set",
        "sim.t_final=6",
        "--no-stop-on-convergence",
    )
    processes.append(proc)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["ros"]["exit_codes"]) == {"circform_tracker"} | {
        f"{r}_controller" for r in ROBOTS
    }
    assert summary["ros"]["stopped_because"] == "t_final"
    # once driving, one command per control period of wall time, within the limits
    messages = read_mcap(out / "recording.mcap")
    for r in ROBOTS:
        cmds = [(t * 1e-9, m) for t, m in messages[f"/{r}/cmd_vel"]]
        driving = [t for t, m in cmds if m.linear.x == pytest.approx(0.2)]
        assert len(driving) >= 40, r
        assert (len(driving) - 1) / (driving[-1] - driving[0]) == pytest.approx(10.0, rel=0.1)
        assert all(abs(m.angular.z) <= 1.5 for _, m in cmds)
    traj_t = np.load(out / "trajectory.npz")["t"]
    assert traj_t[-1] >= 6.0 and np.all(np.diff(traj_t) > 0)
