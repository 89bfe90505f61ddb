"""The seams of issue 9: registries, the typed problem, the plant protocol, user extensions."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from circform.config import RunConfig, run_config
from circform.dynamics import ACTUATORS, DifferentialDrive
from circform.errors import ConfigError
from circform.graphs import (
    GRAPHS,
    complete,
    directed_ring,
    from_edges,
    graph_from_description,
    ring,
)
from circform.laws import LAWS, BearingAvoidanceLaw, BearingOnlyLaw
from circform.plants import CONTACT_DTYPE, PLANTS, KinematicUnicycle
from circform.registry import Registry
from circform.sensing import SENSORS
from circform.sim import BACKENDS, make_problem, random_initial_states, simulate
from tests.conftest import ROOT
from tests.extensions import BumperPlant, QuantizedBearingSensor, SineLaw

BASE = {
    "robots": {"n": 5, "v": 0.2},
    "law": {"kind": "bearing_only", "omega0": 0.2, "kappa": 0.1},
    "sim": {"t_final": 4.0, "dt": 0.1},
}


# -- the registry --------------------------------------------------------------------------


def test_registry_imports_an_entry_point_only_when_resolved():
    sys.modules.pop("tests._lazy_probe", None)
    reg = Registry("thing")
    reg.register("probe", "tests._lazy_probe:VALUE", colour="blue")
    assert "tests._lazy_probe" not in sys.modules
    assert reg.names() == ("probe",) and reg.meta("probe")["colour"] == "blue"
    assert reg.resolve("probe") == 42
    assert "tests._lazy_probe" in sys.modules


def test_registry_unknown_name_lists_the_allowed_ones():
    with pytest.raises(ConfigError, match=r"law\.kind: got 'bearing'.*bearing_only, bearing_av"):
        LAWS.resolve("bearing")
    with pytest.raises(ConfigError, match="cannot import module 'no_such_pkg.laws'"):
        LAWS.resolve("no_such_pkg.laws:Law")
    with pytest.raises(ConfigError, match="has no attribute 'Nope'"):
        LAWS.resolve("tests.extensions:Nope")


def test_registry_resolves_unregistered_module_attr_strings():
    assert LAWS.resolve("tests.extensions:SineLaw") is SineLaw
    assert LAWS.name_of(SineLaw(0.2)) == "tests.extensions:SineLaw"
    assert LAWS.name_of(BearingOnlyLaw(0.2, 0.1)) == "bearing_only"


def test_registry_refuses_a_second_entry_point_for_a_name():
    reg = Registry("thing")
    reg.register("a", "x:y")
    reg.register("a", "x:y")  # the same again is fine (a module imported twice)
    with pytest.raises(ValueError, match="already registered"):
        reg.register("a", "x:z")


def test_every_layer_owns_its_registry():
    assert LAWS.names() == (
        "bearing_only",
        "bearing_avoidance",
        "bearing_pursuit",
        "pursuit_avoidance",
    )
    assert GRAPHS.names() == ("complete", "ring", "directed_ring", "edges")
    assert SENSORS.names() == ("ideal", "bearing", "tracking", "camera")
    assert ACTUATORS.names() == ("unicycle", "differential_drive")
    assert PLANTS.names() == ("kinematic", "mujoco")
    assert BACKENDS.names() == ("numpy", "numba", "camera")


@pytest.mark.parametrize(
    "section, kind",
    [("law", k) for k in LAWS.names()]
    + [("graph", k) for k in GRAPHS.names()]
    + [("sensing", k) for k in SENSORS.names()]
    + [("actuation", k) for k in ACTUATORS.names()]
    + [("plant", k) for k in PLANTS.names()],
)
def test_every_registered_kind_rejects_an_unknown_key(section, kind):
    raw = json.loads(json.dumps(BASE))
    extra = {
        "bearing_avoidance": {"omega0": 0.2, "kappa": 0.1, "kappa_s": 0.05, "d0": 1.0},
        "bearing_only": {"omega0": 0.2, "kappa": 0.1},
        "bearing_pursuit": {"omega0": 0.2, "kappa": 0.5},
        "edges": {"edges": [[0, 1], [1, 2]]},
        "differential_drive": {"wheel_base_m": 0.2, "wheel_radius_m": 0.05},
    }.get(kind, {})
    raw[section] = {"kind": kind, **extra, "bogus": 1}
    with pytest.raises(ConfigError, match=rf"{section}\.bogus: got 1; unknown key"):
        RunConfig.from_dict(raw)


def test_config_lists_the_registry_names_for_an_unknown_kind():
    for section, registry in (("law", LAWS), ("graph", GRAPHS), ("plant", PLANTS)):
        raw = json.loads(json.dumps(BASE))
        raw[section] = {**raw.get(section, {}), "kind": "nonesuch"}
        with pytest.raises(ConfigError, match=", ".join(registry.names())):
            RunConfig.from_dict(raw)


# -- the problem ---------------------------------------------------------------------------


def _problem_kwargs():
    return dict(graph=complete(3), law=BearingOnlyLaw(0.2, 0.1), v=0.2, dt=0.1, t_final=1.0)


def test_make_problem_rejects_a_misspelled_keyword():
    x0 = random_initial_states(np.random.default_rng(0), 1, 3, arena=3.0)
    with pytest.raises(TypeError, match="omega_mx"):
        make_problem(x0, **_problem_kwargs(), omega_mx=0.5)
    with pytest.raises(TypeError, match="omega_mx"):
        simulate(x0, **_problem_kwargs(), omega_mx=0.5)
    kw = _problem_kwargs()
    del kw["graph"]
    with pytest.raises(TypeError, match="graph"):
        make_problem(x0, **kw)


def test_problem_is_frozen_and_typed():
    x0 = random_initial_states(np.random.default_rng(0), 1, 3, arena=3.0)
    p = make_problem(x0, **_problem_kwargs(), omega_max=0.5)
    assert p.omega_max == 0.5 and isinstance(p.plant, KinematicUnicycle)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.v = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        type(p)(p.x0)  # keyword-only, every field required


def test_importing_fast_writes_and_deletes_nothing():
    code = textwrap.dedent(
        """
        import pathlib
        calls = []
        for name in ("unlink", "write_text", "write_bytes", "mkdir"):
            def spy(self, *a, _name=name, **k):
                calls.append((_name, str(self)))
            setattr(pathlib.Path, name, spy)
        import circform.sim as sim
        before = sim.BACKENDS.names(), dict(sim.BACKENDS.meta("numba"))
        import circform.fast
        after = sim.BACKENDS.names(), dict(sim.BACKENDS.meta("numba"))
        assert before == after, (before, after)
        print(len(calls))
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    assert out.stdout.strip() == "0"


