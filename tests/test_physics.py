"""The MuJoCo plant: bodies, wheels on torque-limited servos, contacts (issue 12)."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("mujoco")

from circform.analysis.contacts import contact_events  # noqa: E402
from circform.config import RunConfig, run_config  # noqa: E402
from circform.config_files import read_toml_file  # noqa: E402
from circform.errors import ConfigError  # noqa: E402
from circform.graphs import complete  # noqa: E402
from circform.laws import BearingOnlyLaw  # noqa: E402
from circform.plants import PLANTS  # noqa: E402
from circform.plants import mujoco as mujoco_plant  # noqa: E402
from circform.plants.mujoco import MujocoPlant  # noqa: E402
from circform.plants.mujoco_model import MujocoSettings, body_from_sections  # noqa: E402
from circform.sim import simulate  # noqa: E402

from .conftest import ROOT  # noqa: E402

PHYSICS = ROOT / "examples" / "physics"
PROFILE = read_toml_file(ROOT / "examples" / "robots" / "scarab.toml")
SCARAB = body_from_sections(PROFILE["body"], PROFILE["actuation"])
"""The Scarab of the paper as its robot profile describes it (one source for its numbers)."""
# 1% of the Scarab's mass, a flat body (it cannot tip), ample friction, no drive losses, stiff
# servos and stiff contacts: the limit in which the robot is the kinematic unicycle
LIGHT = dataclasses.replace(SCARAB, mass_kg=0.08, wheel_mass_kg=0.002, height_m=0.06)
IDEAL = MujocoSettings(
    timestep_s=0.002,
    contact_timeconst_s=0.004,
    floor_friction=1.0,
    motor_gain_nms=0.05,
    motor_torque_max_nm=0.005,
    drive_damping_nms=0.0,
    drive_friction_nm=0.0,
    drive_armature_kgm2=2e-5,
    threads=1,
)


def drive_circle(body, settings, *, v=0.2, omega=0.2, t_final=40.0, dt=0.1):
    """Two robots far apart on a held command; robot 0's traced circle after 10 s."""
    plant = MujocoPlant(body, settings)
    x0 = np.array([[[1.0, 0.0, math.pi / 2], [-4.0, -4.0, 0.0]]])
    plant.reset(x0, rng=np.random.default_rng(0))
    command = np.broadcast_to([v, omega], (1, 2, 2)).copy()
    poses, odometry = [], []
    for _ in range(round(t_final / dt)):
        step = plant.step(command, dt)
        poses.append(step.x[0, 0])
        odometry.append(step.odometry[0, 0])
    xs, odo = np.array(poses[100:]), np.array(odometry[100:])
    # least-squares circle through the samples: x^2 + y^2 + D x + E y + F = 0
    a = np.c_[xs[:, 0], xs[:, 1], np.ones(len(xs))]
    d, e, _ = np.linalg.lstsq(a, -(xs[:, 0] ** 2 + xs[:, 1] ** 2), rcond=None)[0]
    radius = np.hypot(xs[:, 0] + d / 2, xs[:, 1] + e / 2)
    rate = np.polyfit(np.arange(len(xs)) * dt, np.unwrap(xs[:, 2]), 1)[0]
    return {
        "radius_error_m": float(np.abs(radius - v / omega).max()),
        "rate_error": float(rate / omega - 1),
        "odometry_error": float(np.abs(odo - [v, omega]).max()),
        "tilt_rad": float(plant.tilt().max()),
    }


def test_stiff_light_robot_follows_the_kinematic_circle():
    got = drive_circle(LIGHT, IDEAL)
    # the traced circle is v/omega = 1 m to 1 mm; it turns at omega to 0.05%; the encoders read
    # the command to 0.1%; the body stays level
    assert got["radius_error_m"] < 1e-3, got
    assert abs(got["rate_error"]) < 5e-4, got
    assert got["odometry_error"] < 2e-4, got
    assert got["tilt_rad"] < 1e-3, got


