"""Differential drive: the wheel mapping round-trips, and obeys the wheel limits outside them by
keeping the turn rate and lowering the forward speed; the simulator drives the speed it got."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from circform.config import RunConfig
from circform.dynamics.actuation import DifferentialDrive, body_speeds, wheel_speeds
from circform.errors import ConfigError
from circform.graphs import complete
from circform.laws import BearingOnlyLaw
from circform.sim import random_initial_states, simulate

BASE, RADIUS, WMAX = 0.21, 0.05, 5.0  # the Scarab profile: 0.25 m/s at the rim
DRIVE = DifferentialDrive(BASE, RADIUS, WMAX)


def test_wheel_mapping_round_trips():
    rng = np.random.default_rng(0)
    v = rng.uniform(-0.5, 0.5, (6, 7))
    omega = rng.uniform(-3, 3, (6, 7))
    wl, wr = wheel_speeds(v, omega, BASE, RADIUS)
    v2, omega2 = body_speeds(wl, wr, BASE, RADIUS)
    np.testing.assert_allclose(v2, v, rtol=0, atol=1e-15)
    np.testing.assert_allclose(omega2, omega, rtol=0, atol=1e-14)
    # a closed-form case: turning on the spot at 1 rad/s spins the wheels at -+ b/(2r)
    wl, wr = wheel_speeds(0.0, np.array(1.0), BASE, RADIUS)
    assert (float(wl), float(wr)) == pytest.approx((-2.1, 2.1))


def test_commands_within_the_limits_pass_unchanged():
    rng = np.random.default_rng(1)
    omega = rng.uniform(-0.4, 0.4, (5, 9))  # 0.2 + 0.4 * 0.105 < 0.25 m/s at the rim
    v_act, om_act = DRIVE.apply(0.2, omega)
    np.testing.assert_array_equal(om_act, omega)
    np.testing.assert_array_equal(v_act, np.full_like(omega, 0.2))


def test_commands_beyond_the_limits_keep_turn_rate_lower_speed():
    rng = np.random.default_rng(2)
    omega = rng.uniform(-6, 6, (40, 25))
    v_act, om_act = DRIVE.apply(0.2, omega)
    wl, wr = wheel_speeds(v_act, om_act, BASE, RADIUS)
    assert np.abs(wl).max() <= WMAX + 1e-12 and np.abs(wr).max() <= WMAX + 1e-12
    turn_max = 2 * RADIUS * WMAX / BASE  # 2.38 rad/s: spinning on the spot at full wheel speed
    keep = np.abs(omega) <= turn_max
    np.testing.assert_array_equal(om_act[keep], omega[keep])
    expected_v = np.minimum(0.2, RADIUS * WMAX - 0.5 * BASE * np.abs(omega[keep]))
    np.testing.assert_allclose(v_act[keep], np.maximum(expected_v, 0.0), atol=1e-15)
    lowered = keep & (v_act < 0.2)
    # when the speed was lowered, the outer wheel runs exactly at its limit
    outer = np.maximum(np.abs(wl), np.abs(wr))
    np.testing.assert_allclose(outer[lowered], WMAX, rtol=1e-12)
    # too fast a turn: saturated at the wheels' limit, turning on the spot
    np.testing.assert_allclose(np.abs(om_act[~keep]), turn_max, rtol=1e-12)
    np.testing.assert_array_equal(v_act[~keep], 0.0)
    assert lowered.any() and (~keep).any()


def test_body_turn_limit_applies_first():
    drive = DifferentialDrive(BASE, RADIUS, WMAX, omega_max=1.5)
    v_act, om_act = drive.apply(0.2, np.array([[2.0, -2.0, 1.0]]))
    np.testing.assert_allclose(om_act, [[1.5, -1.5, 1.0]])
    np.testing.assert_allclose(v_act, [[0.25 - 1.5 * 0.105, 0.25 - 1.5 * 0.105, 0.25 - 0.105]])
    assert json.loads(json.dumps(drive.describe()))["omega_max"] == 1.5


def test_no_wheel_limit_is_a_pure_unicycle():
    drive = DifferentialDrive(BASE, RADIUS)
    omega = np.array([[10.0, -3.0]])
    v_act, om_act = drive.apply(0.2, omega)
    np.testing.assert_array_equal(om_act, omega)
    np.testing.assert_array_equal(v_act, [[0.2, 0.2]])


def test_simulator_moves_each_robot_by_the_speed_it_got():
    """With tight wheels every step's chord equals v_actual dt sinc(omega dt / 2)."""
    tight = DifferentialDrive(BASE, RADIUS, 4.4)  # 0.22 m/s at the rim: turns above 0.19 slow
    x0 = random_initial_states(np.random.default_rng(3), 2, 5, arena=3.0, min_separation=0.4)
    traj = simulate(
        x0,
        graph=complete(5),
        law=BearingOnlyLaw(0.2, 0.3),
        v=0.2,
        dt=0.1,
        t_final=20.0,
        integrator="sampled",
        actuator=tight,
    )
    omega = traj.omega[:, :-1]
    v_act, _ = tight.apply(0.2, omega)
    chord = np.linalg.norm(np.diff(traj.x[..., :2], axis=1), axis=-1)
    half = 0.5 * omega * 0.1
    expected = v_act * 0.1 * np.sinc(half / np.pi)
    np.testing.assert_allclose(chord, expected, rtol=1e-9, atol=1e-12)
    assert (v_act < 0.2 - 1e-3).mean() > 0.05  # the limit mattered
    assert traj.config["actuation"]["kind"] == "differential_drive"


BASE_CFG = {
    "robots": {"n": 5, "v": 0.2, "omega_max": 1.5},
    "law": {"kind": "bearing_only", "omega0": 0.2, "kappa": 0.08},
    "sim": {"integrator": "sampled", "t_final": 10.0},
}


def test_config_builds_the_differential_drive():
    cfg = RunConfig.from_dict(
        {
            **BASE_CFG,
            "actuation": {
                "kind": "differential_drive",
                "wheel_base_m": 0.21,
                "wheel_radius_m": 0.05,
                "wheel_speed_max_radps": 5.0,
            },
        }
    )
    drive = cfg.make_actuator()
    assert isinstance(drive, DifferentialDrive)
    assert (drive.wheel_base, drive.wheel_radius, drive.wheel_speed_max) == (0.21, 0.05, 5.0)
    assert drive.omega_max == 1.5
    assert drive.rim_speed_max == pytest.approx(0.25)


@pytest.mark.parametrize(
    ("params", "field"),
    [
        ({"wheel_base_m": 0.21}, "actuation.wheel_radius_m"),
        ({"wheel_base_m": 0.21, "wheel_radius_m": 0.05, "wheels": 2}, "actuation.wheels"),
        ({"wheel_base_m": -0.2, "wheel_radius_m": 0.05}, "actuation.wheel_base_m"),
        (
            {"wheel_base_m": 0.2, "wheel_radius_m": 0.05, "wheel_speed_max_radps": 0},
            "actuation.wheel_speed_max_radps",
        ),
    ],
)
def test_config_errors_name_the_key(params, field):
    with pytest.raises(ConfigError, match=field):
        RunConfig.from_dict(
            {**BASE_CFG, "actuation": {"kind": "differential_drive", **params}}
        ).make_actuator()


def test_nan_limits_are_refused():
    with pytest.raises(ConfigError, match="wheel_speed_max"):
        DifferentialDrive(BASE, RADIUS, math.nan)
