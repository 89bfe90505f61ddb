"""ROS 2 camera: detections as messages, the controller's detections input, and a launch."""

from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest

from circform.config import load_config
from circform.errors import ConfigError
from circform.ros.camera_node import camera_sensor, decode_detections, encode_detections
from circform.ros.control import ControllerCore, make_settings
from circform.ros.controller import PARAMETERS
from tests.ros_support import ROOT, circform_cmd, isolated_env, kill_tree, start_launch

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
    assert decode_detections([(math.nan, 1.0, 1.0)])[1].tolist() == [False]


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
            *("--wall-timeout", "200"),
        )
        try:
            _, stderr = ros.communicate(timeout=260)
        finally:
            kill_tree(ros)
        assert ros.returncode == 0, stderr
        sim = subprocess.run(
            circform_cmd(
                "run", str(config), "--out", str(tmp_path / "run"), "--no-plots", "--quiet"
            ),
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        claim.release()
    summary = json.loads((tmp_path / "ros" / "summary.json").read_text())
    assert sim.returncode == 0, sim.stderr
    run = json.loads((tmp_path / "run" / "summary.json").read_text())
    run = run[0] if isinstance(run, list) else run
    assert summary["converged"] and run["converged"]
    assert summary["convergence_time_s"] == pytest.approx(run["convergence_time_s"], abs=2.0)
