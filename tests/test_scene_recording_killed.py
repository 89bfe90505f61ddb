"""The scene of a ROS 2 recording survives a SIGKILL of the launcher: the recorder writes it at
every flush, so the readable part of the killed file carries /scene, /tf and /metrics up to its
last complete chunk, equal to the robots' odometry in the same file.

The kill is triggered on the recording's content (its scene has passed 3 s of simulated time),
never on wall time.
"""
# ruff: noqa: F811  (pytest fixtures imported from tests.ros_support)

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="needs circform[ros]")

from circform.ros import topic  # noqa: E402
from circform.ros.messages import pose_xyt  # noqa: E402
from circform.ros.recording import scan  # noqa: E402
from tests.ros_support import (  # noqa: E402, F401
    ROOT,
    launch_killed_once_recorded,
    processes,
    read_mcap,
    read_unfinished,
    run_circform,
    topic_reached,
)

FIG8 = ROOT / "examples" / "paper" / "fig8.toml"
N = 5  # robots of Fig. 8


def check_scene_against_odometry(messages: dict) -> int:
    """Every /scene frame's robot poses, /tf and |p| equal the odometry of that step."""
    odom: dict[int, dict[int, np.ndarray]] = {}
    for i in range(N):
        for _, msg in messages[topic(f"robot{i}", "odom")]:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            odom.setdefault(stamp, {})[i] = pose_xyt(msg.pose.pose)
    tf = dict(messages["/tf"])
    order = dict(messages["/metrics/order_parameter"])
    scene = messages["/scene"]
    # a step's scene, /tf and metrics are separate messages: the last complete chunk of a killed
    # file may end between them, so only the newest step may lack its /tf or metrics
    if scene and (scene[-1][0] not in tf or scene[-1][0] not in order):
        scene = scene[:-1]
    for log_time, markers in scene:
        truth = np.array([odom[log_time][i] for i in range(N)])  # a step of every robot
        bodies = {m.id: m for m in markers.markers if m.ns == "robots"}
        for i in range(N):
            assert bodies[i].pose.position.x == pytest.approx(truth[i, 0], abs=1e-12)
            assert bodies[i].pose.position.y == pytest.approx(truth[i, 1], abs=1e-12)
            frame = tf[log_time].transforms[i]
            assert frame.child_frame_id == f"robot{i}"
            assert frame.transform.translation.x == pytest.approx(truth[i, 0], abs=1e-12)
        p = abs(np.exp(1j * truth[:, 2]).mean())
        assert order[log_time].data == pytest.approx(p, abs=1e-12)
    return len(messages["/scene"])


def test_a_killed_recording_keeps_its_scene(processes, tmp_path):
    # the event: the recording on disk holds scene frames past 3 s of simulated time
    recording = launch_killed_once_recorded(
        processes, tmp_path / "out", lambda path: topic_reached(path, "/scene"), 3.0,
        *(str(FIG8), "--set", "sim.t_final=120", "--no-stop-on-convergence"),
    )  # fmt: skip
    assert not scan(recording).finished  # killed: no footer
    killed = read_unfinished(recording)
    frames = check_scene_against_odometry(killed)
    assert 1e-9 * killed["/scene"][-1][0] >= 3.0 and frames >= 30  # steps of 0.1 s
    stamps = [t for t, _ in killed["/scene"]]
    assert stamps == sorted(set(stamps))  # one frame per step, in time order
    # `circform ros recover` makes it a finished file whose scene every reader takes
    done = run_circform("ros", "recover", str(recording))
    assert done.returncode == 0, done.stderr
    recovered = read_mcap(recording)
    assert [t for t, _ in recovered["/scene"]] == stamps
    check_scene_against_odometry(recovered)
