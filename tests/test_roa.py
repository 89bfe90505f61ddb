"""Regions of attraction by Monte Carlo: classification, Wilson intervals, seeds, N = 5."""

import math

import numpy as np
import pytest

from circform.analysis.ring_theory import balanced_circle_state
from circform.errors import ConfigError
from circform.sim import simulate
from circform.studies.roa import (
    classify_trajectory,
    initial_states_for_seeds,
    roa_config,
    roa_study,
    run_trials,
    tally,
    trial_seed,
    wilson_interval,
)


@pytest.fixture(scope="module")
def n5_rows():
    return roa_study([5], 120, seed=3, t_final=450.0, batch_size=60)


def test_frequencies_sum_to_one(n5_rows):
    (row,) = n5_rows
    assert row.trials == 120
    assert sum(row.counts.values()) == 120
    assert math.fsum(row.frequencies.values()) == pytest.approx(1.0, abs=1e-12)
    for k, (lo, hi) in row.intervals.items():
        assert lo <= row.frequencies[k] <= hi


def test_n5_converged_rings_are_5_2_or_5_3(n5_rows):
    (row,) = n5_rows
    polygons = {k for k in row.counts if k.startswith("{")}
    assert polygons <= {"{5/2}", "{5/3}"}
    assert row.counts.get("{5/2}", 0) + row.counts.get("{5/3}", 0) >= 100  # most converge
    assert row.counts.get("{5/2}", 0) > 20 and row.counts.get("{5/3}", 0) > 20  # mirror images
    assert row.confirms_paper()


def test_batch_size_does_not_change_results():
    a = roa_study([4], 12, seed=9, t_final=60.0, batch_size=12)
    b = roa_study([4], 12, seed=9, t_final=60.0, batch_size=5)
    assert a[0].counts == b[0].counts


def test_batched_equals_looped():
    cfg = roa_config(5, t_final=80.0)
    seeds = [trial_seed(1, (5, k)) for k in range(4)]
    batched = run_trials(cfg, seeds)
    looped = [run_trials(cfg, [s])[0] for s in seeds]
    assert batched == looped


def test_trial_seed_depends_on_coordinates_only():
    assert trial_seed(7, (5, 3)) == trial_seed(7, (5, 3))
    assert trial_seed(7, (5, 3)) != trial_seed(7, (3, 5))
    assert trial_seed(7, (5, 3)) != trial_seed(8, (5, 3))
    assert 0 <= trial_seed(7, (5, 3)) < 2**63
    cfg = roa_config(5).with_overrides({"init.seed": trial_seed(7, (5, 3)), "init.batch": 1})
    np.testing.assert_array_equal(
        cfg.initial_states(), initial_states_for_seeds(cfg, [trial_seed(7, (5, 3))])
    )


def test_classification_of_known_states():
    # start exactly on {6/3} (robots 0, 2, 4 at one point, 1, 3, 5 at the other): a polygon,
    # not a collision (co-located robots do not see each other)
    cfg = roa_config(6, t_final=30.0).with_overrides({"convergence.dwell_s": 5.0})
    x0 = balanced_circle_state(6, 3, v=0.2, omega0=0.2)
    x0[2:, 0] += 1e-6 * np.arange(1, 5)  # simulate refuses coincident robots
    kwargs = cfg.simulate_kwargs() | {"config": None}
    rec = classify_trajectory(simulate(x0, **kwargs), cfg)[0]
    assert rec["outcome"] == "polygon" and rec["polygon_d"] == 3
    assert rec["min_distance_m"] < 1e-5 and rec["min_neighbor_distance_m"] > 1.9
    # two neighbours 0.5 mm apart: a collision under the 1 mm threshold
    x1 = balanced_circle_state(5, 2, v=0.2, omega0=0.2)
    x1[1, :2] = x1[0, :2] + [5e-4, 0.0]
    rec = classify_trajectory(
        simulate(x1, **(roa_config(5, t_final=5.0).simulate_kwargs() | {"config": None})),
        roa_config(5),
    )[0]
    assert rec["outcome"] == "collision"


def test_wilson_interval():
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-4) and hi == pytest.approx(0.5962, abs=1e-4)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)


def test_tally_labels():
    row = tally(
        6,
        [
            {"outcome": "polygon", "polygon_d": 3},
            {"outcome": "not_converged", "polygon_d": 2},
            {"outcome": "collision", "polygon_d": None},
            {"outcome": "polygon", "polygon_d": 3.0},  # as a pandas row holds it
            {"outcome": "not_converged", "polygon_d": float("nan")},
        ],
    )
    assert row.counts == {"{6/3}": 2, "not_converged": 2, "collision": 1}
    assert row.phase_only == {"{6/2}": 1}
    assert row.largest == "{6/3}"


def test_bad_input():
    with pytest.raises(ConfigError, match="trials"):
        roa_study([5], 0)
    with pytest.raises(ConfigError, match="robots.n|graph.n"):
        roa_study([2], 3)


def test_cli_roa_json(capsys, tmp_path):
    import json

    from circform.cli.main import main

    argv = ["analyze", "roa", "--n", "4..5", "--trials", "6", "--t-final", "60", "--workers", "1"]
    assert main([*argv, "--json", "--quiet", "--out", str(tmp_path)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [row["n"] for row in data["per_n"]] == [4, 5]
    for row in data["per_n"]:
        assert sum(row["counts"].values()) == 6
        assert math.fsum(row["frequencies"].values()) == pytest.approx(1.0)
    assert (tmp_path / "roa.png").stat().st_size > 1000
    assert json.loads((tmp_path / "roa.json").read_text()) == data
    assert main(["analyze", "roa", "--n", "5", "--trials", "0"]) == 2