# -- the plant seam ------------------------------------------------------------------------


def _x0(batch=2, n=5, seed=3):
    return random_initial_states(np.random.default_rng(seed), batch, n, arena=3.0)


def test_a_plant_without_slip_runs_the_kinematic_reference_bit_for_bit():
    kw = dict(graph=ring(5), law=BearingOnlyLaw(0.2, 0.1), v=0.2, dt=0.1, t_final=6.0)
    kw.update(integrator="sampled", control_dt=0.3)
    ref = simulate(_x0(), **kw, backend="numpy")
    mine = simulate(_x0(), **kw, plant=BumperPlant())  # auto: the compiled path declines it
    assert np.array_equal(ref.x, mine.x) and np.array_equal(ref.omega, mine.omega)
    assert np.array_equal(ref.speed, mine.speed)
    assert mine.config["plant"] == {
        "kind": "tests.extensions:BumperPlant",
        "slip": 0.0,
        "bumper_m": 0.0,
    }
    with pytest.raises(ConfigError, match="cannot run this configuration"):
        simulate(_x0(), **kw, plant=BumperPlant(), backend="numba")
    with pytest.raises(ConfigError, match="plant: got 'BumperPlant'.*sampled"):
        simulate(_x0(), **{**kw, "integrator": "rk4", "control_dt": None}, plant=BumperPlant())


def test_plant_odometry_and_contacts_reach_the_trajectory():
    kw = dict(graph=complete(4), law=BearingOnlyLaw(0.2, 0.1), v=0.2, dt=0.1, t_final=3.0)
    x0 = np.array([[[0, 0, 0], [0.05, 0, 0], [2, 0, 0], [0, 2, 0]]], dtype=float)
    traj = simulate(x0, **kw, integrator="sampled", plant=BumperPlant(slip=0.5, bumper_m=0.06))
    assert traj.contacts.dtype == CONTACT_DTYPE and len(traj.contacts) > 0
    assert set(zip(traj.contacts["i"], traj.contacts["j"], strict=True)) == {(0, 1)}
    assert np.all(np.diff(traj.contacts["t"]) >= 0) and traj.contacts["t"][0] == pytest.approx(0.1)
    # the slipping plant moves at half the commanded speed; the trajectory records the command
    chord = np.linalg.norm(np.diff(traj.x[0, :2, 2, :2], axis=0))
    half_turn = 0.5 * traj.omega[0, 0, 2] * 0.1
    assert chord == pytest.approx(0.5 * 0.2 * 0.1 * np.sin(half_turn) / half_turn, rel=1e-12)
    assert np.all(traj.speed == 0.2)


