"""Figures: panels at the convergence time and closest approach, plot_paths(ax=...), the design
circle, the RoA/sweep intervals, Fig. 7 in two panels, no forced backend."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("matplotlib")
import matplotlib  # noqa: E402

matplotlib.use("Agg")  # the tests' own choice; the library never chooses
import matplotlib.pyplot as plt  # noqa: E402

from circform import viz  # noqa: E402
from circform.errors import ConfigError  # noqa: E402
from circform.studies.roa import wilson_interval  # noqa: E402
from circform.viz.outcomes import outcome_axes, shares_with_intervals  # noqa: E402
from circform.viz.run_view import view_of  # noqa: E402
from tests.viz_support import balanced_circle, parked  # noqa: E402


def _titles(fig) -> list[str]:
    return [a.get_title() for a in fig.axes if a.get_visible()]


def test_default_panels_add_convergence_and_closest_approach():
    traj = balanced_circle(4, t_final=40.0)
    traj.config["output"] = {"snapshots": [0.0, 10.0, 25.0]}
    fig = traj.plot_paths()
    titles = _titles(fig)
    assert len(titles) == 5  # 3 from the config + converged + closest approach
    assert sum("converged" in s for s in titles) == 1
    closest = [s for s in titles if "closest approach" in s]
    assert len(closest) == 1
    # balanced square: every neighbour pair 2 sin(pi/4) = 1.414 m apart, the whole time
    assert f"{2 * np.sin(np.pi / 4):.3f} m" in closest[0]
    # converged from the start: the convergence panel is at t = 0
    assert any(s.startswith("t = 0.0 s\nconverged") for s in titles)
    suptitle = fig._suptitle.get_text()
    assert "synthetic" in suptitle and "complete graph" in suptitle and "bearing_only" in suptitle
    legend_texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert [f"robot {i}" for i in range(4)] == legend_texts[:4]
    assert "design circle r = 1 m" in legend_texts and "closest pair" in legend_texts
    plt.close(fig)
    fig = traj.plot_paths(snapshots=[1.0, 2.0])  # no closest-approach panel, no legend entry
    assert "closest pair" not in [t.get_text() for t in fig.legends[0].get_texts()]
    plt.close(fig)


def test_not_converged_run_gets_an_end_panel_and_closest_pair_time():
    pos = np.array([[0.0, 0.0], [0.3, 0.0], [2.0, 1.0]])
    traj = parked(pos, np.zeros(3))
    # move robot 2 towards robot 0 at t = 4 s only: the closest approach is then
    traj.x[0, 4, 2, :2] = [0.0, 0.1]
    view = view_of(traj)
    k, dist, i, j = view.closest_approach()
    assert (k, i, j) == (4, 0, 2) and dist == pytest.approx(0.1)
    assert view.convergence_time_s is None  # all headings equal: |p| = 1
    titles = [s.label for s in viz.default_snapshots(view)]
    assert "end, not converged" in titles
    assert "closest approach 0.100 m (0-2)" in titles


def test_plot_paths_into_given_axes_returns_them():
    traj = balanced_circle(5, t_final=20.0)
    fig, ax = plt.subplots()
    out = traj.plot_paths(ax=ax)
    assert out is ax
    assert len(fig.axes) == 1  # nothing else created
    assert ax.get_title() == "t = 20.0 s"  # one panel, at the end
    fig2, axes = plt.subplots(1, 2)
    assert traj.plot_paths(ax=axes, snapshots=[2.0, 7.5]) is axes
    assert [a.get_title() for a in axes] == ["t = 2.0 s", "t = 7.5 s"]
    with pytest.raises(ConfigError, match="2 snapshot"):
        traj.plot_paths(ax=ax, snapshots=[1.0, 2.0])
    plt.close("all")


def _pixel(fig, ax, xy):
    fig.canvas.draw()
    buf = np.asarray(fig.canvas.buffer_rgba())
    px, py = ax.transData.transform(xy)
    return buf[int(round(fig.bbox.height - py)), int(round(px)), :3].astype(float) / 255


def test_robots_are_drawn_where_they_are_in_their_colours():
    pos = np.array([[-1.0, -0.5], [0.8, 0.6], [0.2, -0.9]])
    traj = parked(pos, np.array([0.0, np.pi / 2, -np.pi]))
    fig, ax = plt.subplots(figsize=(6, 6), dpi=100)
    traj.plot_paths(ax=ax)
    colors = viz.run_view.robot_colors(3)
    for i, (px, py) in enumerate(pos):
        # a point inside the triangle, just behind the robot's position along its heading
        th = traj.x[0, 0, i, 2]
        inside = (px - 0.02 * np.cos(th), py - 0.02 * np.sin(th))
        assert np.allclose(_pixel(fig, ax, inside), colors[i][:3], atol=0.02)
    # the design circle (radius 1 about the mean centre) passes through a drawn pixel
    centers = view_of(traj).centers()[0]
    mean = centers.mean(axis=0)
    on_circle = [
        _pixel(fig, ax, mean + np.array([np.cos(a), np.sin(a)])) for a in np.linspace(0, 6, 40)
    ]
    assert min(float(p.sum()) for p in on_circle) < 2.5  # some dark dots of the dotted circle
    plt.close(fig)


def test_wilson_interval_closed_form_and_bars_at_their_own_heights():
    lo, hi = wilson_interval(45, 100)
    # p = 0.45, n = 100, z = 1.96: centre (p + z^2/2n)/(1 + z^2/n), half z sqrt(...)/(1 + z^2/n)
    assert (lo, hi) == pytest.approx((0.3561, 0.5476), abs=1e-4)
    assert wilson_interval(0, 20) == pytest.approx((0.0, 0.1611), abs=1e-4)
    by_n = {5: ["{5/2}"] * 50 + ["{5/3}"] * 45 + ["collision"] * 5, 4: ["{4/2}"] * 10}
    shares, errors = shares_with_intervals(by_n)
    assert shares[5] == {"collision": 0.05, "{5/2}": 0.5, "{5/3}": 0.45}
    assert errors[5]["{5/3}"] == pytest.approx((lo, hi))
    assert errors[4]["{4/2}"] == pytest.approx(wilson_interval(10, 10))
    fig, ax = plt.subplots()
    bars = outcome_axes(ax, shares, errors=errors, xlabel="N")
    assert [r.get_height() for r in bars["{5/3}"]] == [0.45]
    # each whisker spans exactly the Wilson interval of its own bar (not a stacked top)
    spans = sorted(
        (round(float(seg[:, 1].min()), 6), round(float(seg[:, 1].max()), 6))
        for coll in ax.collections
        for seg in coll.get_segments()
    )
    expected = sorted(
        (round(e[0], 6), round(e[1], 6)) for row in errors.values() for e in row.values()
    )
    assert spans == expected
    assert ax.get_ylim() == (0.0, 1.0)
    plt.close(fig)


def test_fig7_panels_have_their_own_energy_axes():
    low = balanced_circle(5, t_final=10.0)
    high = balanced_circle(5, t_final=10.0)
    high.x[0, 30, 1, :2] = high.x[0, 30, 0, :2] + [0.01, 0.0]  # a near-collision: a big peak
    fig = viz.plot_energy_panels({"a": low, "b": high}, d0=1.2)
    assert len(fig.axes) == 2
    peak_a = viz.energy_series(low, d0=1.2).max()
    peak_b = viz.energy_series(high, d0=1.2).max()
    assert peak_b > 10 * (peak_a - viz.energy_series(low, d0=1.2).min())
    lo_a, hi_a = fig.axes[0].get_ylim()
    assert hi_a < peak_b  # law (21)'s panel is not flattened by the other's peak
    assert lo_a <= viz.energy_series(low, d0=1.2).min() and hi_a >= peak_a
    assert fig.axes[1].get_ylim()[1] >= peak_b
    plt.close(fig)


def test_library_leaves_the_backend_alone():
    code = (
        "import matplotlib; from tests.viz_support import balanced_circle; "
        "import circform.viz; f = balanced_circle(3, t_final=2.0).plot_paths(); "
        "print(matplotlib.get_backend())"
    )
    env = dict(os.environ, MPLBACKEND="pdf")
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
        cwd=os.path.dirname(os.path.dirname(__file__)),
    )  # fmt: skip
    assert out.stdout.strip() == "pdf"


def test_cli_picks_agg_only_without_display(monkeypatch):
    from circform.viz.backend import headless_backend

    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.delenv("MPLBACKEND", raising=False)
    assert headless_backend() is None
    monkeypatch.delenv("DISPLAY")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("MPLBACKEND", "pdf")
    assert headless_backend() is None  # the user's choice stands
    monkeypatch.delenv("MPLBACKEND")
    assert headless_backend() == "Agg"
    assert matplotlib.get_backend().lower() == "agg"


def test_robustness_rates_carry_their_wilson_intervals():
    from circform.cli.robustness import plot_rows, rate_intervals

    lo, hi = rate_intervals([0.5, 1.0, 0.0], [16, 16, 16])
    assert (lo[0], hi[0]) == pytest.approx(wilson_interval(8, 16))
    assert hi[1] == 1.0 and lo[1] == pytest.approx(wilson_interval(16, 16)[0])
    assert lo[2] == 0.0 and hi[2] == pytest.approx(wilson_interval(0, 16)[1])
    rows = [
        {"axis": "noise_deg", "value": v, "seeds": 16, "balanced_rate": b, "circular_rate": c,
         "median_time_s": 60.0}
        for v, b, c in ((0.0, 1.0, 1.0), (5.0, 0.5, 0.75))
    ]  # fmt: skip
    fig = plot_rows(rows, title="t")
    spans = sorted(
        (round(float(seg[:, 1].min()), 6), round(float(seg[:, 1].max()), 6))
        for coll in fig.axes[0].collections
        for seg in coll.get_segments()
    )
    expected = sorted(
        (round(a, 6), round(b, 6))
        for a, b in (wilson_interval(16, 16), wilson_interval(16, 16), wilson_interval(8, 16),
                     wilson_interval(12, 16))
    )  # fmt: skip
    assert np.allclose(spans, expected, atol=1e-6)
    plt.close(fig)


def test_closest_approach_of_a_large_swarm_equals_brute_force():
    from circform.analysis.metrics import min_pairwise_distance
    from circform.viz.run_view import RunView

    rng = np.random.default_rng(1)
    for n in (12, 400):  # all pairs at once / the k-d tree path (79 800 pairs)
        x = rng.uniform(-10, 10, (30, n, 3))
        view = RunView(
            t=np.arange(30.0), x=x, v=0.2, omega0=0.2, edges=np.zeros((0, 2), dtype=int),
            title="", convergence_time_s=None, config={},
        )  # fmt: skip
        k, dist, i, j = view.closest_approach()
        brute = min_pairwise_distance(x)
        assert k == int(np.argmin(brute)) and dist == pytest.approx(brute.min(), rel=1e-12)
        assert i < j and np.linalg.norm(x[k, i, :2] - x[k, j, :2]) == pytest.approx(dist)
