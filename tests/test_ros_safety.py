"""Safety of the ROS 2 runtime with real nodes: stale data stops and resumes, a dropout stops,
a dead or hung node is reported.

Times are simulated (the fleet simulator's /clock); the wall-clock waits only bound the test.
Every fault is triggered on simulated time: an observer in the launch's domain waits until
``/clock`` passes a time, then sends the signal; where the exact time of the fault matters, the
fleet simulator (the clock) is frozen with SIGSTOP while the fault is injected.
"""
# ruff: noqa: F811  (pytest fixtures imported from tests.ros_support)

from __future__ import annotations

import contextlib
import json
import math
import os
import signal

import numpy as np
import pytest

from circform.config import RunConfig
from circform.ros.launch import LaunchOptions, node_parameters, start_child, write_params_yaml
from circform.ros.messages import stamp_seconds
from circform.trajectory import Trajectory
from tests.ros_support import (  # noqa: F401
    HANG_S,
    ROOT,
    Observer,
    assert_nodes_ended_cleanly,
    fast_dds_segments,
    is_gone,
    kill_tree,
    launch_processes,
    launch_report,
    processes,
    read_mcap,
    recorded_clock,
    ros_env,
    start_launch,
    wait_for,
    wait_gone,
)

FIG8 = ROOT / "examples" / "paper" / "fig8.toml"
ROBOTS = [f"robot{i}" for i in range(5)]
STALE = 0.5
PERIOD = 0.1
LOCKSTEP_S = 3.0
"""Wall seconds the fleet simulator waits for every controller's answer to a step: long enough
that a controller on a loaded machine is waited for (simulated time does not outrun it)."""


class CommandObserver(Observer):
    """An :class:`Observer` of every robot's commands, measurements and acknowledgements."""

    def __init__(self, domain_id: int | None = None) -> None:
        from geometry_msgs.msg import PoseArray, Twist, TwistStamped

        super().__init__(domain_id)
        self.cmds = {r: [] for r in ROBOTS}  # (sim time received, v, omega)
        self.tracked = {r: [] for r in ROBOTS}  # stamps
        self.acks = {r: [] for r in ROBOTS}  # cmd_vel_stamped: (stamp, v) of what each answered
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
                lambda m, r=r: self.acks[r].append(
                    (stamp_seconds(m.header.stamp), m.twist.linear.x)
                ),
                100,
            )


@pytest.fixture
def observer(ros_env):
    obs = CommandObserver()
    try:
        yield obs
    finally:
        obs.close()


def test_stale_measurements_stop_every_robot_and_fresh_ones_resume(
    ros_env, processes, observer, tmp_path
):
    """The tracker stops: each controller stops at its first control tick after its last
    measurement has grown older than the stale timeout, and keeps stopping; the tracker comes
    back: each drives again.

    The times are read from each controller's own answers (``cmd_vel_stamped``: a command is
    stamped with the measurement it answers, a stop with the controller's clock), not from what
    this test saw in a wall-clock window: under load the observer took the tracker's last
    measurement later than 0.3 s (``0.5 < 0.1``: a stop 0.1 s after a measurement it had not
    seen). Lock-step waits up to LOCKSTEP_S wall seconds for every answer, so simulated time
    does not run ahead of a slow controller (the 5 steps before the stop wait that long)."""
    cfg = RunConfig.from_toml(FIG8)
    opts = LaunchOptions(stale_timeout=STALE, lockstep_timeout=LOCKSTEP_S, real_time_factor=4.0)
    params = node_parameters(cfg, opts)
    # no recorder; and the controllers stay "alive" for the lock-step however long (wall) the
    # tracker's absence lasts, so that the simulator waits for each one's stop at the tick it is
    # due instead of stepping on after ``alive_timeout`` (2 s) without them (seen under load 7:
    # a controller that took its 0.6 s tick late stopped at the 0.7 s one)
    params["circform_fleet_sim"].update(odom_subscribers=1, recorder_topic="", alive_timeout=HANG_S)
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

    assert observer.spin_until(driving(0.0), HANG_S), "controllers never drove"
    # stop the tracking system
    tracker.proc.send_signal(signal.SIGINT)
    tracker.proc.wait(timeout=HANG_S)

    def stops(r: str) -> list[float]:
        """Stamps of the stops robot r's controller sent since its last answered measurement."""
        acks = observer.acks[r]
        last_drive = max((i for i, (_, v) in enumerate(acks) if v > 0), default=-1)
        return [t for t, v in acks[last_drive + 1 :] if v == 0.0]

    def stopped():
        return all(observer.cmds[r][-1][1:] == (0.0, 0.0) and stops(r) for r in ROBOTS)

    assert observer.spin_until(stopped, HANG_S), "not every controller stopped"
    for r in ROBOTS:
        # the last measurement the controller answered (it answers each one it takes at once)
        used = max(t for t, v in observer.acks[r] if v > 0)
        first_stop = stops(r)[0]
        # at the first control tick after the timeout (ticks every PERIOD; round-off)
        assert STALE + 1e-6 < first_stop - used <= STALE + PERIOD + 1e-6, (r, used, first_stop)
    for c in controllers:  # each logs why it stopped
        assert wait_for(lambda c=c: "stopping: last measurement is" in c.log.read_text(), HANG_S)
    # stops keep coming while the data is stale, once per control period
    t0 = observer.now()
    observer.spin_until(lambda: observer.now() > t0 + 2.0, HANG_S)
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
    assert observer.spin_until(driving(restart), HANG_S), "controllers did not resume"
    for c in controllers:
        assert wait_for(
            lambda c=c: "resuming control" in c.log.read_text().split("stopping:")[-1], HANG_S
        )
    for r in ROBOTS:
        assert all(math.isfinite(w) and abs(w) <= 1.5 for _, _, w in observer.cmds[r])


