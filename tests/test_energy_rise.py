"""The largest rise of the potential energy over any interval (the Fig. 7(b) verdict)."""

import numpy as np
import pytest

from circform.analysis.energy import ROUNDOFF_REL, energy_rise, largest_rise
from circform.config import RunConfig
from circform.studies.energy_rise import energy_rise_study, study_d0
from circform.studies.roa import trial_seed

from .conftest import PAPER


def brute_force_rise(e: np.ndarray) -> float:
    return max(e[j] - e[i] for j in range(len(e)) for i in range(j + 1))


def test_closed_form_series():
    t = np.arange(5.0)
    r = energy_rise(np.array([1.0, 3.0, 2.0, 2.5, 0.0]), t)
    assert (r.rise, r.t_from_s, r.t_to_s) == (2.0, 0.0, 1.0)
    assert r.energy_range == 3.0 and r.rise_fraction == pytest.approx(2 / 3)
    assert r.t_peak_s == 1.0
    assert (r.after_peak_rise, r.after_peak_t_from_s, r.after_peak_t_to_s) == (0.5, 2.0, 3.0)
    assert r.after_peak_rise_fraction == pytest.approx(0.5 / 3)
    assert r.rising_fraction == 0.5 and not r.monotone
    falling = energy_rise(np.array([4.0, 3.0, 3.0, 1.0, 0.5]), t)
    assert falling.monotone and falling.rise == 0.0 and falling.rising_fraction == 0.0
    assert falling.describe().startswith("non-increasing")


def test_largest_rise_equals_brute_force_over_random_series():
    rng = np.random.default_rng(3)
    for _ in range(50):
        e = np.cumsum(rng.standard_normal(int(rng.integers(1, 40))))
        rise, i, j = largest_rise(e)
        assert rise == pytest.approx(brute_force_rise(e), abs=1e-12)
        assert i <= j and e[j] - e[i] == pytest.approx(rise, abs=1e-12)


def test_roundoff_is_the_only_allowance():
    t = np.linspace(0.0, 10.0, 101)
    e = 30.0 - np.minimum(t, 5.0)  # falls, then flat (a balanced formation)
    noisy = e + ROUNDOFF_REL * 25.0 * 0.4 * np.sin(37 * t)  # below round-off: still monotone
    assert energy_rise(noisy, t).monotone
    bumped = e.copy()
    bumped[60] += 1e-6 * 30.0  # on the flat part, a rise of 1e-6 of the energy's size counts
    r = energy_rise(bumped, t)
    assert not r.monotone and r.t_to_s == pytest.approx(6.0)


def test_bad_series_are_refused():
    with pytest.raises(ValueError, match="NaN"):
        energy_rise(np.array([1.0, np.nan]), np.arange(2.0))
    with pytest.raises(ValueError, match="shape"):
        energy_rise(np.ones(3), np.arange(2.0))
    with pytest.raises(ValueError, match="non-empty"):
        largest_rise(np.array([]))


def test_study_batched_equals_one_start_at_a_time():
    cfg = RunConfig.from_toml(PAPER / "fig8.toml").with_overrides({"sim.t_final": 30.0})
    seeds = [trial_seed(7, (k,)) for k in range(4)]
    batch = energy_rise_study(cfg, seeds)
    assert batch.d0 == pytest.approx(1.453, abs=1e-3)  # law (21)'s balanced d0
    for seed, rise in zip(seeds, batch.rises, strict=True):
        assert energy_rise_study(cfg, [seed]).rises[0] == rise
    row = batch.as_dict()
    assert row["trials"] == 4 and 0.0 <= row["monotone_fraction"] <= 1.0
    q = row["rise_fraction"]
    assert q["q0"] <= q["q50"] <= q["q100"] <= 1.0
    assert [d["seed"] for d in row["trials_detail"]] == seeds


def test_study_d0_of_law17_is_the_balanced_one():
    cfg6 = RunConfig.from_toml(PAPER / "fig6.toml")
    cfg8 = RunConfig.from_toml(PAPER / "fig8.toml")
    assert study_d0(cfg6) == pytest.approx(study_d0(cfg8))
    with pytest.raises(ValueError, match="seeds"):
        energy_rise_study(cfg6, [])
