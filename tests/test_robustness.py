"""The robustness study: its criteria on hand-made formations, and `circform robustness`."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from circform.analysis.metrics import ConvergenceCriteria, convergence
from circform.cli.main import main
from circform.config import RunConfig
from circform.errors import ConfigError
from circform.studies.robustness import breaking_points, circular_convergence, robustness_study

from .conftest import PAPER

CRITERIA = ConvergenceCriteria(order_parameter_tol=0.05, center_spread_tol_m=0.1, dwell_s=5.0)


def circling(radius: float, n: int = 5, omega: float = 0.2, t_end: float = 20.0):
    """A balanced pentagon circling counter-clockwise on a circle of ``radius``."""
    t = np.arange(0.0, t_end + 1e-9, 0.5)
    phase = omega * t[:, None] + 2 * np.pi * np.arange(n) / n
    x = np.stack([radius * np.cos(phase), radius * np.sin(phase), phase + np.pi / 2], axis=-1)[None]
    return t, x


def test_a_larger_common_circle_is_circular_but_not_the_design_radius():
    t, x = circling(1.5)
    ok, radius = circular_convergence(t, x, CRITERIA)
    assert ok.tolist() == [True] and radius[0] == pytest.approx(1.5)
    assert not convergence(t, x, v=0.2, omega0=0.2, criteria=CRITERIA)["converged"][0]
    t, x = circling(1.0)
    assert convergence(t, x, v=0.2, omega0=0.2, criteria=CRITERIA)["converged"][0]
    assert circular_convergence(t, x, CRITERIA)[0][0]


def test_robots_on_separate_circles_are_not_circular():
    t, x = circling(1.0)
    x = x.copy()
    x[0, :, 0, :2] *= 1.3  # robot 0 on a wider circle about the same centre
    assert not circular_convergence(t, x, CRITERIA)[0][0]


def test_breaking_points_find_the_first_failing_value():
    rows = [
        {"scenario": "s", "axis": "a", "value": v, "balanced_rate": r}
        for v, r in [(0, 1.0), (1, 0.75), (2, 0.25), (3, 0.75)]
    ] + [{"scenario": "s", "axis": "b", "value": 0, "balanced_rate": 1.0}]
    assert breaking_points(rows) == {("s", "a"): 2, ("s", "b"): None}


def test_study_rejects_unknown_axes_and_bad_seeds():
    cfg = RunConfig.from_toml(PAPER / "fig8.toml")
    with pytest.raises(ConfigError, match="robustness.axis"):
        robustness_study(cfg, axes={"wind": (0.0,)})
    with pytest.raises(ConfigError, match="robustness.seeds"):
        robustness_study(cfg, seeds=0)


def test_cli_fig8_field_of_view(tmp_path, capsys):
    """Fig. 8 with a 180-degree view: balanced, but on a 1.5 m circle (the hidden robots behind
    no longer cancel the cosine terms); with 360 degrees on the 1 m design circle."""
    out = tmp_path / "rob"
    code = main(
        [
            "robustness",
            str(PAPER / "fig8.toml"),
            "--seeds", "3",
            "--axes", "fov_deg",
            "--values", "fov_deg=360,180",
            "--out", str(out),
        ]
    )  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "fov_deg" in printed and "balanced" in printed
    with open(out / "robustness.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["value"]) for r in rows] == [360.0, 180.0]
    full, half = rows
    assert float(full["balanced_rate"]) == 1.0 and float(full["visible"]) == 4.0
    assert abs(float(full["radius_m"]) - 1.0) < 0.02
    assert float(half["balanced_rate"]) == 0.0 and float(half["circular_rate"]) == 1.0
    assert 1.4 < float(half["radius_m"]) < 1.6 and float(half["visible"]) == 2.0
    payload = json.loads((out / "robustness.json").read_text())
    assert payload["schema"] == "circform.robustness/1" and len(payload["rows"]) == 2
    assert payload["rows"][1]["median_time_s"] is None  # NaN -> null in JSON
    assert math.isfinite(payload["rows"][0]["median_time_s"])
    assert (out / "robustness_fig8.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--axes", "wind"], "--axes"),
        (["--values", "noise_deg=a,b"], "--values"),
        (["--seeds", "0"], "--seeds"),
    ],
)
def test_cli_user_errors_exit_2(tmp_path, capsys, args, message):
    code = main(["robustness", str(PAPER / "fig8.toml"), "--out", str(tmp_path), *args])
    assert code == 2
    assert message in capsys.readouterr().err


@pytest.mark.benchmark
def test_default_study_reproduces_the_documented_findings():
    """docs/ROBOTS.md: noise to 10 deg and delay to 0.5 s leave Figs. 8 and 9 balanced; a
    180-degree view loses the design circle in both; the ring holds down to 240 degrees."""
    axes = {"noise_deg": (0.0, 10.0), "delay_s": (0.5,), "fov_deg": (240.0, 180.0)}
    rows = {}
    for name in ("fig8", "fig9"):
        cfg = RunConfig.from_toml(PAPER / f"{name}.toml")
        for r in robustness_study(cfg, axes=axes, seeds=16):
            rows[(name, r["axis"], r["value"])] = r
    for name in ("fig8", "fig9"):
        assert rows[(name, "noise_deg", 10.0)]["balanced_rate"] == 1.0
        assert rows[(name, "delay_s", 0.5)]["balanced_rate"] == 1.0
        assert rows[(name, "fov_deg", 180.0)]["balanced_rate"] == 0.0
    assert rows[("fig9", "fov_deg", 240.0)]["balanced_rate"] == 1.0
    assert rows[("fig8", "fov_deg", 180.0)]["circular_rate"] == 1.0
    assert 1.4 < rows[("fig8", "fov_deg", 180.0)]["radius_m"] < 1.6