@contextlib.contextmanager
def frozen(pid: int):
    """Simulated time stands still inside: the fleet simulator (the clock) is stopped."""
    os.kill(pid, signal.SIGSTOP)
    try:
        yield
    finally:
        os.kill(pid, signal.SIGCONT)


@pytest.fixture
def launch_observer():
    """``watch(out)``: an Observer in the domain of the launch writing into ``out`` (close it
    before the launch ends; the teardown closes it otherwise)."""
    made = []

    def watch(out):
        procs = launch_processes(out)
        made.append(Observer(procs["domain_id"]))
        return made[-1], procs["nodes"]

    try:
        yield watch
    finally:
        for obs in made:
            obs.close()


def test_killed_controller_stops_its_robot_others_go_on(processes, launch_observer, tmp_path):
    out = tmp_path / "out"
    t_final, t_fault = 20.0, 5.0
    proc = start_launch(
        dict(os.environ),
        *(str(FIG8), "--out", str(out), "--set", f"sim.t_final={t_final}"),
        *("--no-stop-on-convergence", "--lockstep-timeout", "0.2"),
    )
    processes.append(proc)
    observer, pids = launch_observer(out)
    observer.wait_clock(t_fault)
    with frozen(pids["circform_fleet_sim"]):
        os.kill(pids["robot2_controller"], signal.SIGKILL)
        assert wait_gone([pids["robot2_controller"]], HANG_S) == []
    observer.close()  # before the launch ends (Observer)
    try:
        stdout, stderr = proc.communicate(timeout=HANG_S)
    finally:
        kill_tree(proc)
    assert proc.returncode == 1, stderr  # complete, but degraded
    summary = json.loads((out / "summary.json").read_text())
    ros = summary["ros"]
    assert ros["exit_codes"]["robot2_controller"] == -signal.SIGKILL
    assert ros["dead_nodes"] == {
        "robot2_controller": {"exit_status": -signal.SIGKILL, "how": "killed by SIGKILL"}
    }
    assert ros["stopped_because"] == "t_final" and ros["verdict"] == "degraded"
    messages = read_mcap(out / "recording.mcap")
    # the step of the dead controller's last answer (its stamp: the log time is when the
    # recorder, which may lag on a loaded machine, took the message)
    t_kill = max(stamp_seconds(m.header.stamp) for _, m in messages["/robot2/cmd_vel_stamped"])
    t_end = max(t for t, _ in messages["/robot0/cmd_vel"]) * 1e-9
    # it answered up to the fault (the kill came while the clock stood still; how far the
    # clock had run past t_fault by then depends on how fast this test saw it: a figure, not a
    # bound; the clock the observer had after a 0.2 s wall wait was one, too low under load)
    assert t_fault - 2 * PERIOD <= t_kill
    print(f"FIGURE killed controller: last answer at {t_kill:.1f} s (fault at {t_fault} s)")
    assert t_end >= t_final - 0.2
    # the robot without a controller stops (cmd_vel timeout of the fleet simulator, 0.5 s)
    odom = [(stamp_seconds(m.header.stamp), m) for _, m in messages["/robot2/odom"]]
    after = [m for t, m in odom if t > t_kill + 0.5 + 2 * PERIOD]
    assert len(after) > 40
    xy = np.array([[m.pose.pose.position.x, m.pose.pose.position.y] for m in after])
    assert np.ptp(xy, axis=0).max() < 1e-12
    assert all(m.twist.twist.linear.x == 0.0 == m.twist.twist.angular.z for m in after)
    # ... and the summary says for how long: from the timeout to the end, within a step or two
    # (at least: on a loaded machine a robot may also have been stopped briefly before, by a late
    # measurement; every standstill is counted, and equals the ground truth's, robot by robot)
    expected = t_final - (t_kill + 0.5)
    assert ros["stopped_s"][2] >= expected - 2 * PERIOD - 1e-9
    for i, r in enumerate(ROBOTS):
        zero = {
            round(stamp_seconds(m.header.stamp), 6)
            for _, m in messages[f"/{r}/odom"]
            if m.twist.twist.linear.x == 0.0 and 0.0 < stamp_seconds(m.header.stamp) <= t_final
        }
        assert ros["stopped_s"][i] == pytest.approx(len(zero) * PERIOD, abs=PERIOD + 1e-6), r
    assert "degraded: robots stood still" in stderr and "robot2 " in stderr
    assert "node robot2_controller killed by SIGKILL" in stderr
    assert "verdict=degraded" in stdout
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


