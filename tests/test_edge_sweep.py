"""Sweeps at the edges (issue 10): bad part files are quarantined and recomputed, rows are never
merged twice, one folder takes one sweep at a time, and pool workers die with the sweep whatever
kills it (faults on events: a part file appearing, never a timer)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from circform.errors import ConfigError
from circform.sweep import read_table, run_sweep, sweep_from_dict
from circform.sweep.table import QUARANTINE, lock_folder, part_name

from .test_sweep import BASE, spec_dict


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("edge_ref")
    run_sweep(sweep_from_dict(spec_dict()), out, workers=1)
    return out


def _table(path: Path):
    return pq.read_table(path / "trials.parquet")


def _copy(reference: Path, tmp_path: Path) -> Path:
    out = tmp_path / "sweep"
    shutil.copytree(reference, out)
    return out


def _damage(parts: Path) -> dict[str, str]:
    """Break part files in every way a disk, a crash or a hand can; returns name -> expected."""
    names = sorted(p.name for p in parts.glob("part-*.parquet"))
    assert len(names) == 4  # points 0, 1 x chunks of 2 trials
    a, b, c, d = names
    (parts / a).write_bytes(b"")  # zero bytes
    data = (parts / b).read_bytes()
    (parts / b).write_bytes(data[: len(data) // 2])  # truncated
    shutil.copy(parts / d, parts / c)  # rows of another chunk under c's name
    table = pq.read_table(parts / d)
    seeds = pa.array([s + 1 for s in table.column("seed").to_pylist()], pa.int64())
    pq.write_table(table.set_column(table.schema.get_field_index("seed"), "seed", seeds), parts / d)
    foreign = part_name(7, 0, 2)  # a point this sweep does not have
    shutil.copy(parts / c, parts / foreign)
    overlap = part_name(0, 0, 4)  # trials 0..3 of point 0: would merge rows twice
    pq.write_table(pa.concat_tables([pq.read_table(parts / c)] * 2), parts / overlap)
    return {
        a: "empty",
        b: "not a readable Parquet",
        c: "other trials",
        d: "other seeds",
        foreign: "no chunk",
        overlap: "no chunk",
    }


def test_bad_parts_are_quarantined_and_recomputed(reference, tmp_path):
    out = _copy(reference, tmp_path)
    expected = _damage(out / "parts")
    notices: list[str] = []
    result = run_sweep(sweep_from_dict(spec_dict()), out, workers=1, notify=notices.append)
    assert len(notices) == len(expected)
    for name, reason in expected.items():
        line = next(n for n in notices if n.startswith(f"part {name} "))
        assert reason in line and "run again" in line
        assert (out / QUARANTINE / name).is_file()
    assert _table(out).equals(_table(reference))  # every (point, trial) exactly once
    df = read_table(out)
    assert len(df) == 8 and not df.duplicated(["point", "trial"]).any()
    assert result.ran_trials == 8 and result.resumed_trials == 0
    again = run_sweep(sweep_from_dict(spec_dict()), out, workers=1, notify=notices.append)
    assert again.ran_trials == 0 and len(notices) == len(expected)


def test_cli_names_each_quarantined_part(reference, tmp_path, capsys):
    from circform.cli.main import main

    out = _copy(reference, tmp_path)
    (out / "parts" / part_name(0, 2, 4)).write_bytes(b"PAR1 nonsense")
    spec = tmp_path / "s.toml"
    import tomli_w

    spec.write_text(tomli_w.dumps(spec_dict()))
    assert main(["sweep", str(spec), "--out", str(out), "--no-plots", "--quiet"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("circform: sweep: part part-000000-0000002")
    assert _table(out).equals(_table(reference))


def test_one_sweep_per_folder_at_a_time(reference, tmp_path):
    out = _copy(reference, tmp_path)
    held = lock_folder(out)
    try:
        with pytest.raises(ConfigError, match="another circform sweep"):
            run_sweep(sweep_from_dict(spec_dict()), out, workers=1)
    finally:
        held.close()
    run_sweep(sweep_from_dict(spec_dict()), out, workers=1)


def test_unusable_out_folders(tmp_path):
    (tmp_path / "f").write_text("x")
    (tmp_path / "d" / "sweep.json").mkdir(parents=True)
    (tmp_path / "j").mkdir()
    (tmp_path / "j" / "sweep.json").write_text("{not json")
    for out, words in (
        (tmp_path / "f", "is a file"),
        (tmp_path / "f" / "x", "is a file"),
        (tmp_path / "d", "is a folder"),
        (tmp_path / "j", "unreadable"),
    ):
        with pytest.raises(ConfigError, match=words):
            run_sweep(sweep_from_dict(spec_dict()), out, workers=1)


# -- no orphan workers -------------------------------------------------------------------------

SLOW_SPEC = {
    "base": {
        **BASE,
        "sim": {"integrator": "sampled", "dt": 0.01, "t_final": 60.0, "backend": "numpy"},
    },  # fmt: skip
    "sweep": {"name": "slow", "seed": 3, "trials": 40, "chunk": 1, "grid": {"robots.n": [5]}},
}


def _children(pid: int) -> set[int]:
    found: set[int] = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.add(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")  # a zombie has stopped running


def _wait_for(condition, what: str, timeout: float = 300.0) -> None:
    """Poll ``condition`` (an event: a process or a file appearing); ``timeout`` is a hang
    guard for a loaded machine, not a speed requirement."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


