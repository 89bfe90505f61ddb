"""Sweeps: Parquet rows per trial, coordinate seeds, executors agree, resume after SIGKILL."""

import importlib
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from circform.errors import ConfigError, MissingExtraError
from circform.studies.roa import ROA_BASE, trial_seed
from circform.sweep import load_sweep, read_table, run_sweep, sweep_from_dict

BASE = {
    **ROA_BASE,
    "robots": {"n": 4, "v": 0.2},
    "sim": {"integrator": "sampled", "dt": 0.2, "t_final": 40.0, "record_every": 5},
    "convergence": {"dwell_s": 5.0},
}


def spec_dict(**sweep):
    params = {"name": "t", "seed": 11, "trials": 4, "chunk": 2, "grid": {"robots.n": [3, 4]}}
    params.update(sweep)
    return {"base": BASE, "sweep": params}


def table(path):
    return pq.read_table(path / "trials.parquet")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    run_sweep(sweep_from_dict(spec_dict()), out, workers=1)
    return out


def test_one_row_per_trial_with_config_and_seed(reference):
    df = read_table(reference)
    assert len(df) == 8
    assert list(df["point"]) == [0, 0, 0, 0, 1, 1, 1, 1]
    assert list(df["robots.n"]) == [3, 3, 3, 3, 4, 4, 4, 4]
    for row in df.itertuples():
        assert row.seed == trial_seed(11, (row.point, row.trial))
    assert set(df["outcome"]) <= {"polygon", "not_converged", "collision"}
    assert df["error"].isna().all()
    assert (df["min_distance_m"] > 0).all() and (df["final_order_parameter"] >= 0).all()
    assert df.loc[df["outcome"] == "polygon", "convergence_time_s"].notna().all()


def test_processes_equal_serial(reference, tmp_path):
    run_sweep(sweep_from_dict(spec_dict()), tmp_path, workers=2)
    assert table(tmp_path).equals(table(reference))


def test_dask_local_cluster_equals_local(reference, tmp_path):
    pytest.importorskip("distributed")
    result = run_sweep(sweep_from_dict(spec_dict()), tmp_path, dask="local", workers=2)
    assert result.ran_trials == 8
    assert table(tmp_path).equals(table(reference))