def test_speed_records_what_a_differential_drive_applies():
    drive = DifferentialDrive(0.2, 0.05, wheel_speed_max=4.2, omega_max=1.5)
    kw = dict(graph=complete(4), law=BearingOnlyLaw(0.5, 0.5), v=0.2, dt=0.1, t_final=5.0)
    traj = simulate(_x0(1, 4), **kw, integrator="sampled", actuator=drive)
    rim = 0.05 * 4.2
    expect = np.minimum(0.2, rim - 0.1 * np.abs(traj.omega))
    assert np.allclose(traj.speed, np.clip(expect, 0, None), atol=1e-12)
    assert traj.speed.min() < 0.2  # the drive lowered it somewhere
    fast = simulate(_x0(1, 4), **{**kw, "integrator": "sampled"})
    assert np.all(fast.speed == 0.2) and fast.speed.shape == fast.omega.shape


def test_trajectory_speed_and_contacts_survive_save_and_load(tmp_path):
    kw = dict(graph=complete(4), law=BearingOnlyLaw(0.2, 0.1), v=0.2, dt=0.1, t_final=1.0)
    x0 = np.array([[[0, 0, 0], [0.05, 0, 0], [2, 0, 0], [0, 2, 0]]], dtype=float)
    traj = simulate(x0, **kw, integrator="sampled", plant=BumperPlant(bumper_m=0.06))
    back = type(traj).load(traj.save(tmp_path / "run.npz"))
    assert back.equals(traj) and len(back.contacts) == len(traj.contacts) > 0


# -- user extensions by name, and the round trip ----------------------------------------


def test_user_kinds_named_in_a_config_run():
    raw = {
        "robots": {"n": 5, "v": 0.2},
        "graph": {"kind": "tests.extensions:StarGraph", "hub": 2},
        "law": {"kind": "tests.extensions:SineLaw", "omega0": 0.2, "gain": 0.3},
        "sensing": {"kind": "tests.extensions:QuantizedBearingSensor", "step_deg": 10.0},
        "plant": {"kind": "tests.extensions:BumperPlant", "slip": 0.1},
        "sim": {"t_final": 2.0, "dt": 0.1},
    }
    cfg = RunConfig.from_dict(raw)
    assert isinstance(cfg.make_law(), SineLaw) and cfg.make_law().gain == 0.3
    assert isinstance(cfg.make_sensor(), QuantizedBearingSensor)
    assert sorted(cfg.make_graph().neighbor_table()[2]) == [0, 1, 3, 4]
    traj = run_config(cfg)
    assert traj.status == "ok" and traj.config["law"]["kind"] == "tests.extensions:SineLaw"
    with pytest.raises(ConfigError, match="law.gian: got 0.3; unknown key.*omega0, gain"):
        RunConfig.from_dict({**raw, "law": {"kind": "tests.extensions:SineLaw", "gian": 0.3}})
    with pytest.raises(ConfigError, match="law.omega0: got None; required"):
        RunConfig.from_dict({**raw, "law": {"kind": "tests.extensions:SineLaw"}})
    with pytest.raises(ConfigError, match="sensing.step_deg: got -1"):
        RunConfig.from_dict({**raw, "sensing": {"kind": raw["sensing"]["kind"], "step_deg": -1}})


@pytest.mark.parametrize(
    "graph",
    [
        complete(5),
        ring(6),
        directed_ring(4),
        from_edges(5, [(0, 1), (1, 2), (3, 4)]),
        from_edges(5, [(0, 1), (1, 2), (3, 4), (4, 0)], directed=True),
    ],
    ids=["complete", "ring", "directed_ring", "undirected_edges", "directed_edges"],
)
def test_graph_description_rebuilds_an_equal_graph(graph):
    back = graph_from_description(json.loads(json.dumps(graph.describe())))
    assert (back.kind, back.n, back.directed) == (graph.kind, graph.n, graph.directed)
    assert np.array_equal(back.neighbor_table(), graph.neighbor_table())


def test_law_sensor_plant_descriptions_rebuild_equal_objects():
    cfg = RunConfig.from_dict(BASE)
    for law in (BearingOnlyLaw(0.2, 0.1), BearingAvoidanceLaw(-0.3, 0.1, 0.05, 0.7), SineLaw(0.2)):
        assert LAWS.build(law.describe(), cfg) == law
    for sensor in (
        SENSORS.build({"kind": "bearing", "noise_deg": 2.0, "delay_s": 0.3}, cfg),
        SENSORS.build({"kind": "tracking", "ekf": False}, cfg),
        QuantizedBearingSensor(step_deg=3.0),
    ):
        assert SENSORS.build(sensor.describe(), cfg).describe() == sensor.describe()
    plant = BumperPlant(0.2, 0.1)
    assert PLANTS.build(plant.describe(), cfg).describe() == plant.describe()


