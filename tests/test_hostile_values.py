"""Hostile config values, by class: every key of every section and registered kind.

The keys are read from the code (an unknown key's error lists the allowed ones), so a kind or key
added later is covered without editing this file. A value is either refused with one
:class:`~circform.errors.ConfigError` naming ``section.key`` and the value, or accepted; an accepted
value must give a run that finishes ``ok`` with finite states (bench/hostile.py runs the same
check with more values)."""

from __future__ import annotations

import copy
import math
import re

import numpy as np
import pytest

from circform.config import SCHEMA, RunConfig, run_config
from circform.errors import MAX_MAGNITUDE, MIN_MAGNITUDE, ConfigError, check_magnitude

BASE = {
    "robots": {"n": 4, "v": 0.2},
    "graph": {"kind": "ring"},
    "law": {"kind": "bearing_only", "omega0": 0.2, "kappa": 0.1},
    "sim": {"integrator": "sampled", "dt": 0.1, "t_final": 0.5, "backend": "numpy"},
    "init": {"seed": 3, "arena": 3.0, "min_separation": 0.4},
}

KINDS = {
    "graph": [{"kind": "edges", "edges": [[0, 1], [1, 2], [2, 3], [3, 0]]}],
    "law": [
        {"kind": "bearing_only", "omega0": 0.2, "kappa": 0.1},
        {"kind": "bearing_avoidance", "omega0": 0.2, "kappa": 0.08, "kappa_s": 0.1, "d0": 1.0},
        {"kind": "bearing_pursuit", "omega0": 0.2, "kappa": 0.5},
    ],
    "sensing": [
        {"kind": "bearing", "noise_deg": 1.0},
        {"kind": "tracking", "position_std_m": 0.02, "heading_std_deg": 5.0},
        {"kind": "camera", "identity": "marker"},
    ],
    "actuation": [
        {
            "kind": "differential_drive",
            "wheel_base_m": 0.21,
            "wheel_radius_m": 0.05,
            "wheel_speed_max_radps": 5.0,
        }
    ],
}

SKIP = {("robots", "profile"), ("init", "states")}


def _with(section: str, body: dict | None) -> dict:
    cfg = copy.deepcopy(BASE)
    if body is not None:
        cfg[section] = dict(body)
    return cfg


def _allowed_keys(section: str, body: dict | None) -> list[str]:
    cfg = _with(section, body)
    cfg.setdefault(section, {})["zz_not_a_key"] = 1
    with pytest.raises(ConfigError) as info:
        RunConfig.from_dict(cfg)
    match = re.search(r"allowed: (.*)$", str(info.value))
    assert match, str(info.value)
    return [k.strip() for k in match.group(1).split(",") if k.strip() not in ("none", "kind")]


def _targets() -> list[tuple[str, dict | None, str]]:
    out = [(s, None, k) for s in SCHEMA for k in _allowed_keys(s, None)]
    out += [(s, b, k) for s, bodies in KINDS.items() for b in bodies for k in _allowed_keys(s, b)]
    return [t for t in out if (t[0], t[2]) not in SKIP]


TARGETS = _targets()
HOSTILE = [1e308, -1e308, 5e-324, math.nan, "nan", True, 2**70]


def test_every_kind_has_keys_to_fuzz():
    """The discovery reads real key lists (a broken discovery would make the test below empty)."""
    keys = {f"{s}.{k}" for s, _, k in TARGETS}
    assert {"law.omega0", "law.kappa", "sim.dt", "sensing.position_std_m", "init.arena"} <= keys
    assert len(TARGETS) > 60


@pytest.mark.parametrize(
    ("section", "body", "key"),
    TARGETS,
    ids=[f"{s}[{b['kind'] if b else ''}].{k}" for s, b, k in TARGETS],
)
def test_a_hostile_value_is_refused_by_name_or_runs_finite(section, body, key):
    for value in HOSTILE:
        cfg = _with(section, body)
        cfg.setdefault(section, {})[key] = value
        try:
            traj = run_config(RunConfig.from_dict(cfg))
        except ConfigError as exc:
            message = str(exc)
            assert "\n" not in message
            assert f"{section}.{key}" in message or exc.field == "sim", (value, message)
            shown = "nan" if value != value else repr(value)[:12]
            assert shown in message or exc.field == "sim", (value, message)
            continue
        assert traj.status == "ok", (value, traj.status)
        assert np.isfinite(traj.x).all() and np.isfinite(traj.omega).all(), value


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [
        ("law.omega0", 1e308, "too large"),
        ("law.kappa", 1e13, "too large"),
        ("sensing.position_std_m", 1e200, "too large"),
        ("robots.v", 1e-13, "too small"),
        ("init.arena", 1e300, "too large"),
        ("sim.dt", 5e-324, "too small"),
    ],
)
def test_the_one_magnitude_bound_names_field_value_and_limit(field, value, words):
    section, key = field.split(".")
    cfg = copy.deepcopy(BASE)
    if section == "sensing":
        cfg["sensing"] = {"kind": "tracking", "position_std_m": 0.02, "heading_std_deg": 5.0}
    cfg[section][key] = value
    with pytest.raises(ConfigError) as info:
        RunConfig.from_dict(cfg)
    assert info.value.field == field
    assert repr(value) in str(info.value) and words in str(info.value)


