"""The controller's logic and the message helpers, without ROS processes.

The ROS controller must compute exactly what the simulator computes from the same state: the
same law object on bearings the robot derives from its own pose and its neighbours' positions.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from circform.config import RunConfig
from circform.errors import ConfigError
from circform.graphs import complete, ring
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw
from circform.ros.control import ControllerCore, ControllerSettings, make_settings
from circform.ros.controller import PARAMETERS
from circform.ros.messages import message_definition, quaternion_yaw, yaw_quaternion
from circform.ros.params import REQUIRED, coerce
from circform.sensing import ideal_measurements
from circform.sim import random_initial_states
from tests.ros_support import ROOT


def core_for(law, n: int, i: int, table: np.ndarray, **kw) -> ControllerCore:
    names = tuple(f"robot{j}" for j in table[i] if j >= 0)
    return ControllerCore(ControllerSettings(f"robot{i}", names, law, 0.2, **kw))


@pytest.mark.parametrize(
    "law, graph",
    [
        (BearingOnlyLaw(0.2, 0.08), complete(5)),
        (BearingAvoidanceLaw(0.2, 0.08, 0.1, 1.45), complete(5)),
        (BearingAvoidanceLaw(-0.3, 0.05, 0.05, 1.0), ring(7)),
    ],
)
def test_controller_omega_equals_simulator_law(law, graph):
    rng = np.random.default_rng(7)
    x = random_initial_states(rng, 20, graph.n, arena=4.0, min_separation=0.2)
    table = graph.neighbor_table()
    expected = law(ideal_measurements(x, graph, with_range=law.needs_range))
    for b in range(20):
        for i in range(graph.n):
            core = core_for(law, graph.n, i, table)
            js = table[i][table[i] >= 0]
            assert core.measure(0.0, x[b, i], x[b, js, :2])
            v, omega, _ = core.command(0.0)
            assert v == 0.2
            assert omega == pytest.approx(expected[b, i], abs=1e-12)


def test_unseen_neighbour_is_an_invalid_slot():
    law = BearingAvoidanceLaw(0.2, 0.08, 0.1, 1.45)
    graph = complete(4)
    x = random_initial_states(np.random.default_rng(3), 1, 4, arena=3.0, min_separation=0.3)
    table = graph.neighbor_table()
    core = core_for(law, 4, 0, table)
    xy = x[0, table[0], :2].copy()
    xy[1] = np.nan
    core.measure(0.0, x[0, 0], xy)
    meas = ideal_measurements(x, graph, with_range=True)
    valid = meas.valid.copy()
    valid[0, 0, 1] = False
    expected = law.omega(meas.bearing[0, 0], valid[0, 0], meas.range[0, 0])
    assert core.command(0.0)[1] == pytest.approx(float(expected), abs=1e-12)


def test_commands_respect_limits():
    law = BearingOnlyLaw(0.2, 5.0)  # large gain: unsaturated |omega| would exceed the limit
    rng = np.random.default_rng(11)
    omegas = []
    for _ in range(200):
        x = rng.uniform(-2, 2, size=(4, 3))
        core = ControllerCore(
            ControllerSettings("r0", ("r1", "r2", "r3"), law, 0.2, omega_max=0.7, v_max=0.15)
        )
        core.measure(1.0, x[0], x[1:, :2])
        v, omega, _ = core.command(1.0)
        assert v == 0.15 and abs(omega) <= 0.7
        omegas.append(omega)
    assert max(np.abs(omegas)) == pytest.approx(0.7)  # the limit is reached, so it acts


def test_stale_stops_then_fresh_resumes():
    core = ControllerCore(
        ControllerSettings("r0", ("r1",), BearingOnlyLaw(0.2, 0.1), 0.2, stale_timeout_s=0.5)
    )
    assert core.command(0.0)[:2] == (0.0, 0.0)  # nothing measured yet
    assert core.measure(1.0, np.zeros(3), [[1.0, 0.0]])
    v, w, note = core.command(1.0)
    assert v == 0.2 and w != 0.0 and "resuming" in note
    assert core.command(1.5)[:2] == (0.2, w)  # exactly the timeout: still fresh
    v, w2, note = core.command(1.6)
    assert (v, w2) == (0.0, 0.0) and "0.600 s old" in note
    assert core.command(1.7) == (0.0, 0.0, None)  # logged once
    assert core.stats.stops == 1
    assert core.measure(1.8, np.zeros(3), [[1.0, 0.0]])
    v, _, note = core.command(1.8)
    assert v == 0.2 and "resuming" in note


def test_ticks_follow_measurement_time():
    core = ControllerCore(
        ControllerSettings("r0", ("r1",), BearingOnlyLaw(0.2, 0.1), 0.2, control_rate_hz=5.0)
    )
    stamps = np.round(np.arange(0, 2.0001, 0.1), 10)  # 10 Hz measurements, 5 Hz control
    due = [core.measure(t, np.zeros(3), [[1.0, 0.0]]) for t in stamps]
    assert [t for t, d in zip(stamps, due, strict=True) if d] == pytest.approx(stamps[::2])
    assert not core.measure(1.0, np.zeros(3), [[1.0, 0.0]])  # old stamp: ignored
    assert core.is_repeat(2.0) and not core.is_repeat(1.9)
    with pytest.raises(ConfigError, match="tracked.poses"):
        core.measure(3.0, np.zeros(3), [[1.0, 0.0], [2.0, 0.0]])


def parameters(**over) -> dict:
    p = {k: d for k, (_, d) in PARAMETERS.items() if d is not REQUIRED}
    p.update(robot="robot0", neighbors=["robot1", "robot2"])
    p.update(over)
    return p


@pytest.mark.parametrize(
    "over, field",
    [
        ({"kappa": -1.0}, "law.kappa"),
        ({"omega0": 0.0}, "law.omega0"),
        ({"law": "pid"}, "law.kind"),
        ({"control_rate": 0.0}, "control_rate"),
        ({"stale_timeout": -0.5}, "stale_timeout"),
        ({"neighbors": []}, "neighbors"),
        ({"neighbors": ["robot0"]}, "neighbors"),
        ({"robot": "0bad"}, "robot"),
        ({"v": 0.3, "v_max": 0.2}, "v"),
        ({"omega_max": 0.0}, "omega_max"),
    ],
)
def test_bad_settings_name_the_field(over, field):
    with pytest.raises(ConfigError) as err:
        make_settings(parameters(**over))
    assert err.value.field == field


def test_parameter_kinds():
    assert coerce("kappa", "float", 1) == 1.0
    assert coerce("edges", "int_list", [0, 1]) == [0, 1]
    for name, kind, value in [
        ("kappa", "float", "abc"),
        ("kappa", "float", True),
        ("robot", "str", ""),
        ("neighbors", "str_list", "robot1"),
        ("seed", "int", 1.5),
        ("sync", "bool", 1),
    ]:
        with pytest.raises(ConfigError, match=name):
            coerce(name, kind, value)


def test_fig8_parameters_build_the_config_law():
    from circform.ros.launch import LaunchOptions, node_parameters

    cfg = RunConfig.from_toml(ROOT / "examples" / "paper" / "fig8.toml")
    params = node_parameters(cfg, LaunchOptions())
    for i in range(5):
        p = {k: d for k, (_, d) in PARAMETERS.items() if d is not REQUIRED}
        p.update({k: v for k, v in params[f"robot{i}_controller"].items() if k in PARAMETERS})
        settings = make_settings(p)
        assert settings.law == cfg.make_law()
        assert settings.omega_max == 1.5 and settings.control_rate_hz == 10.0
        assert len(settings.neighbors) == 4 and f"robot{i}" not in settings.neighbors
    assert len(params["circform_fleet_sim"]["initial_poses"]) == 15


def test_yaw_quaternion_round_trip():
    for theta in np.linspace(-math.pi + 1e-9, math.pi, 101):
        assert quaternion_yaw(*yaw_quaternion(theta)) == pytest.approx(theta, abs=1e-15)


def test_message_definitions_parse_with_mcap_ros2():
    from mcap_ros2._dynamic import generate_dynamic

    for name in ("nav_msgs/Odometry", "geometry_msgs/Twist", "geometry_msgs/PoseArray"):
        text = message_definition(name)
        decoders = generate_dynamic(name, text)
        assert name in decoders
    odom = message_definition("nav_msgs/Odometry")
    for dep in ("std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Quaternion"):
        assert f"MSG: {dep}" in odom


def test_standstill_counts_time_stopped_after_the_first_move():
    from circform.ros.launch import standstill

    t = np.arange(11) * 0.1
    v = np.full((11, 3), 0.2)
    v[:3, 1] = 0.0  # robot 1 waits for its first command: not a stop
    v[4:7, 2] = 0.0  # robot 2 stopped for three steps
    v[5, 0] = 0.001  # robot 0 below 1% of v: stopped one step
    got = standstill(t, v, 0.2)
    assert got["stopped_s"] == pytest.approx([0.1, 0.0, 0.3])
    assert got["degraded"] and got["max_stopped_s"] == pytest.approx(0.3)
    assert not standstill(t, np.full((11, 3), 0.2), 0.2)["degraded"]