def test_a_saved_run_rebuilds_equal_models(tmp_path):
    import warnings

    from circform.rebuild import RunModels, models_equal, rebuild_models
    from circform.sensing import BearingSensor, DelayedSensor
    from circform.trajectory import Trajectory

    graph = from_edges(5, [(0, 1), (1, 2), (2, 3), (3, 4)])  # an undirected path
    models = RunModels(
        graph=graph,
        law=BearingAvoidanceLaw(0.2, 0.1, 0.05, 0.8),
        sensor=DelayedSensor(BearingSensor(noise_deg=1.0, fov_deg=270.0), 0.2),
        actuator=DifferentialDrive(0.2, 0.05, 6.0, omega_max=1.5),
        plant=BumperPlant(slip=0.1),
    )
    traj = simulate(
        _x0(2, 5),
        graph=models.graph,
        law=models.law,
        sensor=models.sensor,
        actuator=models.actuator,
        plant=models.plant,
        v=0.2,
        dt=0.1,
        t_final=1.0,
        integrator="sampled",
        omega_max=1.5,
    )
    back = Trajectory.load(traj.save(tmp_path / "run.npz"))
    assert back.config["graph"]["directed"] is False
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "graph is directed" warning on reload
        rebuilt = rebuild_models(back.config)
        back.summary()
    assert models_equal(rebuilt, models)
    assert not rebuilt.graph.directed and rebuilt.graph.is_symmetric()
    assert rebuilt.law == models.law and isinstance(rebuilt.plant, BumperPlant)
    # and the rebuilt models run the same numbers
    again = simulate(
        _x0(2, 5),
        **{k: getattr(rebuilt, k) for k in ("graph", "law", "sensor", "actuator", "plant")},
        v=0.2,
        dt=0.1,
        t_final=1.0,
        integrator="sampled",
        omega_max=1.5,
    )
    assert np.array_equal(again.x, traj.x)


def test_a_saved_config_run_rebuilds_its_models(tmp_path):
    from circform.rebuild import models_equal, rebuild_models
    from circform.trajectory import Trajectory

    cfg = RunConfig.from_toml(ROOT / "examples" / "paper" / "fig8_scarab_tracked.toml")
    cfg = cfg.with_overrides({"sim.t_final": 1.0, "init.batch": 1})
    traj = Trajectory.load(run_config(cfg).save(tmp_path / "run.npz"))
    rebuilt = rebuild_models(traj.config)
    original = rebuild_models(run_config(cfg).config)
    assert models_equal(rebuilt, original)
    assert rebuilt.law == cfg.make_law()
    assert rebuilt.sensor.describe() == cfg.make_sensor().describe()
    assert rebuilt.actuator.describe() == cfg.make_actuator().describe()


@pytest.mark.parametrize(
    "old",
    [
        "circform.sensors",
        "circform.actuation",
        "circform.analysis.roa",
        "circform.analysis.robustness",
    ],
)
def test_old_homes_are_gone(old):
    import importlib

    with pytest.raises(ModuleNotFoundError):
        importlib.import_module(old)


class _DrawingPlant(BumperPlant):
    """Draws from its generator every step (and keeps the draws)."""

    def reset(self, x0, *, rng):
        super().reset(x0, rng=rng)
        self._rng, self.draws = rng, []

    def step(self, command, dt):
        self.draws.append(self._rng.normal())
        return super().step(command, dt)


def test_a_plant_draws_from_its_own_seeded_stream():
    from circform.sensing import BearingSensor

    kw = dict(graph=ring(5), law=BearingOnlyLaw(0.2, 0.1), v=0.2, dt=0.1, t_final=1.0)
    kw.update(integrator="sampled")

    def run(seed):
        rng, plant = np.random.default_rng(seed), _DrawingPlant()
        before = rng.bit_generator.state
        traj = simulate(_x0(), **kw, sensor=BearingSensor(noise_deg=3.0), plant=plant, rng=rng)
        assert rng.bit_generator.state == before  # the caller's generator is not consumed
        return traj, plant.draws

    (a, draws_a), (b, draws_b), (_, draws_c) = run(5), run(5), run(6)
    assert np.array_equal(a.x, b.x) and draws_a == draws_b and len(draws_a) == 10
    assert draws_a != draws_c