def test_ctrl_c_stops_every_process_cleanly(processes, launch_observer, tmp_path):
    out = tmp_path / "out"
    proc = start_launch(dict(os.environ), str(FIG8), "--out", str(out))
    processes.append(proc)
    observer, pids = launch_observer(out)
    observer.wait_clock(2.0)
    observer.close()  # before the launch ends (Observer)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=HANG_S)
    assert proc.returncode == 1, stderr  # stopped before convergence: not a finished run
    assert "stopped=interrupted" in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ros"]["stopped_because"] == "interrupted"
    assert summary["ros"]["verdict"] == "incomplete"
    assert_nodes_ended_cleanly(summary["ros"], out / "logs", names=pids)
    assert summary["ros"]["dead_nodes"] == {}
    assert all(is_gone(pid) for pid in pids.values())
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
    stdout, stderr = proc.communicate(timeout=HANG_S)
    assert proc.returncode == 0, launch_report(proc, stderr, out)
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["ros"]["exit_codes"]) == {"circform_tracker"} | {
        f"{r}_controller" for r in ROBOTS
    }
    assert summary["ros"]["stopped_because"] == "t_final"
    # once driving, one command per measurement, within the limits: counted, not timed (the
    # rates depend on how fast the machine is; what is answered does not)
    messages = read_mcap(out / "recording.mcap")
    for r in ROBOTS:
        cmds = [m for _, m in messages[f"/{r}/cmd_vel"]]
        assert sum(1 for m in cmds if m.linear.x == pytest.approx(0.2)) >= 40, r
        assert all(abs(m.angular.z) <= 1.5 for m in cmds)
        odom = [stamp_seconds(m.header.stamp) for _, m in messages[f"/{r}/odom"]]
        tracked = [stamp_seconds(m.header.stamp) for _, m in messages[f"/{r}/tracked"]]
        answers = [
            (stamp_seconds(m.header.stamp), m.twist.linear.x)
            for _, m in messages[f"/{r}/cmd_vel_stamped"]
        ]
        # (from the recorder's first view on: the controllers may drive before it has matched
        # the tracker's publishers; those first views are not in the recording)
        drives = [stamp for stamp, v in answers if v > 0 and stamp >= min(tracked)]
        # every drive command answers a measurement the tracker sent (never one it made up),
        # each measurement at most once; the tracker sent one view per odometry message
        assert set(drives) <= set(tracked), r
        assert len(drives) == len(set(drives)), r
        window = [s for s in tracked if drives[0] <= s <= drives[-1]]
        assert set(window) <= set(odom) and len(window) == len(set(window)), r
        # ... and (nearly) every measurement while driving was answered: a view can be lost
        # only when the controller falls 10 messages behind (best effort, depth 10)
        assert len(drives) >= 0.9 * len(window), (r, len(drives), len(window))
    traj_t = np.load(out / "trajectory.npz")["t"]
    assert traj_t[-1] >= 6.0 and np.all(np.diff(traj_t) > 0)