@pytest.mark.parametrize(
    ("signum", "executor"),
    [(signal.SIGKILL, []), (signal.SIGTERM, []), (signal.SIGKILL, ["--dask", "local"])],
    ids=["pool-SIGKILL", "pool-SIGTERM", "dask-local-SIGKILL"],
)
def test_pool_workers_die_with_the_sweep(tmp_path, signum, executor):
    import tomli_w

    spec = tmp_path / "slow.toml"
    spec.write_text(tomli_w.dumps(SLOW_SPEC))
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "circform.cli.main", "sweep", str(spec), "--out", str(out),
         "--workers", "2", "--no-plots", "--quiet", *executor],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )  # fmt: skip
    workers: set[int] = set()
    try:
        # the event: both workers exist and the first chunk was written by one of them
        _wait_for(lambda: len(_children(proc.pid)) >= 2, "two pool workers")
        _wait_for(lambda: any((out / "parts").glob("part-*.parquet")), "a finished part")
        workers = _children(proc.pid)
        assert len(workers) >= 2
        os.kill(proc.pid, signum)
        proc.wait(timeout=300)  # a hang guard, as in _wait_for
        _wait_for(lambda: not any(_alive(w) for w in workers), "the workers to exit")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in workers:  # a failed test must not leave its orphans running either
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
    # SIGTERM unwinds like Ctrl-C (exit 128 + 15, workers stopped); SIGKILL cannot be handled
    assert proc.returncode == (-signum if signum == signal.SIGKILL else 128 + signum)
    done = len(list((out / "parts").glob("part-*.parquet")))
    assert 1 <= done < 40  # stopped mid-sweep; what was finished stays


def test_sweeps_too_large_and_too_many_workers_are_refused(tmp_path, capsys):
    from circform.cli.main import main
    from circform.sweep.executors import MAX_WORKERS_PER_CORE, default_workers, process_executor

    with pytest.raises(ConfigError, match=r"sweep.trials: .*2,000,000,000 trials"):
        sweep_from_dict(spec_dict(trials=10**9))  # 2 points: refused before any point is made
    grid = {"law.kappa": [0.1] * 10_000, "robots.n": [3] * 10_000}
    with pytest.raises(ConfigError, match="100,000,000 trials"):
        sweep_from_dict(spec_dict(trials=1, grid=grid))
    too_many = MAX_WORKERS_PER_CORE * default_workers() + 1
    with pytest.raises(ConfigError, match="--workers"):
        process_executor(too_many)
    assert main(["analyze", "roa", "--n", "3..5", "--trials", str(10**9)]) == 2
    assert "at most 10,000,000" in capsys.readouterr().err
    assert main(["analyze", "roa", "--n", "3", "--trials", "1", "--workers", str(too_many)]) == 2
    assert "--workers: got" in capsys.readouterr().err