def test_dask_scheduler_address_equals_local(reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        result = run_sweep(sweep_from_dict(spec_dict()), tmp_path, dask=cluster.scheduler_address)
    assert result.ran_trials == 8
    assert table(tmp_path).equals(table(reference))


def test_unreachable_scheduler_is_a_config_error(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    import circform.sweep.dask_executor as dask_executor

    monkeypatch.setattr(dask_executor, "CONNECT_TIMEOUT_S", 1.0)
    with pytest.raises(ConfigError, match="--dask"):
        run_sweep(sweep_from_dict(spec_dict()), tmp_path, dask="tcp://127.0.0.1:1")


def test_chunk_size_does_not_change_rows(reference, tmp_path):
    run_sweep(sweep_from_dict(spec_dict(chunk=3)), tmp_path, workers=1)
    assert table(tmp_path).equals(table(reference))


def test_rerun_skips_done_trials(reference):
    again = run_sweep(sweep_from_dict(spec_dict()), reference, workers=1)
    assert again.ran_trials == 0 and again.resumed_trials == 8


def test_failing_trials_become_failed_rows(tmp_path):
    spec = sweep_from_dict(spec_dict(grid={"law.kappa": [0.1, -1.0]}, trials=3))
    run_sweep(spec, tmp_path, workers=1)
    df = read_table(tmp_path)
    ok, bad = df[df["point"] == 0], df[df["point"] == 1]
    assert len(ok) == 3 and (ok["outcome"] != "failed").all()
    assert len(bad) == 3 and (bad["outcome"] == "failed").all()
    assert bad["error"].str.contains("law.kappa").all()
    assert (bad["law.kappa"] == -1.0).all()


# the reference backend keeps chunks slow enough to be killed mid-run whatever "auto" finds
SLOW = {
    "t_final": 1200.0,
    "dt": 0.2,
    "record_every": 25,
    "integrator": "sampled",
    "backend": "numpy",
}


def test_killed_sweep_resumes_to_the_same_table(tmp_path):
    raw = spec_dict(trials=12, chunk=1, grid={"robots.n": [5]})
    raw["base"] = {**BASE, "sim": SLOW}
    full = tmp_path / "full"
    run_sweep(sweep_from_dict(raw), full, workers=1)
    killed = tmp_path / "killed"
    script = textwrap.dedent(
        f"""
        from circform.sweep import run_sweep, sweep_from_dict
        run_sweep(sweep_from_dict({raw!r}), {str(killed)!r}, workers=1)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script])
    parts = killed / "parts"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if parts.is_dir() and len(list(parts.glob("*.parquet"))) >= 3:
            break
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    n_parts = len(list(parts.glob("*.parquet")))
    assert 3 <= n_parts < 12, "the sweep was not interrupted mid-run"
    assert not (killed / "trials.parquet").exists()
    resumed = run_sweep(sweep_from_dict(raw), killed, workers=1)
    assert resumed.resumed_trials == n_parts and resumed.ran_trials == 12 - n_parts
    assert table(killed).equals(table(full))


def test_random_axes_are_seeded(tmp_path):
    rnd = {"samples": 3, "law.kappa": {"uniform": [0.05, 0.2]}, "graph.kind": {"choice": ["ring"]}}
    a = sweep_from_dict(spec_dict(random=rnd)).points()
    b = sweep_from_dict(spec_dict(random=rnd)).points()
    c = sweep_from_dict(spec_dict(random=rnd, seed=12)).points()
    assert [p.overrides for p in a] == [p.overrides for p in b] != [p.overrides for p in c]
    assert len(a) == 6 and a[0].coordinates == (0, 0) and a[5].coordinates == (1, 2)
    assert all(0.05 <= p.overrides["law.kappa"] <= 0.2 for p in a)


def test_folder_of_another_sweep_is_refused(reference):
    with pytest.raises(ConfigError, match="another sweep"):
        run_sweep(sweep_from_dict(spec_dict(seed=99)), reference, workers=1)


def test_bad_specs():
    with pytest.raises(ConfigError, match="sweep.trial"):
        sweep_from_dict({"base": BASE, "sweep": {"trial": 3}})
    with pytest.raises(ConfigError, match="sweep.grid.robots.n"):
        sweep_from_dict(spec_dict(grid={"robots.n": []}))
    with pytest.raises(ConfigError, match="base"):
        sweep_from_dict({"sweep": {}})
    with pytest.raises(ConfigError, match="sweep.random.law.kappa"):
        sweep_from_dict(spec_dict(random={"samples": 2, "law.kappa": [1, 2]}))


def test_example_sweeps_load():
    from pathlib import Path

    folder = Path(__file__).parent.parent / "examples" / "sweeps"
    files = sorted(folder.glob("*.toml"))
    assert len(files) >= 2
    for f in files:
        assert load_sweep(f).total_trials > 0


def test_plots(reference, tmp_path):
    pytest.importorskip("matplotlib")
    from circform.sweep.plots import plot_sweep

    paths = plot_sweep(read_table(reference), sweep_from_dict(spec_dict()), tmp_path)
    assert [p.name for p in paths] == ["outcomes_vs_robots_n.png"]
    assert paths[0].stat().st_size > 1000


def test_dask_without_extra_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    monkeypatch.delitem(sys.modules, "circform.sweep.dask_executor", raising=False)
    with pytest.raises(MissingExtraError, match=r"Dask sweeps.*circform\[sweep\]"):
        importlib.import_module("circform.sweep.dask_executor")
    monkeypatch.delitem(sys.modules, "circform.sweep.dask_executor", raising=False)


def test_seed_table_matches_numpy_seedsequence():
    seq = np.random.SeedSequence(entropy=11, spawn_key=(1, 2))
    assert trial_seed(11, (1, 2)) == int(seq.generate_state(1, np.uint64)[0] >> np.uint64(1))


def test_joint_grid_axis():
    spec = sweep_from_dict(spec_dict(grid={"robots.n,sim.t_final": [[3, 30.0], [4, 50.0]]}))
    assert spec.axes == ["robots.n", "sim.t_final"]
    assert [p.overrides for p in spec.points()] == [
        {"robots.n": 3, "sim.t_final": 30.0},
        {"robots.n": 4, "sim.t_final": 50.0},
    ]
    with pytest.raises(ConfigError, match="lists of 2 values"):
        sweep_from_dict(spec_dict(grid={"robots.n,sim.t_final": [3, 4]}))


def test_cli_sweep(tmp_path, capsys):
    import json

    from circform.cli.main import main

    spec = tmp_path / "s.toml"
    spec.write_text(
        textwrap.dedent(
            """
            [base]
            robots = { n = 4, v = 0.2 }
            graph = { kind = "ring" }
            law = { kind = "bearing_only", omega0 = 0.2, kappa = 0.1 }
            sim = { integrator = "sampled", dt = 0.2, t_final = 30.0, record_every = 5 }
            [sweep]
            seed = 3
            trials = 2
            [sweep.grid]
            "robots.n" = [3, 4]
            """
        )
    )
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["total_trials"] == 4 and data["ran_trials"] == 4
    assert (out / "plots" / "outcomes_vs_robots_n.png").is_file()
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--no-plots"]) == 0
    assert "(0 run now, 4 resumed)" in capsys.readouterr().out
    assert main(["sweep", str(tmp_path / "missing.toml"), "--out", str(out)]) == 2
    assert "no such file" in capsys.readouterr().err