@pytest.mark.parametrize("node", ["circform_tracker", "circform_fleet_sim"])
def test_dead_required_node_still_writes_the_run_and_names_the_node(node, processes, tmp_path):
    """A required node killed at t >= 4 s: the run so far is written, the node and status named."""
    out = tmp_path / "out"
    proc = start_launch(
        dict(os.environ),
        *(str(FIG8), "--out", str(out), "--set", "sim.t_final=60", "--no-stop-on-convergence"),
    )
    processes.append(proc)
    pids = launch_processes(out)["nodes"]
    # the event: the recording on disk holds the run past 4 s of simulated time
    t_fault = 4.0
    assert wait_for(lambda: recorded_clock(out / "recording.mcap") >= t_fault, HANG_S)
    left = fast_dds_segments(pids[node])  # what SIGKILL keeps it from removing
    os.kill(pids[node], signal.SIGKILL)
    try:
        stdout, stderr = proc.communicate(timeout=HANG_S)
    finally:
        kill_tree(proc)
    assert proc.returncode == 1, stderr
    assert "Traceback" not in stderr
    # the launcher removed the dead node's shared memory (or another cleaner did, meanwhile)
    assert left and not any(path.exists() for path in left), left
    shm = json.loads((out / "processes.json").read_text())["shared_memory"]
    assert set(shm) == {
        "segments_removed",
        "ports_removed",
        "segments_in_use",
        "ports_in_use",
        "bytes_freed",
    }
    summary = json.loads((out / "summary.json").read_text())
    ros = summary["ros"]
    assert ros["stopped_because"] == f"{node} killed by SIGKILL"
    assert ros["dead_nodes"] == {node: {"exit_status": -9, "how": "killed by SIGKILL"}}
    assert ros["verdict"] == "failed"
    assert f"node {node} killed by SIGKILL during the run" in stderr
    assert "[INFO]" not in stderr
    assert "verdict=failed" in stdout
    # what was recorded is written: every step from 0 up to (at least) the kill
    traj = Trajectory.load(out / "trajectory.npz")
    assert traj.status == f"{node} killed by SIGKILL"
    steps = np.rint(traj.t / PERIOD).astype(int)
    assert steps[0] == 0 and np.all(np.diff(steps) == 1)
    assert t_fault - PERIOD <= traj.t[-1] < 60.0
    # ... and it is what the recording holds: its last step with every robot's odometry
    messages = read_mcap(out / "recording.mcap")
    per_robot = [
        {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in messages[f"/{r}/odom"]}
        for r in ROBOTS
    ]
    assert max(set.intersection(*per_robot)) * 1e-9 == pytest.approx(traj.t[-1], abs=1e-9)
    assert ros["sim_time_s"] == pytest.approx(traj.t[-1])


