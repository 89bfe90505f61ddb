"""Hostile sweep specs and sweep folders, and figures written atomically."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest

from circform.errors import ConfigError
from circform.sweep.spec import sweep_from_dict

BASE = {
    "robots": {"n": 3, "v": 0.2},
    "graph": {"kind": "ring"},
    "law": {"kind": "bearing_only", "omega0": 0.2, "kappa": 0.1},
    "sim": {"integrator": "sampled", "dt": 0.2, "t_final": 2.0, "backend": "numpy"},
    "init": {"arena": 3.0, "min_separation": 0.4},
}


@pytest.mark.parametrize(
    ("sweep", "field", "shown"),
    [
        ({"name": "../x"}, "sweep.name", "'../x'"),
        ({"name": 3}, "sweep.name", "3"),
        ({"collision_distance_m": math.nan}, "sweep.collision_distance_m", "nan"),
        ({"collision_distance_m": -1.0}, "sweep.collision_distance_m", "-1.0"),
        ({"grid": 3}, "sweep.grid", "3"),
        ({"random": [1]}, "sweep.random", "[1]"),
        ({"grid": {"law.kappa": [0.1, 0.1]}}, "sweep.grid.law.kappa", "0.1"),
        (
            {"random": {"samples": 2, "law.kappa": {"uniform": [0.2, 0.1]}}},
            "sweep.random.law.kappa",
            "[0.2, 0.1]",
        ),
        (
            {"random": {"samples": 2, "law.kappa": {"uniform": [math.nan, 0.1]}}},
            "sweep.random.law.kappa",
            "nan",
        ),
        (
            {"random": {"samples": 2, "law.kappa": {"uniform": [0.1, math.inf]}}},
            "sweep.random.law.kappa",
            "inf",
        ),
        (
            {"random": {"samples": 2, "robots.n": {"integers": [3, 4.5]}}},
            "sweep.random.robots.n",
            "4.5",
        ),
        (
            {
                "grid": {"law.kappa": [0.1]},
                "random": {"samples": 1, "law.kappa": {"uniform": [0.1, 0.2]}},
            },
            "sweep.random.law.kappa",
            "uniform",
        ),
    ],
)
def test_a_bad_sweep_spec_is_refused_by_field(sweep, field, shown):
    with pytest.raises(ConfigError) as info:
        sweep_from_dict({"base": copy.deepcopy(BASE), "sweep": {"trials": 2, **sweep}})
    assert info.value.field == field and shown in str(info.value), str(info.value)


def test_a_good_spec_with_both_axes_still_loads():
    spec = sweep_from_dict(
        {
            "base": copy.deepcopy(BASE),
            "sweep": {
                "name": "ok-1.b",
                "trials": 2,
                "grid": {"robots.n": [3, 4]},
                "random": {"samples": 2, "law.kappa": {"uniform": [0.1, 0.1]}},
            },
        }
    )
    assert len(spec.points()) == 4


SPEC = """
[base]
robots = { n = 3, v = 0.2 }
graph = { kind = "ring" }
law = { kind = "bearing_only", omega0 = 0.2, kappa = 0.1 }
sim = { integrator = "sampled", dt = 0.2, t_final = 2.0, backend = "numpy" }
init = { arena = 3.0, min_separation = 0.4 }
[sweep]
name = "s"
seed = 1
trials = 2
chunk = 1
[sweep.grid]
"robots.n" = [3, 4]
"""


def _sweep(spec: Path, out: Path, capsys, *extra: str) -> tuple[int, str]:
    from circform.cli.main import main

    rc = main(["sweep", str(spec), "--out", str(out), "--quiet", "--workers", "1", *extra])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err


def test_a_folder_where_a_part_goes_is_quarantined_and_rerun(tmp_path, capsys):
    import pandas as pd

    spec = tmp_path / "s.toml"
    spec.write_text(SPEC)
    out = tmp_path / "out"
    assert _sweep(spec, out, capsys, "--no-plots")[0] == 0
    reference = pd.read_parquet(out / "trials.parquet").sort_values(["point", "trial"])
    part = sorted((out / "parts").glob("part-*.parquet"))[0]
    part.unlink()
    part.mkdir()
    (part / "inside").write_text("x")
    rc, err = _sweep(spec, out, capsys, "--no-plots")
    assert rc == 0 and f"part {part.name} is not a file: moved to" in err
    assert part.is_file() and (out / "quarantine" / part.name / "inside").is_file()
    again = pd.read_parquet(out / "trials.parquet").sort_values(["point", "trial"])
    assert len(again) == len(reference) == 4
    assert (
        again[["point", "trial"]].values.tolist() == reference[["point", "trial"]].values.tolist()
    )


def test_a_failing_figure_write_leaves_the_previous_figure(tmp_path, capsys, monkeypatch):
    """Sweep figures go through the atomic save: a full disk mid-write keeps the old PNG."""
    import matplotlib.figure

    spec = tmp_path / "s.toml"
    spec.write_text(SPEC)
    out = tmp_path / "out"
    assert _sweep(spec, out, capsys)[0] == 0
    pngs = sorted(out.rglob("*.png"))
    assert pngs
    before = {p: p.read_bytes() for p in pngs}

    def full_disk(self, fname, *args, **kwargs):
        Path(fname).write_bytes(b"\x89PNG half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", full_disk)
    rc, err = _sweep(spec, out, capsys)
    assert rc == 2 and "No space left on device" in err
    assert {p: p.read_bytes() for p in out.rglob("*.png")} == before
    assert not [p for p in out.rglob("*.tmp")]
