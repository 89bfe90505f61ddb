"""`circform ros launch` with `[plant] kind = "mujoco"`: the unchanged controller nodes drive
MuJoCo bodies in the fleet simulator, and Fig. 8 converges as under `circform run`.

The fleet simulator builds the run config's actuator and plant (circform.ros.fleet_engine) and
steps them in lock-step with the controllers, so the ROS run is the sampled-data loop of
`circform run` on the same physics. What differs is round-off in the controllers' heading (a
quaternion round trip, ~1e-16 rad) and, on an overloaded machine, a lock-step wait that timed out.
So the outcome must match: both converge, convergence times within 2 s, no contact.

Contacts are data through ROS too: the fleet simulator publishes every robot-robot contact on
``/fleet_sim/contacts``, the launcher records them into ``trajectory.npz`` and ``summary.json``
as ``circform run`` does (a head-on pair under law (17) collides, in both, at the same step).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("mujoco")

from circform.ros.fleet_engine import FleetEngine  # noqa: E402
from circform.trajectory import Trajectory  # noqa: E402
from tests.ros_support import HANG_S, ROOT, WALL_S, launch_and_run, read_mcap  # noqa: E402

FIG8 = ROOT / "examples" / "physics" / "fig8.toml"


def test_engine_without_config_is_the_kinematic_arc():
    x0 = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 1.0]]])
    engine = FleetEngine(x0, 0.1, omega_max=1.0)
    engine.step(np.array([0.2, 0.2]), np.array([0.5, 3.0]))
    from circform.dynamics import arc_step

    expected = arc_step(x0, np.array([[0.5, 1.0]]), np.array([[0.2, 0.2]]), 0.1)
    np.testing.assert_array_equal(engine.x, expected)
    np.testing.assert_array_equal(engine.odometry[0], [[0.2, 0.5], [0.2, 1.0]])


def test_engine_with_a_mujoco_config_drives_bodies():
    from circform.config import RunConfig

    cfg = RunConfig.from_toml(FIG8)
    x0 = cfg.initial_states()
    engine = FleetEngine(x0, 0.1, run_config=json.dumps(cfg.to_dict()))
    assert engine.kind == "mujoco"
    for _ in range(10):
        engine.step(np.full(5, 0.2), np.full(5, 0.2))
    moved = np.linalg.norm(engine.x[0, :, :2] - x0[0, :, :2], axis=-1)
    assert np.all((moved > 0.15) & (moved < 0.2))  # 1 s at 0.2 m/s, from rest
    assert engine.odometry[0, :, 0] == pytest.approx(0.2, rel=0.01)


def test_engine_stops_a_robot_whose_command_went_stale():
    """The fleet simulator hands the engine zero for a stale command: the wheels servo to rest."""
    from circform.config import RunConfig

    cfg = RunConfig.from_toml(FIG8)
    engine = FleetEngine(cfg.initial_states(), 0.1, run_config=json.dumps(cfg.to_dict()))
    for _ in range(10):
        engine.step(np.full(5, 0.2), np.zeros(5))
    moving = engine.x.copy()
    for _ in range(6):  # brakes (0.5 N m: 2.5 m/s^2) and rocks on its casters for ~0.5 s
        engine.step(np.zeros(5), np.zeros(5))
    rest = engine.x.copy()
    engine.step(np.zeros(5), np.zeros(5))
    assert np.abs(engine.odometry).max() < 1e-4
    assert np.abs(engine.x - rest)[..., :2].max() < 1e-5
    assert np.abs(rest - moving)[..., :2].max() < 0.03  # it coasted at most 3 cm


@pytest.fixture(scope="module")
def fig8(tmp_path_factory):
    out = tmp_path_factory.mktemp("fig8_mujoco")
    launch_and_run(
        out,
        FIG8,
        *("--lockstep-timeout", "20", "--wall-timeout", str(WALL_S)),
        timeout=WALL_S + HANG_S,
        run_timeout=HANG_S,
    )
    return out


def test_ros_launch_with_mujoco_converges_on_fig8(fig8):
    summary = json.loads((fig8 / "ros" / "summary.json").read_text())
    reference = json.loads((fig8 / "run" / "summary.json").read_text())
    diagnosis = {k: summary[k] for k in ("convergence_time_s", "final_center_spread_m", "contacts")}
    diagnosis.update({k: v for k, v in summary["ros"].items() if not isinstance(v, dict | list)})
    assert summary["ros"]["stopped_because"] == "converged", diagnosis
    assert summary["converged"] and reference["converged"]
    assert abs(summary["convergence_time_s"] - reference["convergence_time_s"]) <= 2.0
    assert reference["contacts"] == 0
    ros = Trajectory.load(fig8 / "ros" / "trajectory.npz")
    assert ros.x.shape[2] == 5 and np.all(np.isfinite(ros.x))
    topics = read_mcap(fig8 / "ros" / "recording.mcap")
    assert not topics.get("/fleet_sim/contacts")  # Fig. 8 under law (21): nobody touches
    # ... and the summary says so as `circform run` does: zero contacts, not "no contact model"
    assert summary["contacts"] == 0 and summary["contact_time_s"] == 0.0
    assert ros.contacts is not None and len(ros.contacts) == 0


HEAD_ON = """
name = "head_on_mujoco"
[robots]
profile = "{profile}"
n = 2
v = 0.2
[sensing]
kind = "ideal"
[plant]
kind = "mujoco"
[graph]
kind = "complete"
[law]
kind = "bearing_only"
omega0 = 0.2
kappa = 0.08
[sim]
integrator = "sampled"
dt = 0.1
control_dt = 0.1
t_final = 5.0
[init]
states = [[[-0.3, 0.0, 0.0], [0.3, 0.0, 3.141592653589793]]]
"""
"""Two Scarabs 0.36 m apart between their shells, driving at each other under law (17)."""


def test_ros_launch_records_the_contacts_of_a_head_on_pair(tmp_path):
    config = tmp_path / "head_on.toml"
    profile = (ROOT / "examples" / "robots" / "scarab.toml").read_text()
    (tmp_path / "scarab.toml").write_text(profile)  # a profile lives beside its config
    config.write_text(HEAD_ON.format(profile="scarab.toml"))
    launch_and_run(
        tmp_path,
        config,
        *("--lockstep-timeout", "20", "--no-stop-on-convergence", "--wall-timeout", str(WALL_S)),
        timeout=WALL_S + HANG_S,
        run_timeout=HANG_S,
    )
    summary = json.loads((tmp_path / "ros" / "summary.json").read_text())
    reference = json.loads((tmp_path / "run" / "summary.json").read_text())
    ros_traj = Trajectory.load(tmp_path / "ros" / "trajectory.npz")
    run_traj = Trajectory.load(tmp_path / "run" / "trajectory.npz")
    # they collide and keep pushing: one contact event, in both runs, from the same step on
    assert reference["contacts"] == 1 and summary["contacts"] == 1, (summary, reference)
    assert summary["contact_time_s"] == pytest.approx(reference["contact_time_s"], abs=0.1 + 1e-9)
    first_ros, first_run = ros_traj.contacts[0], run_traj.contacts[0]
    assert (first_ros["trial"], first_ros["i"], first_ros["j"]) == (0, 0, 1)
    assert first_ros["t"] == pytest.approx(first_run["t"], abs=1e-9)
    assert first_ros["impulse"] == pytest.approx(first_run["impulse"], rel=1e-3)
    assert summary["max_contact_impulse_Ns"] == pytest.approx(
        reference["max_contact_impulse_Ns"], rel=0.01
    )
    # every contact row the recording holds is in the trajectory, and only those
    rows = [
        m.data for _, m in read_mcap(tmp_path / "ros" / "recording.mcap")["/fleet_sim/contacts"]
    ]
    flat = np.concatenate(rows).reshape(-1, 4)
    flat = flat[flat[:, 0] <= ros_traj.t[-1] + 1e-9]
    np.testing.assert_allclose(ros_traj.contacts["t"], flat[:, 0])
    np.testing.assert_allclose(ros_traj.contacts["impulse"], flat[:, 3])
    assert np.all(ros_traj.contacts["t"] <= 5.0 + 1e-9)
