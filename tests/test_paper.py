"""The paper's experiments: configs load, converge, and avoidance does what Section IV says."""

import numpy as np
import pytest

from circform import viz
from circform.analysis.energy import energy_rise
from circform.analysis.metrics import min_pairwise_distance
from circform.analysis.summary import SUMMARY_KEYS
from circform.config import RunConfig, run_config
from circform.sim import random_initial_states, simulate

from .conftest import PAPER


@pytest.fixture(scope="module")
def runs():
    return {
        name: run_config(RunConfig.from_toml(PAPER / f"{name}.toml"))
        for name in ("fig6", "fig8", "fig9")
    }


def test_paper_runs_converge(runs):
    for name, traj in runs.items():
        s = traj.summary()
        assert tuple(s) == SUMMARY_KEYS
        assert s["converged"], name
    assert runs["fig9"].summary()["final_polygon_d"] in (2, 3)


def test_avoidance_on_the_same_poses(runs):
    """Fig. 7/8: from the same poses, law (21) keeps robots further apart than (17) and its
    energy peaks far lower; the summary's energy rise is the measured one of Fig. 7(b)'s curve."""
    plain, avoid = runs["fig6"], runs["fig8"]
    np.testing.assert_array_equal(plain.x[:, 0], avoid.x[:, 0])
    assert avoid.summary()["min_pairwise_distance_m"] > plain.summary()["min_pairwise_distance_m"]
    d0 = avoid.config["law"]["d0"]
    e_avoid = viz.energy_series(avoid, d0=d0)
    e_plain = viz.energy_series(plain, d0=d0)
    assert e_avoid.max() < e_plain.max()
    rise = energy_rise(e_avoid, avoid.t)
    assert avoid.summary()["potential_energy_rise"] == rise.as_dict()
    assert avoid.summary()["potential_energy_monotone"] is rise.monotone
    # the energy of (21) rises after its peak too, not only in the first seconds (see README)
    assert rise.after_peak_rise > 0 and rise.t_peak_s < rise.after_peak_t_from_s


def test_avoidance_keeps_distance_over_many_poses():
    cfg6 = RunConfig.from_toml(PAPER / "fig6.toml")
    cfg8 = RunConfig.from_toml(PAPER / "fig8.toml")
    x0 = random_initial_states(np.random.default_rng(77), 20, 5, arena=3.0, min_separation=0.4)
    kw6, kw8 = cfg6.simulate_kwargs(), cfg8.simulate_kwargs()
    kw6["record_every"] = kw8["record_every"] = 1
    plain = simulate(x0, **{**kw6, "t_final": 60.0})
    avoid = simulate(x0, **{**kw8, "t_final": 60.0})
    d_plain = min_pairwise_distance(plain.x).min(axis=1)
    d_avoid = min_pairwise_distance(avoid.x).min(axis=1)
    assert np.mean(d_avoid > d_plain) >= 0.8
    assert d_avoid.min() > 2 * d_plain.min()
    assert np.median(d_avoid) > 2 * np.median(d_plain)


def test_paper_figures_add_panels_at_convergence_and_closest_approach(runs):
    """The paper's figure times (25 / 36 / 80 s) come before circform's convergence: the paths
    figure adds a panel at the convergence time and one at the closest approach of two robots."""
    for name, paper_time in (("fig6", 25.0), ("fig8", 36.0), ("fig9", 80.0)):
        traj = runs[name]
        summary = traj.summary()
        shots = viz.default_snapshots(viz.view_of(traj))
        configured = traj.config["output"]["snapshots"]
        assert paper_time in configured and len(shots) == len(configured) + 2
        (conv,) = [s for s in shots if s.label == "converged"]
        assert conv.time == summary["convergence_time_s"] > paper_time
        (closest,) = [s for s in shots if s.label.startswith("closest approach")]
        assert f"{summary['min_pairwise_distance_m']:.3f} m" in closest.label
        k = int(np.searchsorted(traj.t, closest.time))
        assert min_pairwise_distance(traj.x[0, k]) == summary["min_pairwise_distance_m"]
        fig = traj.plot_paths()
        assert len([a for a in fig.axes if a.get_visible()]) == len(shots)
        import matplotlib.pyplot as plt

        plt.close(fig)