def test_scarab_differs_from_the_unicycle_by_the_measured_amount():
    """docs/ROBOTS.md ("Physics") reports these numbers; they are measured, not tolerances."""
    got = drive_circle(SCARAB, MujocoSettings(threads=1))
    # an 8 kg robot on soft contacts and servos with drive friction: the circle keeps its radius
    # to 1 mm (speed and turn rate shrink together) and is driven 0.12% slower (servo droop
    # under drive friction, and the wheels' sinking into the soft floor, ~0.1 mm)
    assert got["radius_error_m"] < 2e-3, got
    assert -2e-3 < got["rate_error"] < -5e-4, got
    assert got["odometry_error"] < 1e-3, got
    assert got["tilt_rad"] < 2e-3, got


def config(name: str, **overrides) -> RunConfig:
    cfg = RunConfig.from_toml(PHYSICS / f"{name}.toml")
    return cfg.with_overrides(overrides) if overrides else cfg


@pytest.fixture(scope="module")
def fig8():
    return run_config(config("fig8"))


def test_fig8_on_mujoco_converges_without_contact(fig8):
    summary = fig8.summary()
    assert summary["converged"], summary
    assert summary["convergence_time_s"] < 120.0
    assert summary["contacts"] == 0 and summary["max_contact_impulse_Ns"] == 0.0
    assert summary["min_pairwise_distance_m"] > 2 * SCARAB.footprint_radius_m
    assert fig8.config["plant"]["kind"] == "mujoco"
    assert fig8.config["plant"]["body"]["mass_kg"] == 8.0


def test_fig6_pass_is_a_collision_and_the_run_converges_with_slippery_shells():
    traj = run_config(config("fig6", **{"plant.robot_friction": 0.0}))
    summary = traj.summary()
    assert summary["contacts"] >= 1 and summary["max_contact_impulse_Ns"] > 0.1, summary
    assert {(int(r["i"]), int(r["j"])) for r in traj.contacts} == {(3, 4)}
    assert summary["converged"], summary


def test_fig6_with_shell_friction_locks_the_colliding_pair():
    """With the default shell friction 0.3 the two robots that collide stay pressed together and
    circle as a pair: the balanced formation is never reached (docs/ROBOTS.md)."""
    traj = run_config(config("fig6", **{"sim.t_final": 80.0}))
    events = contact_events(traj.contacts, 0.1)
    assert len(events) >= 1
    longest = events[np.argmax(events["t_end"] - events["t_start"])]
    assert (longest["i"], longest["j"]) == (3, 4)
    assert longest["t_end"] == pytest.approx(80.0)  # still touching at the end
    assert longest["t_end"] - longest["t_start"] > 60.0
    assert not traj.summary()["converged"]


def test_fig9_ring_collides_off_graph_then_converges_with_slippery_shells():
    traj = run_config(config("fig9", **{"plant.robot_friction": 0.0}))
    summary = traj.summary()
    assert summary["converged"], summary
    assert summary["final_polygon_d"] == 3
    pairs = {(int(r["i"]), int(r["j"])) for r in traj.contacts}
    ring = {(i, (i + 1) % 5) for i in range(5)} | {((i + 1) % 5, i) for i in range(5)}
    assert pairs and not pairs & ring  # only robots that do not see each other touch


def head_on_pair(plant, t_final=12.0):
    x0 = np.array([[[-0.3, 0.0, 0.0], [0.3, 0.0, math.pi]]])  # 0.36 m between the shells
    return simulate(
        x0,
        graph=complete(2),
        law=BearingOnlyLaw(omega0=0.2, kappa=0.08),
        v=0.2,
        dt=0.1,
        t_final=t_final,
        integrator="sampled",
        plant=plant,
    )


