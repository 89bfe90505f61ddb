"""docs/EXTENDING.md as written: a user's law, sensor, plant and graph kind, named by
``"module:Class"``, run through ``circform run``, a sweep and the ROS controller core."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from circform.config import RunConfig, run_config
from circform.graphs import complete
from circform.laws import BearingOnlyLaw
from circform.rebuild import rebuild_models
from circform.ros.control import ControllerCore, law_node_parameters, make_settings
from circform.ros.controller import PARAMETERS
from circform.ros.params import REQUIRED
from circform.sensing import ideal_measurements
from circform.sim import random_initial_states, simulate
from circform.trajectory import Trajectory
from tests.conftest import ROOT
from tests.extensions import SineLaw

DOC = ROOT / "docs" / "EXTENDING.md"
EXPECTED = {"mylaws.py", "mysensors.py", "myplants.py", "mygraphs.py", "extended.toml"}


def doc_files() -> dict[str, str]:
    """Every fenced block of the page whose first line is ``# <file name>``."""
    blocks = re.findall(r"```(?:python|toml)\n# (\S+)\n(.*?)```", DOC.read_text(), flags=re.S)
    return {name: body for name, body in blocks}


@pytest.fixture(scope="module")
def doc_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("extending")
    for name, body in doc_files().items():
        (folder / name).write_text(body)
    sys.path.insert(0, str(folder))
    yield folder
    sys.path.remove(str(folder))
    for name in ("mylaws", "mysensors", "myplants", "mygraphs"):
        sys.modules.pop(name, None)


