"""The Scarab profile and Fig. 8 with the paper's tracking noise, EKF and wheel limits."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from circform.analysis.metrics import ConvergenceCriteria, convergence
from circform.analysis.summary import summarize_all
from circform.config import RunConfig, run_config
from circform.dynamics.actuation import DifferentialDrive, wheel_speeds
from circform.errors import ConfigError
from circform.sensing import TrackingSensor

from .conftest import PAPER, ROOT

SCARAB = ROOT / "examples" / "robots" / "scarab.toml"
TRACKED = PAPER / "fig8_scarab_tracked.toml"

# the loosened tolerance of fig8_scarab_tracked.toml (the ideal Fig. 8 uses 0.05 and 0.1 m)
LOOSE = ConvergenceCriteria(order_parameter_tol=0.05, center_spread_tol_m=0.15, dwell_s=10.0)


def test_profile_supplies_the_paper_figures():
    cfg = RunConfig.from_toml(TRACKED)
    assert cfg.data["robots"]["v"] == 0.2 and cfg.data["robots"]["omega_max"] == 1.5
    drive = cfg.make_actuator()
    assert isinstance(drive, DifferentialDrive)
    assert drive.wheel_base == 0.21 and drive.omega_max == 1.5
    sensor = cfg.make_sensor()
    assert isinstance(sensor, TrackingSensor) and sensor.use_ekf
    assert (sensor.position_std_m, sensor.heading_std_deg) == (0.02, 5.0)
    assert sensor.wheel_base_m == 0.21
    assert cfg.data["robots"]["profile"] == str(SCARAB.resolve()) or cfg.data["robots"][
        "profile"
    ].endswith("scarab.toml")
    assert (cfg.data["convergence"]["order_parameter_tol"], cfg.criteria()) == (0.05, LOOSE)


def beside_a_profile(tmp_path):
    """``tmp/paper/`` beside ``tmp/robots/scarab.toml``: a profile is named relative to the
    config and may not lie outside the folder above it (docs/FILES.md)."""
    (tmp_path / "robots").mkdir()
    shutil.copy(SCARAB, tmp_path / "robots" / "scarab.toml")
    (tmp_path / "paper").mkdir()
    return tmp_path / "paper"


def test_run_config_keys_win_and_another_kind_replaces_the_profile(tmp_path):
    text = TRACKED.read_text().replace('profile = "../robots/scarab.toml"',
                                       'profile = "../robots/scarab.toml"\nv = 0.15')  # fmt: skip
    text += '\n[sensing]\nkind = "bearing"\nnoise_deg = 2.0\n'
    path = beside_a_profile(tmp_path) / "mine.toml"
    path.write_text(text)
    cfg = RunConfig.from_toml(path)
    assert cfg.data["robots"]["v"] == 0.15
    assert cfg.data["sensing"] == {"kind": "bearing", "noise_deg": 2.0}
    assert cfg.data["actuation"]["kind"] == "differential_drive"  # still the profile's
    text = text.replace("noise_deg = 2.0", "position_std_m = 0.05").replace('"bearing"', "")
    path.write_text(text.replace("kind = \n", 'kind = "tracking"\n'))
    merged = RunConfig.from_toml(path).data["sensing"]
    assert merged["position_std_m"] == 0.05 and merged["heading_std_deg"] == 5.0


def test_missing_profile_is_a_clear_error(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(TRACKED.read_text().replace("../robots/scarab.toml", "nowhere.toml"))
    with pytest.raises(ConfigError, match="robots.profile"):
        RunConfig.from_toml(path)


@pytest.fixture(scope="module")
def tracked_runs():
    """Fig. 8 with the Scarab profile, tracking noise and EKF: 6 seeded initial conditions."""
    cfg = RunConfig.from_toml(TRACKED).with_overrides({"init.batch": 6})
    return cfg, run_config(cfg)


def test_fig8_scarab_tracked_converges_for_a_set_of_seeds(tracked_runs):
    cfg, traj = tracked_runs
    conv = convergence(traj.t, traj.x, v=0.2, omega0=0.2, criteria=LOOSE)
    assert conv["converged"].all(), conv["convergence_time_s"]
    assert np.nanmax(conv["convergence_time_s"]) < 250.0
    # balanced, and on the design circle: the tail of every run sits inside the tolerance
    assert conv["order_parameter"][:, -100:].max() < 0.05
    assert conv["center_spread_m"][:, -100:].max() < 0.15
    summaries = summarize_all(traj, criteria=LOOSE)
    assert all(s["converged"] for s in summaries)
    assert min(s["min_pairwise_distance_m"] for s in summaries) > 0.1  # law (21) avoids


def test_fig8_scarab_tracked_respects_the_wheel_limits(tracked_runs):
    cfg, traj = tracked_runs
    drive = cfg.make_actuator()
    assert np.abs(traj.omega).max() <= 1.5
    v_act, _ = drive.apply(0.2, traj.omega)
    wl, wr = wheel_speeds(v_act, traj.omega, drive.wheel_base, drive.wheel_radius)
    assert max(np.abs(wl).max(), np.abs(wr).max()) <= drive.wheel_speed_max + 1e-12
    # and the robots really moved with those speeds (chord of each 0.1 s step)
    chord = np.linalg.norm(np.diff(traj.x[..., :2], axis=1), axis=-1)
    half = 0.05 * traj.omega[:, :-1]
    np.testing.assert_allclose(chord, v_act[:, :-1] * 0.1 * np.sinc(half / math.pi), atol=1e-12)


def test_fig8_scarab_tracked_is_seeded(tracked_runs):
    cfg, traj = tracked_runs
    small = cfg.with_overrides({"init.batch": 2, "sim.t_final": 20.0})
    a, b = run_config(small), run_config(small)
    np.testing.assert_array_equal(a.x, b.x)
    c = run_config(small.with_overrides({"init.seed": 7}))
    assert np.abs(c.x - a.x).max() > 1e-3
    # and the noise is really there: not the ideal run from the same initial poses
    ideal = run_config(small.with_overrides({"sensing.kind": "ideal"}))
    assert 1e-4 < np.abs(ideal.x - a.x).max()


@pytest.mark.parametrize("name", ["fig6", "fig8", "fig9"])
def test_paper_configs_take_the_profile_as_an_option(tmp_path, name):
    text = (PAPER / f"{name}.toml").read_text()
    assert '# profile = "../robots/scarab.toml"' in text
    path = beside_a_profile(tmp_path) / f"{name}.toml"
    path.write_text(text.replace("# profile =", "profile ="))
    cfg = RunConfig.from_toml(path)
    assert isinstance(cfg.make_actuator(), DifferentialDrive)
    assert isinstance(cfg.make_sensor(), TrackingSensor)
    plain = RunConfig.from_toml(PAPER / f"{name}.toml")
    assert plain.data["sensing"] == {"kind": "ideal"}
    assert cfg.data["law"] == plain.data["law"] and cfg.data["graph"] == plain.data["graph"]


def test_the_ekf_steadies_the_turn_rate(tracked_runs):
    """Fusing odometry cuts the turn-rate jitter the raw 2 cm / 5 deg tracking causes (in the
    settled formation, last 50 s, step to step): 0.004 rad/s with the EKF, 0.03 without."""
    cfg, traj = tracked_runs
    raw = run_config(cfg.with_overrides({"sensing.ekf": False}))
    tail = traj.t >= traj.t[-1] - 50.0
    jitter_ekf = np.diff(traj.omega[:, tail], axis=1).std()
    jitter_raw = np.diff(raw.omega[:, tail], axis=1).std()
    assert jitter_ekf < 0.3 * jitter_raw, (jitter_ekf, jitter_raw)