def test_head_on_pair_under_law_17_collides():
    traj = head_on_pair(MujocoPlant(SCARAB, MujocoSettings(threads=1)))
    assert len(traj.contacts) > 0
    first = traj.contacts[0]
    assert (first["trial"], first["i"], first["j"]) == (0, 0, 1)
    assert first["impulse"] > 0
    # then they push head-on, each with the traction its torque-limited motors give: per 0.1 s
    # step an impulse of 2 wheels x tau_max / r x dt = 2 x 0.5 / 0.05 x 0.1 = 2 N s
    push = 2 * MujocoSettings().motor_torque_max_nm / SCARAB.wheel_radius_m * 0.1
    assert traj.contacts["impulse"][-20:] == pytest.approx(push, rel=0.03)
    assert first["impulse"] > push  # the collision itself adds m dv
    events = contact_events(traj.contacts, 0.1)
    assert len(events) == 1 and events["t_end"][0] == pytest.approx(12.0)
    kinematic = head_on_pair(None)
    assert kinematic.summary()["contacts"] is None  # no bodies, no contact model


def test_same_seed_same_bits_batched_equals_looped_and_threads_do_not_matter():
    cfg = config("fig8", **{"init.batch": 3, "sim.t_final": 20.0, "plant.threads": 2})
    a, b = run_config(cfg), run_config(cfg)
    assert a.equals(b)
    one = run_config(cfg.with_overrides({"plant.threads": 1}))
    assert np.array_equal(a.x, one.x)
    x0 = cfg.initial_states()
    for trial in range(3):
        kwargs = cfg.simulate_kwargs()
        alone = simulate(x0[trial : trial + 1], **kwargs)
        assert np.array_equal(alone.x[0], a.x[trial])


def test_contact_recording_path_gives_the_same_bits(monkeypatch):
    """Stepping every physics step (contacts read) or one call per period: the same physics."""
    fast = head_on_pair(MujocoPlant(SCARAB, MujocoSettings(threads=1)), t_final=8.0)
    monkeypatch.setattr(
        MujocoPlant, "_near", lambda self, rim, dt: np.ones(len(self._datas), dtype=bool)
    )
    slow = head_on_pair(MujocoPlant(SCARAB, MujocoSettings(threads=1)), t_final=8.0)
    assert np.array_equal(fast.x, slow.x)
    assert np.array_equal(fast.contacts, slow.contacts)


def test_wheel_odometry_shows_slip_on_a_slippery_floor():
    plant = MujocoPlant(SCARAB, MujocoSettings(floor_friction=0.02, threads=1))
    plant.reset(np.array([[[0.0, 0.0, 0.0], [3.0, 3.0, 0.0]]]), rng=np.random.default_rng(0))
    step = plant.step(np.broadcast_to([0.2, 0.0], (1, 2, 2)).copy(), 0.1)
    moved = step.x[0, 0, 0] / 0.1  # mean true speed over the step
    # the wheels spin up to speed; the robot, held by 2% friction, barely moves
    assert step.odometry[0, 0, 0] > 0.1
    assert moved < 0.05
    grippy = MujocoPlant(SCARAB, MujocoSettings(threads=1))
    grippy.reset(np.array([[[0.0, 0.0, 0.0], [3.0, 3.0, 0.0]]]), rng=np.random.default_rng(0))
    command = np.broadcast_to([0.2, 0.0], (1, 2, 2)).copy()
    for _ in range(10):  # past the start, where the traction is near the friction limit
        before = grippy.step(command, 0.1).x[0, 0, 0]
    step = grippy.step(command, 0.1)
    assert step.odometry[0, 0, 0] == pytest.approx((step.x[0, 0, 0] - before) / 0.1, rel=0.01)