def test_magnitude_bound_edges():
    assert check_magnitude("f", 0.0, 0.0) == 0.0
    assert check_magnitude("f", MAX_MAGNITUDE, MAX_MAGNITUDE) == MAX_MAGNITUDE
    assert check_magnitude("f", -MIN_MAGNITUDE, -MIN_MAGNITUDE) == -MIN_MAGNITUDE
    assert check_magnitude("f", math.inf, math.inf) == math.inf  # limits decide on inf
    for bad in (MAX_MAGNITUDE * 1.01, MIN_MAGNITUDE / 2, -1e300):
        with pytest.raises(ConfigError, match=r"^f: got"):
            check_magnitude("f", bad, bad)


@pytest.mark.parametrize(
    ("changes", "field", "shown"),
    [
        ({"sim": {"control_dt": 0.15}}, "sim.control_dt", "0.15"),
        ({"sim": {"backend": "cuda"}}, "sim.backend", "'cuda'"),
        ({"sim": {"backend": ["numpy"]}}, "sim.backend", "['numpy']"),
        (
            {"sim": {"integrator": "rk4"}, "sensing": {"kind": "bearing", "noise_deg": 1.0}},
            "sensing.kind",
            "BearingSensor",
        ),
        ({"graph": {"kind": "edges", "edges": 3.5}}, "graph.edges", "3.5"),
        ({"graph": {"kind": "edges", "edges": []}}, "graph.edges", "[]"),
        (
            {
                "law": {
                    "kind": "bearing_avoidance",
                    "omega0": 0.2,
                    "kappa": 0.1,
                    "kappa_s": 0.1,
                    "d0": "balanced",
                    "polygon_d": 4,
                }
            },
            "law.polygon_d",
            "4",
        ),
        (
            {
                "actuation": {
                    "kind": "differential_drive",
                    "wheel_base_m": 0.21,
                    "wheel_radius_m": 0.05,
                    "wheel_speed_max_radps": 1.0,
                }
            },
            "robots.v",
            "0.2",
        ),
    ],
)
def test_cross_field_errors_name_the_config_field(changes, field, shown):
    """Errors found while a config is checked name the field written in the file (never the
    simulate() argument: ``control_dt``, ``backend``, ``sensor``)."""
    cfg = copy.deepcopy(BASE)
    for section, body in changes.items():
        cfg.setdefault(section, {}).update(body)
    with pytest.raises(ConfigError) as info:
        RunConfig.from_dict(cfg)
    assert info.value.field == field
    assert shown in str(info.value)


def test_a_config_run_error_names_the_config_field():
    """A backend that cannot run the config is found when it runs: still ``sim.backend``."""
    cfg = copy.deepcopy(BASE)
    cfg["sim"]["backend"] = "numba"
    cfg["sensing"] = {"kind": "tracking", "position_std_m": 0.02, "heading_std_deg": 5.0}
    with pytest.raises(ConfigError) as info:
        run_config(RunConfig.from_dict(cfg))
    assert info.value.field == "sim.backend" and "'numba'" in str(info.value)


def test_explicit_states_and_a_batch_that_disagrees_are_refused():
    """Two trials' states with init.batch = 3 ran two trials silently."""
    cfg = copy.deepcopy(BASE)
    one = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]
    cfg["init"] = {"batch": 3, "states": [one, one]}
    with pytest.raises(ConfigError, match=r"^init.batch: got 3; init.states holds 2 trials"):
        RunConfig.from_dict(cfg).initial_states()
    cfg["init"] = {"batch": 3, "states": [one]}  # one trial repeated: fine
    assert RunConfig.from_dict(cfg).initial_states().shape == (3, 4, 3)
