"""Node start-up with real rclpy: a bad parameter is one clear line and exit status 2."""
# ruff: noqa: F811  (pytest fixtures imported from tests.ros_support)

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.ros_support import circform_cmd, ros_env  # noqa: F401

GOOD = ["-p", "robot:=robot0", "-p", "neighbors:=[robot1, robot2]"]


def run_node(module: str, env: dict, *ros_args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", f"circform.ros.{module}", "--ros-args", *ros_args]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize(
    "module, args, expected",
    [
        ("controller", [*GOOD, "-p", "kappa:=-0.5"], "law.kappa: got -0.5"),
        ("controller", [*GOOD, "-p", "kappa:=abc"], "kappa: got 'abc'; expected a number"),
        ("controller", [*GOOD, "-p", "stale_timeout:=0.0"], "stale_timeout: got 0.0"),
        ("controller", ["-p", "robot:=robot0"], "neighbors: got None; required parameter"),
        ("tracker", ["-p", "robots:=[a, b]", "-p", "graph:=star"], "graph.kind: got 'star'"),
        (
            "fleet_sim",
            ["-p", "robots:=[a, b]", "-p", "initial_poses:=[0.0, 1.0]"],
            "initial_poses: got [0.0, 1.0]; expected 3 x 2 finite numbers",
        ),
    ],
)
def test_bad_parameter_exits_2_with_one_line(ros_env, module, args, expected):
    done = run_node(module, ros_env, *args)
    assert done.returncode == 2, done.stderr
    lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, done.stderr
    prog = {"controller": "circform-controller", "tracker": "circform-tracker"}.get(
        module, "circform-fleet-sim"
    )
    assert lines[0].startswith(f"{prog}: error: ") and expected in lines[0], lines[0]
    assert "Traceback" not in done.stdout + done.stderr


def test_launch_with_bad_config_is_one_line(ros_env, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[robots]\nn = 5\nv = 0.2\n[law]\nkind = "bearing_only"\nomega0 = 0.2\n'
        "kappa = -1.0\n[sim]\nt_final = 10.0\n"
    )
    done = subprocess.run(
        circform_cmd("ros", "launch", str(bad), "--out", str(tmp_path / "o")),
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [done.stderr.strip()]
    assert done.stderr.startswith("circform: error: law.kappa")


BLOCK_RCLPY = (
    "import sys; sys.modules['rclpy'] = None; "  # as if the 'ros' extra were not installed
    "from circform.ros.{module} import main; raise SystemExit(main())"
)


@pytest.mark.parametrize("module", ["controller", "tracker", "fleet_sim"])
def test_console_scripts_name_the_missing_extra(module):
    done = subprocess.run(
        [sys.executable, "-c", BLOCK_RCLPY.format(module=module)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert done.stderr.strip().endswith('pip install "circform[ros]"'), done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
