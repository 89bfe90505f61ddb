"""`circform ros launch` on simulated time: Fig. 8 through real ROS 2 nodes equals `circform run`.

Why the comparison can be tight: the fleet simulator steps in lock-step with the controllers (it
waits for every robot's answer to the odometry it just published), the tracker is noise-free, and
each controller calls the simulator's own law object, so the ROS run is the sampled-data loop of
`circform run` (integrator "sampled", the exact arc). What differs is round-off: the controllers
see their heading through a quaternion (sin/cos of the half angle, then atan2), about 1e-16 rad.
Tolerance: 1e-6 m and rad on every state of the run when no lock-step wait timed out. If one did
(a command later than --lockstep-timeout on an overloaded machine, so the robot held its previous
command for one more step: DDS timing), the runs differ by a few millimetres per late step; then
only the outcome must match: both converge, same convergence time within 2 s, same final order
parameter and centre spread within the convergence tolerances.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from circform.analysis.summary import SUMMARY_KEYS
from circform.angles import wrap
from circform.trajectory import Trajectory
from tests.ros_support import ROOT, assert_nodes_ended_cleanly, launch_and_run, read_mcap

FIG8 = ROOT / "examples" / "paper" / "fig8.toml"
EXACT_TOL = 1e-6


@pytest.fixture(scope="module")
def fig8(tmp_path_factory):
    """Fig. 8 through `circform ros launch` (stops on convergence) and through `circform run`."""
    out = tmp_path_factory.mktemp("fig8")
    stdout = launch_and_run(
        out, FIG8, "--lockstep-timeout", "5", "--wall-timeout", "240", timeout=300, run_timeout=120
    )
    return out, stdout


def test_fig8_converges_and_matches_circform_run(fig8):
    out, stdout = fig8
    summary = json.loads((out / "ros" / "summary.json").read_text())
    reference = json.loads((out / "run" / "summary.json").read_text())
    assert set(SUMMARY_KEYS) <= set(summary)
    assert summary["ros"]["stopped_because"] == "converged"
    assert summary["converged"] and reference["converged"]
    ros = Trajectory.load(out / "ros" / "trajectory.npz")
    run = Trajectory.load(out / "run" / "trajectory.npz")
    dt = 0.1
    steps = np.rint(ros.t / dt).astype(int)
    np.testing.assert_allclose(ros.t, steps * dt, atol=1e-9)
    assert steps[0] == 0 and np.all(np.diff(steps) == 1), "every step recorded, from t = 0"
    diff = ros.x[0] - run.x[0, steps]
    diff[..., 2] = wrap(diff[..., 2])
    worst = float(np.abs(diff).max())
    if summary["ros"]["lockstep_misses"] == 0:
        assert worst < EXACT_TOL, f"max state difference {worst}"
        np.testing.assert_allclose(ros.omega[0, :-1], run.omega[0, steps[:-1]], atol=EXACT_TOL)
    # the outcome, in every case
    assert abs(summary["convergence_time_s"] - reference["convergence_time_s"]) <= 2.0
    # the ROS run stopped once the dwell of 10 s was met, well before t_final; the trajectory
    # ends at the sample the launcher decided on (the run went on a little: machine speed), so
    # the summary's convergence is the one that stopped the run
    assert summary["convergence_time_s"] + 10.0 <= ros.t[-1] < 200.0
    assert summary["final_order_parameter"] <= 0.05
    assert summary["final_center_spread_m"] <= 0.1
    assert summary["potential_energy_monotone"] == reference["potential_energy_monotone"]
    assert "converged=True" in stdout


def test_fig8_summary_reports_rates_and_latency(fig8):
    out, _ = fig8
    ros = json.loads((out / "ros" / "summary.json").read_text())["ros"]
    rates = ros["message_rates"]
    # one odometry, one tracked set and one command per robot and step (10 Hz of sim time)
    for kind in ("odom", "tracked", "cmd_vel"):
        assert rates[kind]["per_robot_sim_hz"] == pytest.approx(10.0, rel=0.05), kind
    achieved = ros["control_rate_hz"]["achieved_sim"]
    assert len(achieved) == 5 and all(r == pytest.approx(10.0, rel=0.05) for r in achieved)
    latency = ros["command_latency_ms"]
    assert 0.0 < latency["mean"] <= latency["max"]
    assert ros["loop_latency_ms"]["mean"] > 0.0
    assert ros["stops"] == [0, 0, 0, 0, 0]
    assert_nodes_ended_cleanly(ros, out / "ros" / "logs")


def test_fig8_mcap_holds_every_robot_topic(fig8):
    out, _ = fig8
    messages = read_mcap(out / "ros" / "recording.mcap")
    traj = Trajectory.load(out / "ros" / "trajectory.npz")
    steps = len(traj.t)
    for i in range(5):
        odom = messages[f"/robot{i}/odom"]
        cmd = messages[f"/robot{i}/cmd_vel"]
        assert len(odom) >= steps and len(cmd) >= steps - 1
        assert all(m.linear.x == pytest.approx(0.2) for _, m in cmd)
        assert all(abs(m.angular.z) <= 1.5 for _, m in cmd)
        # the recorded ground truth is the trajectory's, stamp for stamp
        by_stamp = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: m for _, m in odom}
        for k in (0, steps // 2, steps - 1):
            m = by_stamp[int(round(traj.t[k] * 1e9))]
            got = [m.pose.pose.position.x, m.pose.pose.position.y]
            np.testing.assert_allclose(got, traj.x[0, k, i, :2], atol=1e-12)
        assert f"/robot{i}/tracked" in messages
    assert "/clock" in messages
    # log times are simulated time: the recording holds the trajectory's steps, then what came
    # until the fleet simulator stopped (at most its recorder_lag, 2 s, ahead of the recorder)
    last = max(t for msgs in messages.values() for t, _ in msgs) * 1e-9
    assert traj.t[-1] - 0.1 <= last <= traj.t[-1] + 10.0