def test_hung_tracker_resumed_the_run_recovers_degraded_and_converges(
    processes, launch_observer, tmp_path
):
    """The tracker stopped (SIGSTOP) at t ~ 3 s, resumed (SIGCONT) 5 s of simulated time later:
    robots stand still, then drive again from the tracker's first fresh measurements; the run
    converges, is degraded and the summary says for how long, per robot.

    Before the fix the robots stood still 3 s, 6 s, ... longer, robot by robot (to the end of a
    short run): the tracker subscribed reliably, and a resumed reliable subscriber delivers
    nothing newer before the publisher has re-sent what it missed, at its next heartbeat (3 s).
    """
    out = tmp_path / "out"
    hang_s = 5.0
    proc = start_launch(dict(os.environ), *(str(FIG8), "--out", str(out)))
    processes.append(proc)
    observer, pids = launch_observer(out)
    observer.wait_clock(3.0)
    with frozen(pids["circform_fleet_sim"]):
        os.kill(pids["circform_tracker"], signal.SIGSTOP)
        t_seen = observer.clock_s  # at most the clock of the freeze (the observer may lag)
    try:
        t_resume = observer.wait_clock(t_seen + hang_s)
    finally:
        os.kill(pids["circform_tracker"], signal.SIGCONT)
    observer.close()  # before the launch ends (Observer)
    try:
        stdout, stderr = proc.communicate(timeout=HANG_S)
    finally:
        kill_tree(proc)
    assert proc.returncode == 1, stderr  # complete and converged, but degraded
    summary = json.loads((out / "summary.json").read_text())
    ros = summary["ros"]
    assert ros["stopped_because"] == "converged" and summary["converged"], stdout
    assert ros["verdict"] == "degraded" and ros["degraded"]
    assert ros["dead_nodes"] == {}
    # the fleet simulator waited for the tracker's measurements, then took it for hung (once)
    assert ros["measured_misses"] == 1
    t_end = ros["sim_time_s"]
    messages = read_mcap(out / "recording.mcap")
    for i, r in enumerate(ROBOTS):
        # the ground truth: steps whose applied forward speed was zero
        odom = {
            round(stamp_seconds(m.header.stamp), 6): m.twist.twist.linear.x
            for _, m in messages[f"/{r}/odom"]
        }
        still = sorted(t for t, v in odom.items() if v == 0.0 and 0.0 < t <= t_end)
        # the summary's standstill is that time, counted again (two routes)
        assert len(still) * PERIOD == pytest.approx(ros["stopped_s"][i], abs=PERIOD + 1e-6), r
        # never before the safety rule allows: stale_timeout after the last measurement
        tracked = [
            (log * 1e-9, stamp_seconds(m.header.stamp)) for log, m in messages[f"/{r}/tracked"]
        ]
        # (the first standstill after it: on a loaded machine a late answer may have stopped a
        # robot briefly before; every standstill is counted, and equals the ground truth's)
        # the hang is the one gap of the tracker's stamps (it measures every step, else)
        stamps = sorted({stamp for _, stamp in tracked})
        gaps = np.diff(stamps)
        assert np.sum(gaps > 1.0) == 1, (r, stamps)
        last = stamps[int(np.argmax(gaps))]  # its last measurement before the hang
        assert last >= t_seen - PERIOD - 1e-6, (r, last, t_seen)
        first = min(t for t in still if t > last + 1e-6)
        assert first > last + STALE - PERIOD - 1e-6, (r, last, first)
        # and all through the hang, once the stop came (within 1 s of simulated time)
        hang = [t for t in odom if last + STALE + 1.0 <= t <= t_resume]
        assert hang and all(odom[t] == 0.0 for t in hang), r
        assert ros["stopped_s"][i] >= t_resume - (last + STALE + 1.0), r
        # recovery: the tracker's first measurement after the resume that is not from its
        # backlog (stamped at or after the resume) is answered with a drive command ...
        fresh = min(stamp for _, stamp in tracked if stamp >= t_resume - 1e-6)
        answers = [
            m.twist.linear.x
            for _, m in messages[f"/{r}/cmd_vel_stamped"]
            if abs(stamp_seconds(m.header.stamp) - fresh) < 1e-6
        ]
        assert answers and max(answers) > 0.0, (r, fresh, answers)
        # ... which drives the robot from the next step on, or the one after (the controller's
        # stop of that step may have come first); any later only by a late answer (a lock-step
        # miss: the simulator held the previous command one step longer)
        moving = min(t for t, v in odom.items() if t > fresh + 1e-6 and v > 0.0)
        assert moving - fresh <= PERIOD * (2 + ros["lockstep_misses"]) + 1e-6, (r, fresh, moving)
    assert ros["max_stopped_s"] == max(ros["stopped_s"])
    assert f"{max(ros['stopped_s']):.1f} s" in stderr
    assert "degraded: robots stood still" in stderr and "verdict=degraded" in stdout