def cli(*args: str, pythonpath: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": f"{pythonpath}{os.pathsep}{ROOT / 'src'}"}
    return subprocess.run(
        [sys.executable, "-m", "circform.cli.main", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )


def controller_parameters(**given) -> dict:
    p = {k: d for k, (_, d) in PARAMETERS.items() if d is not REQUIRED}
    return {**p, "robot": "robot0", "neighbors": ["robot1", "robot2", "robot3", "robot4"], **given}


def test_the_page_has_every_worked_example():
    assert set(doc_files()) == EXPECTED


def test_the_doc_run_goes_through_circform_run(doc_dir, tmp_path):
    out = tmp_path / "out"
    done = cli("run", str(doc_dir / "extended.toml"), "--out", str(out), "--no-plots", "--quiet",
               pythonpath=doc_dir)  # fmt: skip
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n"] == 6
    traj = Trajectory.load(out / "trajectory.npz")
    assert traj.status == "ok" and traj.t[-1] == pytest.approx(120.0)
    assert traj.config["law"] == {
        "kind": "mylaws:NormalizedBearingLaw",
        "omega0": 0.2,
        "kappa": 0.1,
    }
    assert traj.config["sensor"] == {"kind": "mysensors:QuantizedBearingSensor", "step_deg": 2.0}
    models = rebuild_models(traj.config)
    assert list(models.graph.out_degree()) == [4] * 6  # i +- 1, i +- 2
    assert models.plant.describe() == {"kind": "myplants:SlippingUnicycle", "slip": 0.1}
    # the slipping plant covered 90 % of the commanded chord in every step
    chord = np.linalg.norm(np.diff(traj.x[0, :, :, :2], axis=0), axis=-1)
    half = 0.5 * traj.omega[0, :-1] * 0.1
    expected = 0.9 * 0.2 * 0.1 * np.sin(half) / half
    np.testing.assert_allclose(chord, expected, rtol=1e-9)
    assert np.all(traj.speed == 0.2)  # the actuator applied the commanded speed


def test_a_misspelled_key_of_a_user_kind_is_one_line_and_exit_2(doc_dir, tmp_path):
    text = (doc_dir / "extended.toml").read_text().replace("step_deg = 2.0", "step_dg = 2.0")
    (tmp_path / "typo.toml").write_text(text)
    done = cli("run", str(tmp_path / "typo.toml"), "--out", str(tmp_path / "o"),
               pythonpath=doc_dir)  # fmt: skip
    assert done.returncode == 2
    line = (
        "sensing.step_dg: got 2.0; unknown key for kind 'mysensors:QuantizedBearingSensor'; "
        "allowed: step_deg, delay_s"
    )
    assert line in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert line in " ".join(DOC.read_text().split())  # the page quotes it as it is


def test_the_doc_law_is_law_17_with_gain_over_degree(doc_dir):
    from mylaws import NormalizedBearingLaw

    x0 = random_initial_states(np.random.default_rng(4), 3, 5, arena=3.0)
    kw = dict(graph=complete(5), v=0.2, dt=0.1, t_final=30.0, integrator="sampled")
    mine = simulate(x0, law=NormalizedBearingLaw(0.2, 0.4), **kw)
    paper = simulate(x0, law=BearingOnlyLaw(0.2, 0.1), backend="numpy", **kw)
    np.testing.assert_allclose(mine.x, paper.x, atol=1e-9)


def test_the_doc_law_runs_in_the_ros_controller_core(doc_dir):
    from mylaws import NormalizedBearingLaw

    law = NormalizedBearingLaw(-0.25, 0.12)
    params = controller_parameters(**law_node_parameters(law, "mylaws:NormalizedBearingLaw"))
    settings = make_settings(params)
    assert settings.law == law
    graph = complete(5)
    x = random_initial_states(np.random.default_rng(9), 1, 5, arena=3.0, min_separation=0.2)
    expected = law(ideal_measurements(x, graph))
    core = ControllerCore(settings)
    assert core.measure(0.0, x[0, 0], x[0, 1:, :2])
    assert core.command(0.0)[1] == pytest.approx(expected[0, 0], abs=1e-12)


def test_a_law_in_a_test_module_runs_through_circform_run_and_the_controller(tmp_path):
    toml = tmp_path / "sine.toml"
    toml.write_text(
        "[robots]\nn = 5\nv = 0.2\n"
        '[law]\nkind = "tests.extensions:SineLaw"\nomega0 = 0.2\ngain = 0.3\n'
        "[sim]\nt_final = 10.0\n"
    )
    done = cli("run", str(toml), "--out", str(tmp_path / "o"), "--no-plots", "--quiet",
               pythonpath=ROOT)  # fmt: skip
    assert done.returncode == 0, done.stderr
    traj = Trajectory.load(tmp_path / "o" / "trajectory.npz")
    direct = run_config(RunConfig.from_toml(toml))
    assert np.array_equal(traj.x, direct.x)
    law = SineLaw(0.2, 0.3)
    cfg = RunConfig.from_toml(toml)
    assert cfg.make_law() == law
    from circform.ros.launch import LaunchOptions, node_parameters

    robot0 = node_parameters(cfg, LaunchOptions())["robot0_controller"]
    assert robot0["law"] == "tests.extensions:SineLaw"
    assert json.loads(robot0["law_params"]) == {"gain": 0.3}
    settings = make_settings(controller_parameters(**robot0))
    assert settings.law == law
    x = traj.x[:, 37]
    core = ControllerCore(settings)
    assert core.measure(3.7, x[0, 0], x[0, 1:, :2])
    expected = law(ideal_measurements(x, complete(5)))[0, 0]
    assert core.command(3.7)[1] == pytest.approx(expected, abs=1e-12)
    assert math.isclose(traj.omega[0, 37, 0], expected, abs_tol=1e-12)


def test_the_controller_validates_a_user_laws_parameters():
    from circform.errors import ConfigError

    base = controller_parameters(law="tests.extensions:SineLaw")
    with pytest.raises(ConfigError, match="law.gian: got 0.3; unknown key"):
        make_settings({**base, "law_params": '{"gian": 0.3}'})
    with pytest.raises(ConfigError, match="law_params: got '\\[1\\]'; expected a JSON object"):
        make_settings({**base, "law_params": "[1]"})
    with pytest.raises(ConfigError, match="law.kind: got 'nope'.*bearing_only"):
        make_settings({**base, "law": "nope"})


def test_a_sweep_over_a_user_laws_parameter(tmp_path):
    pytest.importorskip("pyarrow")
    from circform.sweep import read_table, run_sweep, sweep_from_dict

    spec = {
        "base": {
            "robots": {"n": 4, "v": 0.2},
            "law": {"kind": "tests.extensions:SineLaw", "omega0": 0.2},
            "sim": {"integrator": "sampled", "dt": 0.2, "t_final": 10.0},
        },
        "sweep": {
            "name": "s",
            "seed": 3,
            "trials": 2,
            "chunk": 2,
            "grid": {"law.gain": [0.1, 0.5]},
        },
    }
    run_sweep(sweep_from_dict(spec), tmp_path, workers=1)
    df = read_table(tmp_path)
    assert len(df) == 4 and df["error"].isna().all()
    assert sorted(set(df["law.gain"])) == [0.1, 0.5]


def test_a_user_graph_kind_reaches_the_ros_tracker_as_edges(doc_dir):
    from circform.ros.launch import LaunchOptions, node_parameters
    from circform.ros.tracker import neighbor_names

    raw = {
        "robots": {"n": 6, "v": 0.2},
        "graph": {"kind": "mygraphs:CirculantGraph", "offsets": [1, 2]},
        "law": {"kind": "bearing_only", "omega0": 0.2, "kappa": 0.1},
        "sim": {"t_final": 10.0},
    }
    cfg = RunConfig.from_dict(raw)
    params = node_parameters(cfg, LaunchOptions())
    tracker = next(v for k, v in params.items() if "tracker" in k)
    assert tracker["graph"] == "edges" and tracker["directed"] is False
    names = neighbor_names(tracker["robots"], tracker["graph"], tracker["edges"], False)
    table = cfg.make_graph().neighbor_table()
    assert names == [[f"robot{j}" for j in row if j >= 0] for row in table]
    assert params["robot0_controller"]["neighbors"] == names[0] == [
        "robot1", "robot2", "robot4", "robot5"
    ]  # fmt: skip