@pytest.mark.parametrize(
    "sensing",
    [
        {"sensing.kind": "tracking"},
        {"sensing.kind": "tracking", "sensing.delay_s": 0.2},
        {"sensing.kind": "bearing", "sensing.noise_deg": 5.0, "sensing.fov_deg": 300.0},
    ],
)
def test_every_sensing_model_runs_on_mujoco(sensing):
    cfg = config("fig8", **{**sensing, "sim.t_final": 10.0, "init.batch": 2})
    traj = run_config(cfg)
    assert traj.status == "ok" and np.all(np.isfinite(traj.x))
    assert traj.config["sensor"]["kind"] == cfg.section("sensing")["kind"]
    assert traj.config["plant"]["kind"] == "mujoco"
    again = run_config(cfg)  # the sensors' noise and the physics: same seed, same bits
    assert np.array_equal(traj.x, again.x)


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ({"body.mass_kg": -8.0}, "body.mass_kg"),
        ({"plant.timestep_s": 0.0}, "plant.timestep_s"),
        ({"plant.motor_torque_max_nm": 0.02}, "plant.motor_torque_max_nm"),
        ({"plant.timestep_s": 0.003}, "sim.control_dt"),
        ({"plant.contact_timeconst_s": 0.005}, "plant.contact_timeconst_s"),
        ({"plant.stiffness": 1.0}, "plant.stiffness"),
        ({"body.footprint_radius_m": 0.05}, "body.footprint_radius_m"),
        ({"body.wheel_mass_kg": 5.0}, "body.wheel_mass_kg"),
        ({"plant.threads": -1}, "plant.threads"),
        ({"actuation.kind": "unicycle"}, "actuation.kind"),
    ],
)
def test_bad_plant_parameters_name_the_field(override, field):
    with pytest.raises(ConfigError) as info:
        config("fig8", **override)
    assert info.value.field == field
    assert "\n" not in str(info.value)


def test_torque_check_names_the_speed_it_must_hold():
    with pytest.raises(ConfigError, match=r"hold 5 rad/s"):
        config("fig8", **{"plant.motor_torque_max_nm": 0.035})
    config("fig8", **{"plant.motor_torque_max_nm": 0.05})  # 0.01 + 0.005 x 5 = 0.035 < 0.05


def test_cli_bad_plant_parameter_is_one_line(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "circform.cli.main", "run", str(PHYSICS / "fig8.toml"), "--out",
         str(tmp_path / "o"), "--set", "body.mass_kg=-1"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "body.mass_kg" in out.stderr


def test_plant_is_registered_and_describes_itself():
    assert "mujoco" in PLANTS.names()
    plant = config("fig8").make_plant()
    assert isinstance(plant, MujocoPlant)
    again = RunConfig.from_dict({**config("fig8").to_dict()}).make_plant()
    assert again.describe() == plant.describe()
    assert mujoco_plant.NEAR_MARGIN_M > 0


def test_render_writes_an_overhead_video_or_skips_in_one_line(tmp_path):
    video = tmp_path / "fig8.mp4"
    out = subprocess.run(
        [sys.executable, "-m", "circform.cli.main", "run", str(PHYSICS / "fig8.toml"), "--out",
         str(tmp_path / "o"), "--no-plots", "--quiet", "--set", "sim.t_final=6.0",
         "--render", str(video)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    if "--render skipped" in out.stderr:
        assert out.stderr.strip().count("\n") == 0
        pytest.skip(out.stderr.strip())
    import imageio_ffmpeg

    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(video))
    assert frames == 19  # 6 s of simulation at 10x and 30 frames per second, both ends
    reader = imageio_ffmpeg.read_frames(str(video))
    meta = next(reader)
    frame = np.frombuffer(next(reader), dtype=np.uint8).reshape(meta["size"][1], meta["size"][0], 3)
    reader.close()
    assert frame.std() > 5  # a scene, not a blank frame


def test_render_refuses_a_run_without_bodies(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "circform.cli.main", "run",
         str(ROOT / "examples" / "paper" / "fig8.toml"), "--out", str(tmp_path / "o"),
         "--render", str(tmp_path / "v.mp4")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 2 and "needs [plant] kind = 'mujoco'" in out.stderr
