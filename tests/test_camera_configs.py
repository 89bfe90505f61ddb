"""Camera configs: the registry kinds, their keys, and the shipped examples converge."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from circform.analysis.metrics import convergence
from circform.config import RunConfig, load_config, run_config
from circform.errors import ConfigError
from circform.laws import LAWS
from circform.laws.bearing_pursuit import BearingPursuitLaw
from circform.sensing import SENSORS
from circform.sensing.camera import CameraSensor

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "cameras"


def test_registered_kinds():
    assert SENSORS.resolve("camera") is CameraSensor
    assert LAWS.resolve("bearing_pursuit") is BearingPursuitLaw


def test_config_builds_camera_and_law():
    cfg = load_config(EXAMPLES / "fov90.toml")
    sensor, law = cfg.make_sensor(), cfg.make_law()
    assert isinstance(sensor, CameraSensor) and sensor.identity == "anonymous"
    assert sensor.camera.fov_deg == 90.0 and sensor.camera.yaw_deg == 36.0
    assert law.n == 5 and law.target_bearing == pytest.approx(np.pi / 5)
    raw = cfg.to_dict()
    raw["sensing"]["offset_m"] = [0.05, 0.0]
    assert RunConfig.from_dict(raw).make_sensor().camera.offset_m == (0.05, 0.0)


@pytest.mark.parametrize(
    "key, value, field",
    [
        ("fov_dge", 90.0, "sensing.fov_dge"),
        ("lens", "fisheye", "sensing.lens"),
        ("fov_deg", 200.0, "sensing.fov_deg"),
        ("identity", "telepathy", "sensing.identity"),
        ("offset_m", 0.1, "sensing.offset_m"),
    ],
)
def test_bad_camera_keys_name_the_field(key, value, field):
    raw = load_config(EXAMPLES / "fov90.toml").to_dict()
    raw["sensing"][key] = value
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        RunConfig.from_dict(raw).make_sensor()


def test_pursuit_n_is_the_run_robot_count():
    raw = load_config(EXAMPLES / "fov90.toml").to_dict()
    raw["law"]["n"] = 4  # n is the run's robots.n
    with pytest.raises(ConfigError, match=r"law\.n"):
        RunConfig.from_dict(raw).make_law()
    raw["law"]["n"] = 5
    assert RunConfig.from_dict(raw).make_law().n == 5
    raw["law"]["bogus"] = 1
    with pytest.raises(ConfigError, match=r"law\.bogus"):
        RunConfig.from_dict(raw).make_law()


@pytest.mark.parametrize(
    "name, seeds",
    [
        ("fov90", 6),
        ("fov90_avoid", 6),
        ("fov270_avoid", 4),
        ("fov60", 4),
        ("fov180_complete", 6),
        ("fov180_law21", 4),
        ("ring_markers", 3),
    ],
)
def test_shipped_camera_configs_converge_over_several_seeds(name, seeds):
    cfg = load_config(EXAMPLES / f"{name}.toml")
    seeded = cfg.with_overrides({"init.batch": seeds})
    traj = run_config(seeded)
    conv = convergence(
        traj.t, traj.x, v=cfg.v, omega0=cfg.make_law().omega0, criteria=cfg.criteria()
    )
    assert conv["converged"].all(), conv["convergence_time_s"]


def test_every_camera_example_is_tested():
    tested = {
        "fov90",
        "fov90_avoid",
        "fov270_avoid",
        "fov60",
        "fov180_complete",
        "fov180_law21",
        "ring_markers",
    }
    assert {p.stem for p in EXAMPLES.glob("*.toml")} == tested


def test_analyze_camera_prints_the_linearisation(capsys):
    from circform.cli.main import main

    assert main(["analyze", "camera", str(EXAMPLES / "fov90.toml")]) == 0
    out = capsys.readouterr().out
    assert "verdict stable" in out and "decay rate +0.1000/s" in out
    assert "stable for kappa > 0.0763" in out
    assert main(["analyze", "camera", str(EXAMPLES / "fov180_complete.toml"), "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["verdict"] == "stable" and row["visible"] == 4
    assert main(["analyze", "camera", str(EXAMPLES / "fov90_avoid.toml")]) == 0
    out = capsys.readouterr().out  # the avoidance is silent at the pentagon: same linearisation
    assert "pursuit_avoidance" in out and "decay rate +0.1000/s" in out
    assert "stable for kappa > 0.0763" in out and "nearest field-of-view edge 9.0 deg" in out
    assert main(["analyze", "camera", str(EXAMPLES.parent / "paper" / "fig8.toml")]) == 2
