"""ROS 2 camera: detections as messages, the controller's detections input, and a launch."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess

import numpy as np
import pytest

from circform.config import load_config
from circform.errors import ConfigError
from circform.ros.camera_node import camera_sensor, decode_detections, encode_detections
from circform.ros.control import ControllerCore, make_settings
from circform.ros.controller import PARAMETERS
from circform.trajectory import Trajectory
from tests.ros_support import (
    HANG_S,
    ROOT,
    WALL_S,
    circform_cmd,
    isolated_env,
    kill_tree,
    launch_report,
    observed_launch,
    start_launch,
)

FOV90 = ROOT / "examples" / "cameras" / "fov90.toml"


def test_detections_round_trip_and_empty_slots():
    bearing = np.array([0.3, -1.2, 0.0])
    valid = np.array([True, True, False])
    rng = np.array([1.5, 2.5, np.inf])
    rows = encode_detections(bearing, valid, rng)
    assert rows[2] == (0.0, pytest.approx(math.nan, nan_ok=True), 0.0)
    b, v, r = decode_detections(rows)
    np.testing.assert_array_equal(v, valid)
    np.testing.assert_array_equal(b[v], bearing[v])
    np.testing.assert_array_equal(r, rng)
    _, v2, r2 = decode_detections(encode_detections(bearing, valid, None))
    assert np.all(np.isinf(r2)) and v2.tolist() == valid.tolist()
    # an empty slot's bearing is not read; a detection's must be a number
    assert decode_detections([(math.nan, math.nan, 0.0)])[1].tolist() == [False]


@pytest.mark.parametrize(
    ("row", "field", "value"),
    [
        ((math.nan, 1.0, 1.0), "position.x", "nan"),
        ((math.inf, math.nan, 1.0), "position.x", "inf"),
        ((0.3, -1.0, 1.0), "position.y", "-1.0"),
        ((0.3, 0.0, 1.0), "position.y", "0.0"),
        ((0.3, -math.inf, 1.0), "position.y", "-inf"),
        ((0.3, math.nan, 0.5), "position.z", "0.5"),
        ((0.3, math.nan, math.nan), "position.z", "nan"),
    ],
)
def test_a_detection_that_breaks_the_encoding_is_refused_not_a_missing_neighbour(row, field, value):
    good = (0.1, math.nan, 1.0)
    with pytest.raises(ConfigError) as err:
        decode_detections([good, row])
    assert err.value.field == f"detections.poses[1].{field}"
    assert str(err.value.value) == value


def test_a_refused_detection_message_changes_nothing_in_the_controller():
    """The node logs the error and drops the message: no tick, the stored detections stay."""
    core = ControllerCore(settings("bearing_only", law_params=""))
    rows = [(0.4, math.nan, 1.0)]
    assert core.measure_detections(0.0, *decode_detections(rows))
    before = core.omega()
    with pytest.raises(ValueError, match=r"poses\[0\]\.position\.x: got nan"):
        core.measure_detections(0.1, *decode_detections([(math.nan, math.nan, 1.0)]))
    assert core.stamp_s == 0.0 and core.omega() == before


def settings(law: str, **extra):
    p = {name: default for name, (_, default) in PARAMETERS.items()}
    p.update(robot="robot0", neighbors=["robot1"], law=law, **extra)
    return make_settings(p)


def test_controller_takes_detections_through_the_same_law():
    s = settings("bearing_pursuit", kappa=0.5, law_params=json.dumps({"n": 5, "omega_search": 1.0}))
    core = ControllerCore(s)
    bearing = np.radians([50.0, 100.0, 0.0, 0.0])
    valid = np.array([True, True, False, False])
    assert core.measure_detections(0.0, bearing, valid, np.full(4, np.inf))
    expected = s.law.omega(bearing[None, None], valid[None, None])[0, 0]
    assert core.omega() == pytest.approx(expected)
    assert core.omega() == pytest.approx(0.2 + 0.5 * math.radians(50.0 - 36.0))
    assert not core.measure_detections(0.0, bearing, valid, np.full(4, np.inf))  # same stamp
    core.measure_detections(0.1, bearing, np.zeros(4, bool), np.full(4, np.inf))
    assert core.omega() == 1.0  # nobody seen: the search turn


def test_launch_parameters_put_the_camera_node_in_place_of_the_tracker():
    from circform.ros.launch import LaunchOptions, node_parameters

    cfg = load_config(FOV90)
    params = node_parameters(cfg, LaunchOptions())
    assert "circform_tracker" not in params and "circform_camera" in params
    cam = params["circform_camera"]
    assert json.loads(cam["camera"])["fov_deg"] == 90.0 and cam["with_range"] is False
    assert camera_sensor(cam["camera"], cam["speed"]).camera.yaw_deg == 36.0
    assert all(
        p["input"] == "detections" for name, p in params.items() if name.endswith("_controller")
    )
    plain = node_parameters(load_config(ROOT / "examples" / "paper" / "fig8.toml"), LaunchOptions())
    assert "circform_tracker" in plain and "circform_camera" not in plain
    with pytest.raises(ConfigError, match="camera"):
        camera_sensor("[1, 2]", 0.2)


def test_camera_launch_converges_as_circform_run_does(tmp_path):
    text = FOV90.read_text().replace("t_final = 600.0", "t_final = 80.0")
    config = tmp_path / "fov90_short.toml"
    config.write_text(text)
    env, claim = isolated_env(tmp_path / "roslog")
    try:
        ros = start_launch(
            env,
            *(str(config), "--out", str(tmp_path / "ros"), "--lockstep-timeout", "5"),
            *("--wall-timeout", str(WALL_S)),
        )
        try:
            _, stderr = ros.communicate(timeout=WALL_S + HANG_S)
        finally:
            kill_tree(ros)
        assert ros.returncode == 0, launch_report(ros, stderr, tmp_path / "ros")
        sim = subprocess.run(
            circform_cmd(
                "run", str(config), "--out", str(tmp_path / "run"), "--no-plots", "--quiet"
            ),
            env=env,
            capture_output=True,
            text=True,
            timeout=HANG_S,
        )
    finally:
        claim.release()
    summary = json.loads((tmp_path / "ros" / "summary.json").read_text())
    assert sim.returncode == 0, sim.stderr
    run = json.loads((tmp_path / "run" / "summary.json").read_text())
    run = run[0] if isinstance(run, list) else run
    assert summary["converged"] and run["converged"]
    assert summary["convergence_time_s"] == pytest.approx(run["convergence_time_s"], abs=2.0)


STALL_S = 3.0
"""Wall seconds the camera node is stopped for: 6 lock-step timeouts (0.5 s), and 6 times the
controllers' stale timeout if simulated time ran on meanwhile."""


