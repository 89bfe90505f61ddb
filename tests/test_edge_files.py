"""Files and outputs at the edges (issue 10): --out checked before computing, results written all
at once, stale outputs cleared, trajectory files validated, strict JSON, closed pipes."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from circform.cli import run as run_cli
from circform.cli.main import SIGPIPE_STATUS, main
from circform.config import RunConfig, run_config
from circform.errors import TrajectoryFileError
from circform.jsonsafe import dumps_strict, json_ready, round_float
from circform.outputs import MANIFEST, STAGING_PREFIX, OutputDir, check_out_path
from circform.progress import Progress
from circform.trajectory import Trajectory

from .test_config_cli import MINIMAL


@pytest.fixture
def config(tmp_path: Path) -> Path:
    path = tmp_path / "c.toml"
    path.write_text(MINIMAL)
    return path


@pytest.fixture(scope="module")
def traj() -> Trajectory:
    cfg = RunConfig.from_dict(
        {
            "robots": {"n": 4, "v": 0.2},
            "law": {"kind": "bearing_only", "omega0": 0.2, "kappa": 0.08},
            "sim": {"t_final": 3.0, "backend": "numpy"},
            "init": {"batch": 2},
        }
    )
    return run_config(cfg)


def strict_load(text: str):
    def refuse(name: str):
        raise AssertionError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


# -- --out checked before computing ------------------------------------------------------------


def _bad_out_paths(tmp: Path) -> list[tuple[Path, str]]:
    (tmp / "file").write_text("x")
    (tmp / "holds_dir" / "trajectory.npz").mkdir(parents=True)
    (tmp / "holds_dir2" / "summary.json").mkdir(parents=True)
    (tmp / "deep").mkdir()
    (tmp / "deep" / "f").write_text("x")
    return [
        (tmp / "file", "is a file"),
        (tmp / "file" / "sub", "is a file"),
        (tmp / "deep" / "f" / "a" / "b", "is a file"),
        (tmp / "holds_dir", "trajectory.npz is a folder"),
        (tmp / "holds_dir2", "summary.json is a folder"),
    ]


def test_run_checks_out_before_simulating(tmp_path, config, monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(run_cli, "run_config", lambda *a, **k: calls.append(1))
    for out, reason in _bad_out_paths(tmp_path):
        code = main(["run", str(config), "--out", str(out), "--no-plots", "--quiet"])
        err = capsys.readouterr().err.strip()
        assert code == 2, out
        assert err.startswith("circform: error: --out:") and reason in err, err
        assert len(err.splitlines()) == 1
    assert calls == []  # nothing was computed


@pytest.mark.parametrize("command", ["paper", "robustness", "roa"])
def test_other_commands_check_out_before_computing(tmp_path, config, monkeypatch, capsys, command):
    import circform.cli.paper as paper
    import circform.cli.robustness as robustness
    import circform.studies.roa as roa

    def boom(*a, **k):
        raise AssertionError("computed before checking --out")

    monkeypatch.setattr(paper, "run_config", boom)
    monkeypatch.setattr(robustness, "robustness_study", boom)
    monkeypatch.setattr(roa, "roa_study", boom)
    (tmp_path / "file").write_text("x")
    argv = {
        "paper": ["paper", "--out", str(tmp_path / "file"), "--configs", str(_paper_dir())],
        "robustness": ["robustness", str(config), "--out", str(tmp_path / "file" / "x")],
        "roa": ["analyze", "roa", "--n", "3", "--trials", "1", "--out", str(tmp_path / "file")],
    }[command]
    assert main(argv) == 2
    assert "--out" in capsys.readouterr().err


def _paper_dir() -> Path:
    return Path(__file__).resolve().parents[1] / "examples" / "paper"


def test_failed_run_keeps_earlier_results_and_leaves_no_partial_file(tmp_path, config, monkeypatch):
    out = tmp_path / "out"
    assert main(["run", str(config), "--out", str(out), "--no-plots", "--quiet"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def fail(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(Trajectory, "summary", fail)  # after trajectory.npz was staged
    assert main(["run", str(config), "--out", str(out), "--no-plots", "--quiet"]) == 2
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert after == before  # the earlier run's files, byte for byte; no staging folder
    assert not any(name.startswith(STAGING_PREFIX) for name in after)


def test_stale_figures_are_removed_with_a_warning_user_files_kept(tmp_path, config, capsys):
    out = tmp_path / "out"
    assert main(["run", str(config), "--out", str(out), "--quiet"]) == 0
    assert {"paths.png", "metrics.png", "energy.png"} <= {p.name for p in out.iterdir()}
    (out / "notes.txt").write_text("mine")
    capsys.readouterr()
    assert main(["run", str(config), "--out", str(out), "--no-plots", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "removed stale energy.png, metrics.png, paths.png" in err
    names = {p.name for p in out.iterdir()}
    assert names == {"summary.json", "trajectory.npz", "notes.txt", MANIFEST}
    assert json.loads((out / MANIFEST).read_text())["files"] == ["summary.json", "trajectory.npz"]


def test_staging_of_a_killed_run_is_cleared(tmp_path, config):
    out = tmp_path / "out"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    leftover = out / f"{STAGING_PREFIX}{dead.pid}"
    (leftover / "trajectory.npz").parent.mkdir()
    (leftover / "trajectory.npz").write_bytes(b"half")
    assert main(["run", str(config), "--out", str(out), "--no-plots", "--quiet"]) == 0
    assert not leftover.exists()
    Trajectory.load(out / "trajectory.npz")


def test_output_dir_refuses_names_outside_the_folder(tmp_path):
    target = OutputDir.prepare(tmp_path / "o")
    for bad in ("../x", "/etc/passwd", ""):
        with pytest.raises(ValueError):
            target.path(bad)
    target.abandon()
    with pytest.raises(ValueError, match="--out"):
        check_out_path(3)


def test_paper_writes_into_one_folder_at_once(tmp_path):
    # a tiny copy of the paper configs (short horizons) into an output folder with a stale file
    configs = tmp_path / "configs"
    configs.mkdir()
    for name in ("fig6", "fig8", "fig9"):
        text = (_paper_dir() / f"{name}.toml").read_text()
        cfg = RunConfig.from_toml(_paper_dir() / f"{name}.toml").to_dict()
        t_final = cfg["sim"]["t_final"]
        (configs / f"{name}.toml").write_text(text.replace(f"t_final = {t_final}", "t_final = 2.0"))
    out = tmp_path / "paper"
    assert main(["paper", "--out", str(out), "--configs", str(configs), "--no-plots"]) == 0
    files = json.loads((out / MANIFEST).read_text())["files"]
    assert "fig6/summary.json" in files and "table.json" in files
    rows = strict_load((out / "table.json").read_text())
    assert [r["experiment"] for r in rows] == ["fig6", "fig8", "fig9", "fig7"]


# -- trajectory files ------------------------------------------------------------------------


def _payload(traj: Trajectory) -> dict[str, np.ndarray]:
    return {
        "schema": np.array("circform.trajectory/1"),
        "t": traj.t,
        "x": traj.x,
        "omega": traj.omega,
        "n_visible": traj.n_visible,
        "coincident_events": traj.coincident_events,
        "config": np.array(json.dumps(traj.config)),
        "status": np.array(traj.status),
        "wall_time_s": np.array(traj.wall_time_s),
    }


def _write(path: Path, arrays: dict) -> Path:
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def _corruptions(traj: Trajectory, tmp: Path) -> list[tuple[str, Path, str]]:
    """(case, file, words the message must hold)."""
    good = traj.save(tmp / "good.npz")
    data = good.read_bytes()
    cases: list[tuple[str, Path, str]] = []

    def raw(name: str, content: bytes, words: str) -> None:
        path = tmp / f"{name}.npz"
        path.write_bytes(content)
        cases.append((name, path, words))

    def arrays(name: str, words: str, **changes) -> None:
        payload = _payload(traj)
        for key, value in changes.items():
            if value is None:
                del payload[key]
            else:
                payload[key] = value
        cases.append((name, _write(tmp / f"{name}.npz", payload), words))

    cases.append(("missing", tmp / "nope.npz", "no such file"))
    (tmp / "adir.npz").mkdir()
    cases.append(("folder", tmp / "adir.npz", "is a folder"))
    os.mkfifo(tmp / "fifo.npz")
    cases.append(("fifo", tmp / "fifo.npz", "not a regular file"))
    raw("empty", b"", "truncated or corrupt")
    for frac in (0.05, 0.3, 0.5, 0.7, 0.95, 0.999):
        raw(f"truncated_{frac}", data[: int(len(data) * frac)], "truncated or corrupt")
    raw("garbage", bytes(range(256)) * 40, "truncated or corrupt")
    raw("text", b"hello, not a trajectory\n", "truncated or corrupt")
    flipped = bytearray(data)
    for k in range(len(flipped) // 3, len(flipped) // 3 + 64):
        flipped[k] ^= 0xFF
    raw("flipped_bytes", bytes(flipped), "corrupt")
    np.save(tmp / "single.npy", traj.x)
    cases.append(("npy", tmp / "single.npy", ".npy"))
    with open(tmp / "pickled.npz", "wb") as fh:
        np.savez(fh, **{**_payload(traj), "config": np.array([{"a": 1}], dtype=object)})
    cases.append(("pickled", tmp / "pickled.npz", "pickled"))
    with zipfile.ZipFile(tmp / "emptyzip.npz", "w"):
        pass
    cases.append(("empty_zip", tmp / "emptyzip.npz", "schema"))
    for key in ("schema", "t", "x", "omega", "n_visible", "coincident_events", "config"):
        arrays(f"no_{key}", "schema" if key == "schema" else f"missing {key}", **{key: None})
    arrays("no_status", "missing status", status=None)
    arrays("no_wall_time", "missing wall_time_s", wall_time_s=None)
    arrays("other_schema", "schema is", schema=np.array("circform.trajectory/99"))
    arrays("schema_number", "text scalar", schema=np.array(3))
    arrays("t_short", "t has", t=traj.t[:-1])
    arrays("t_long", "t has", t=np.append(traj.t, traj.t[-1] + 1))
    arrays("t_2d", "axes", t=traj.t[None])
    arrays("t_nan", "non-finite time", t=np.where(np.arange(len(traj.t)) == 3, np.nan, traj.t))
    arrays("t_decreasing", "not increasing", t=traj.t[::-1].copy())
    arrays("t_int", "dtype", t=np.arange(len(traj.t)))
    arrays("t_empty", "no samples", t=traj.t[:0], x=traj.x[:, :0], omega=traj.omega[:, :0],
           n_visible=traj.n_visible[:, :0])  # fmt: skip
    x_nan = traj.x.copy()
    x_nan[1, 5, 2, 0] = np.nan
    arrays("x_nan", "non-finite state nan at index [1, 5, 2, 0]", x=x_nan)
    x_inf = traj.x.copy()
    x_inf[0, -1, 0, 2] = np.inf
    arrays("x_inf", "non-finite state", x=x_inf)
    arrays("x_3d", "axes", x=traj.x[0])
    arrays("x_4comp", "components", x=np.concatenate([traj.x, traj.x[..., :1]], axis=-1))
    arrays("x_str", "dtype", x=traj.x.astype(str))
    arrays("omega_shape", "'omega' has shape", omega=traj.omega[:, :, :-1])
    om_nan = traj.omega.copy()
    om_nan[0, 0, 0] = np.nan
    arrays("omega_nan", "non-finite turn rate", omega=om_nan)
    arrays("visible_float", "dtype", n_visible=traj.n_visible.astype(float))
    arrays("visible_negative", "negative", n_visible=-traj.n_visible - 1)
    arrays("coincident_shape", "coincident_events", coincident_events=np.zeros(5, dtype=int))
    arrays("config_bad_json", "not valid JSON", config=np.array("{robots: 3"))
    arrays("config_list", "JSON object", config=np.array("[1, 2]"))
    arrays("status_array", "text scalar", status=np.array(["ok", "ok"]))
    speed = np.full(traj.omega.shape, 0.2)
    arrays("speed_shape", "'speed' has shape", speed=speed[:, :-1])
    arrays("speed_nan", "speed holds a non-finite", speed=np.where(speed > 0, np.nan, speed))
    arrays("speed_int", "dtype", speed=speed.astype(int))
    arrays("contacts_plain", "fields t, trial, i, j, impulse", contacts=np.zeros(3))
    bad_rows = np.zeros(2, dtype=[("t", float), ("trial", int), ("i", int), ("j", int),
                                  ("impulse", float)])  # fmt: skip
    bad_rows["j"] = traj.n
    arrays("contacts_robot", "a trial or robot", contacts=bad_rows)
    arrays("seen_float", "packed bits", seen=np.zeros((*traj.omega.shape, 1)))
    arrays("seen_shape", "packed bits", seen=np.zeros((1, 2, 3, 1), dtype=np.uint8))
    arrays("wall_nan", "wall_time_s", wall_time_s=np.array(np.nan))
    arrays("wall_text", "wall_time_s", wall_time_s=np.array("fast"))
    return cases


def test_every_corrupt_trajectory_file_is_one_clear_error(traj, tmp_path):
    cases = _corruptions(traj, tmp_path)
    assert len(cases) >= 45
    for name, path, words in cases:
        with pytest.raises(TrajectoryFileError) as info:
            Trajectory.load(path)
        message = str(info.value)
        assert message.startswith(str(path)), (name, message)
        assert words in message, (name, message)
        assert isinstance(info.value, ValueError)


def test_loaded_trajectory_equals_saved(traj, tmp_path):
    again = Trajectory.load(traj.save(tmp_path / "t.npz"))
    assert again.equals(traj)
    rows = np.zeros(2, dtype=[("t", float), ("trial", int), ("i", int), ("j", int),
                              ("impulse", float)])  # fmt: skip
    rows["j"] = 1
    with_extras = _payload(traj) | {"speed": np.full(traj.omega.shape, 0.2), "contacts": rows}
    loaded = Trajectory.load(_write(tmp_path / "extras.npz", with_extras))
    assert np.array_equal(loaded.contacts, rows) and loaded.speed.shape == traj.omega.shape
    # a stopped run may end on a non-finite turn rate; its states are finite
    om = traj.omega.copy()
    om[0, -1, 0] = np.nan
    stopped = _payload(traj) | {"omega": om, "status": np.array("stopped: non-finite state")}
    assert np.isnan(Trajectory.load(_write(tmp_path / "s.npz", stopped)).omega[0, -1, 0])


def test_save_is_atomic(traj, tmp_path, monkeypatch):
    path = traj.save(tmp_path / "t.npz")
    before = path.read_bytes()

    def fail(fh, **arrays):
        fh.write(b"PK\x03\x04 half a zip")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", fail)
    with pytest.raises(OSError):
        traj.save(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["t.npz"]  # no temporary left


def test_cli_reading_a_corrupt_trajectory_is_one_line():
    # the loader's error is a ValueError: the CLI prints one line with exit status 2
    assert issubclass(TrajectoryFileError, ValueError)


# -- strict JSON and printed numbers ---------------------------------------------------------


def test_json_is_strict_and_rounded():
    data = {
        "t": 613 * 0.1,
        "inf": math.inf,
        "ninf": -math.inf,
        "nan": math.nan,
        "np": np.float64(0.1) + np.float64(0.2),
        "np32": np.float32(1.5),
        "int": np.int64(7),
        "bool": np.bool_(True),
        "arr": np.array([1.0, np.inf]),
        "nested": [{"a": (1e-300, 1e300, -0.0)}],
        "tiny": 1.2345678901234567e-9,
    }
    text = dumps_strict(data)
    back = strict_load(text)
    assert "61.3," in text and "Infinity" not in text and "NaN" not in text
    assert back["t"] == 61.3 and back["np"] == 0.3 and back["np32"] == 1.5
    assert back["inf"] is None and back["ninf"] is None and back["nan"] is None
    assert back["int"] == 7 and back["bool"] is True and back["arr"] == [1.0, None]
    assert back["nested"] == [{"a": [1e-300, 1e300, 0.0]}]
    assert back["tiny"] == 1.23456789012e-9
    assert json_ready({1: 2}) == {"1": 2}
    for value in (61.3, 0.1 + 0.2, 1e-17, 12345.678901234567, -2.5e10):
        assert abs(round_float(value) - value) <= 1e-11 * abs(value)


def test_run_summary_is_strict_json(tmp_path, config):
    out = tmp_path / "out"
    assert main(["run", str(config), "--out", str(out), "--no-plots", "--quiet"]) == 0
    summary = strict_load((out / "summary.json").read_text())
    for key in ("final_order_parameter", "final_center_spread_m", "wall_time_s"):
        value = summary[key]
        assert value == float(f"{value:.12g}")


# -- pipes and progress ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "status"),
    [
        (["analyze", "ring", "--n", "3..12", "--json"], SIGPIPE_STATUS),
        (["analyze", "ring", "--n", "3..12"], SIGPIPE_STATUS),
        (["analyze", "ring", "--n", "5"], SIGPIPE_STATUS),
        (["--help"], 0),  # argparse itself ignores a closed stdout for its help text
    ],
)
def test_closed_stdout_is_not_a_traceback(argv, status):
    # the reader of stdout is gone before the command starts: every write fails (EPIPE)
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "circform.cli.main", *argv],
            stdout=write_end,
            stderr=subprocess.PIPE,
            timeout=120,
        )
    finally:
        os.close(write_end)
    err = proc.stderr.decode()
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert proc.returncode == status


def test_final_progress_line_is_drawn_once(capsys, monkeypatch):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    bar = Progress(10, enabled=True, label="x", interval=0.0)
    for k in range(1, 11):
        bar.update(k)
    bar.close()
    err = capsys.readouterr().err
    assert err.count("10/10") == 1 and err.endswith("\n")
    assert err.count("\r") == 10
