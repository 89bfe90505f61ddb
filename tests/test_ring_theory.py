"""Ring equilibria {N/d}: Jacobians two ways, Theorem 3.5's stable set, law (3), law (17)."""

import numpy as np
import pytest

from circform.analysis.ring_theory import (
    balanced_circle_state,
    bearing_loop_rhs,
    phase_model_rhs,
    ring_equilibria,
    ring_equilibrium,
    splay_phases,
    stability_verdict,
    theorem_stable_set,
)
from circform.errors import ConfigError
from circform.graphs import ring
from circform.laws import BearingOnlyLaw
from circform.rotating import rotating_frame_rhs

N_RANGE = range(3, 13)


@pytest.fixture(scope="module")
def tables():
    return {n: ring_equilibria(n, bearing_loop=False, kappa=0.7) for n in N_RANGE}


@pytest.mark.parametrize("n", N_RANGE)
def test_analytic_and_numeric_jacobians_agree(tables, n):
    for eq in tables[n]:
        scale = np.abs(eq.jacobian_analytic).max() + 0.7 * 1e-3
        assert eq.max_abs_error <= 1e-7 * scale, (n, eq.d)
        err = np.abs(eq.eigenvalues_analytic - eq.eigenvalues_numeric).max()
        assert err <= 1e-7 * max(np.abs(eq.eigenvalues_analytic).max(), 1.0), (n, eq.d)


@pytest.mark.parametrize("n", N_RANGE)
def test_analytic_eigenvalues_closed_form(tables, n):
    # eig(B B^T) of the ring: 4 sin^2(pi k / n), k = 0..n-1
    lap = np.sort(4 * np.sin(np.pi * np.arange(n) / n) ** 2)
    for eq in tables[n]:
        expected = np.sort(0.7 * np.cos(eq.phi0) * lap)
        np.testing.assert_allclose(eq.eigenvalues_analytic, expected, atol=1e-12)


@pytest.mark.parametrize("n", N_RANGE)
def test_stable_set_is_theorem_3_5(tables, n):
    stable = [eq.d for eq in tables[n] if eq.stable]
    expected = [d for d in range(1, n) if np.pi / 2 < 2 * np.pi * d / n < 3 * np.pi / 2]
    assert stable == expected == theorem_stable_set(n)
    for eq in tables[n]:
        if 4 * eq.d == n or 4 * eq.d == 3 * n:  # cos(phi0) = 0: J = 0, no verdict
            assert eq.verdict == "marginal"


def test_equilibria_are_fixed_points():
    for n in (5, 8):
        g = ring(n)
        law = BearingOnlyLaw(omega0=0.2, kappa=0.1)
        for d in range(1, n):
            th = splay_phases(n, d)
            assert np.abs(phase_model_rhs(th, 1.0, g)).max() < 1e-12
            assert np.abs(rotating_frame_rhs(th, 1.0, g)).max() < 1e-12
            y = balanced_circle_state(n, d, v=0.2, omega0=0.2).ravel()
            assert np.abs(bearing_loop_rhs(y, law, g, 0.2)).max() < 1e-12


@pytest.mark.parametrize("n", [4, 5, 9])
def test_exact_law_jacobian_closed_form_and_all_splays_stable(tables, n):
    lap = ring(n).laplacian()
    for eq in tables[n]:
        expected = np.sort(np.linalg.eigvalsh(-0.35 * abs(np.sin(eq.phi0 / 2)) * lap))
        np.testing.assert_allclose(eq.exact_eigenvalues, expected, atol=1e-7)
        assert eq.exact_verdict == "stable"


def test_bearing_loop_selects_the_middle_polygons():
    # the unicycle loop under (17): only d = n/2 (even n) or (n +- 1)/2 (odd n) are
    # exponentially stable; every other d of Theorem 3.5's set is unstable or marginal
    for n in range(3, 10):
        rows = ring_equilibria(n)
        stable = [eq.d for eq in rows if eq.bearing_verdict == "stable"]
        expected = [n // 2] if n % 2 == 0 else [(n - 1) // 2, (n + 1) // 2]
        assert stable == expected, n
        assert set(stable) <= set(theorem_stable_set(n))
    eq = ring_equilibrium(7, 1)
    assert eq.bearing_verdict == "unstable" and eq.bearing_top_real_part > 1e-3


def test_rows_have_required_keys_and_are_json():
    import json

    row = ring_equilibrium(6, 3).as_row()
    for key in ("n", "d", "phi0", "eigenvalues_analytic", "eigenvalues_numeric", "stable"):
        assert key in row
    assert json.loads(json.dumps(row))["d"] == 3
    assert row["phi0"] == pytest.approx(np.pi)


def test_verdicts():
    assert stability_verdict(np.array([0.0, -1.0]), 1, 1e-9) == "stable"
    assert stability_verdict(np.array([0.0, 1e-3]), 1, 1e-9) == "unstable"
    assert stability_verdict(np.array([0.0, 0.0, -1.0]), 1, 1e-9) == "marginal"


def test_bad_input():
    with pytest.raises(ConfigError, match="d"):
        splay_phases(5, 5)
    with pytest.raises(ConfigError, match="n"):
        ring_equilibria(2)
    with pytest.raises(ConfigError, match="kappa"):
        ring_equilibrium(5, 2, kappa=-1.0)


def test_cli_ring_json_and_table(capsys):
    import json

    from circform.cli.main import main

    assert main(["analyze", "ring", "--n", "3..5", "--json"]) == 0
    out = capsys.readouterr().out
    data = json.loads(out)  # exactly one JSON object
    assert [(r["n"], r["d"]) for r in data["rows"]] == [
        (n, d) for n in range(3, 6) for d in range(1, n)
    ]
    assert [r["d"] for r in data["rows"] if r["n"] == 5 and r["stable"]] == [2, 3]
    assert main(["analyze", "ring", "--n", "6"]) == 0
    text = capsys.readouterr().out
    assert "J = kappa cos(phi0) B B^T" in text and "law (3)" in text and "loop (17)" in text
    assert len([line for line in text.splitlines() if line.startswith("  6 ")]) == 5


@pytest.mark.parametrize("bad", ["2..5", "x", "5..3", "3..999"])
def test_cli_ring_bad_range(capsys, bad):
    from circform.cli.main import main

    assert main(["analyze", "ring", "--n", bad]) == 2
    err = capsys.readouterr().err
    assert err.startswith("circform: error: --n:") and "Traceback" not in err