def test_a_stalled_camera_node_holds_the_clock_and_the_run_is_unchanged(tmp_path):
    """Lock-step includes the camera node: stopped (SIGSTOP) at t = 3 s for longer than the
    lock-step timeout, it is waited for; simulated time stands still (the stall's length is wall
    time, because that is what it must not turn into), no step is missed, no robot stops, and the
    run equals ``circform run`` of the config.

    Before, the fleet simulator waited for the controllers only: they had no detections to
    answer, so it missed steps and the robots then stood still (stale detections)."""
    text = FOV90.read_text().replace("t_final = 600.0", "t_final = 40.0")
    config = tmp_path / "fov90_short.toml"
    config.write_text(text)
    out = tmp_path / "ros"
    with observed_launch(
        tmp_path,
        *(str(config), "--out", str(out), "--no-stop-on-convergence"),
        *("--measurement-timeout", "60", "--wall-timeout", str(WALL_S)),
    ) as launch:
        ros, observer = launch.proc, launch.observer
        camera = launch.processes["nodes"]["circform_camera"]
        sim = launch.processes["nodes"]["circform_fleet_sim"]
        observer.wait_clock(3.0)
        os.kill(sim, signal.SIGSTOP)  # the clock stands still while the fault goes in
        try:
            os.kill(camera, signal.SIGSTOP)
        finally:
            os.kill(sim, signal.SIGCONT)
        try:
            # the first half of the stall: the simulator may take the step whose detections
            # were out before the stop, and this observer takes what was in flight (it may
            # lag: a clock read after a 0.2 s wall wait was the verdict once, too early)
            observer.spin_until(lambda: False, STALL_S / 2)
            before = observer.clock_s
            observer.spin_until(lambda: False, STALL_S / 2)
            during = observer.clock_s
        finally:
            os.kill(camera, signal.SIGCONT)
        observer.close()  # before the launch ends (Observer)
        _, stderr = ros.communicate(timeout=WALL_S + HANG_S)
        assert ros.returncode == 0, launch_report(ros, stderr, out)
        sim_run = subprocess.run(
            circform_cmd("run", str(config), "--out", str(tmp_path / "run"), "--no-plots"),
            env=launch.env,
            capture_output=True,
            text=True,
            timeout=HANG_S,
        )
    assert sim_run.returncode == 0, sim_run.stderr
    # the clock stood still through the second half of the stall (no step without the camera)
    assert during == before and before >= 3.0, (before, during)
    ros_summary = json.loads((out / "summary.json").read_text())["ros"]
    assert ros_summary["lockstep_misses"] == 0 and ros_summary["measured_misses"] == 0
    assert ros_summary["verdict"] == "ok" and ros_summary["max_stopped_s"] == 0.0
    got, want = (
        Trajectory.load(out / "trajectory.npz"),
        Trajectory.load(tmp_path / "run" / "trajectory.npz"),
    )
    steps_got, steps_want = np.rint(got.t * 10).astype(int), np.rint(want.t * 10).astype(int)
    common, i_got, i_want = np.intersect1d(steps_got, steps_want, return_indices=True)
    assert common[-1] == 400 and len(common) == len(steps_want)
    np.testing.assert_allclose(got.x[0, i_got], want.x[0, i_want], rtol=0, atol=1e-9)
