"""How fast the centres come together near a marginal ring polygon ({4/1}, {6/2}, {8/3}, ...).

Linearised, the unicycle ring under law (17) at these polygons has one neutral pair more than
its symmetries (:func:`circform.analysis.ring_theory.ring_equilibrium`, verdict ``"marginal"``):
the linearisation decides nothing. Simulated, the headings stay locked at ``{N/d}`` while the
centre spread ``s(t)`` (:func:`circform.analysis.metrics.center_spread`) keeps shrinking, but
algebraically, not exponentially. :func:`marginal_decay` measures the rate law

    ds/dt = -c s^m,        so    s(t)^-(m-1) = s(t_1)^-(m-1) + (m - 1) c (t - t_1),

from seeded starts near the polygon (the balanced circle of :func:`balanced_circle_state` with
every position displaced by a seeded Gaussian of a per-trial amplitude, log-uniform over
:data:`AMPLITUDES_M`), on the compiled path, over a long horizon:

- ``m`` from all trials together: the least-squares slope of ``log(-ds/dt)`` against ``log s``
  over :data:`M_SUBWINDOWS` log-spaced pieces of the fit window (the last decade of the run,
  ``[t_final/10, t_final]``, fixed in advance) of each trial, ``-ds/dt`` the slope of a
  straight-line fit of ``s(t)`` on the piece and ``s`` its mean there;
- ``c`` per trial with ``m = 3`` (the value that gives ``s ~ t^(-1/2)``): the slope of
  ``s^-2`` against ``t`` over the window is ``2 c``; the straight line's relative rms residual
  says whether ``s^-2`` is linear in ``t`` there;
- the apparent power ``a`` of ``s ~ C t^-a`` over the window (log-log slope), which tends to
  ``1/(m-1)`` only once ``2 c t`` dominates ``s(t_1)^-2``;
- the time ``(tol^-2 - s(t_final)^-2) / (2 c) + t_final`` at which the law reaches a tolerance
  on the centre spread (the RoA study's 0.02 m by default).

Trials whose headings have left ``{N/d}`` by the end (they fell into another polygon) are counted
and left out of the fits.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from circform.analysis.metrics import center_spread, ring_polygon
from circform.analysis.ring_theory import balanced_circle_state, ring_equilibria
from circform.errors import ConfigError, require_positive
from circform.graphs import ring
from circform.laws import BearingOnlyLaw
from circform.sim import simulate

AMPLITUDES_M = (0.05, 0.5)
"""Range (m) of the per-trial standard deviation of the initial position displacement."""

FIT_WINDOW = 0.1
"""The fit window is ``[FIT_WINDOW * t_final, t_final]``: the last decade of the run."""

M_SUBWINDOWS = 5
"""Pieces of the fit window that each give one ``(s, -ds/dt)`` point of the exponent fit."""

POLYGON_TOL_RAD = 0.05
"""Headings within this (rad) of ``{N/d}``'s relative phase at the end: the trial stayed there."""

ROA_SPREAD_TOL_M = 0.02
"""The regions-of-attraction study's centre-spread tolerance (``ROA_BASE``), the default target."""


def marginal_polygons(n: int, *, kappa: float = 0.1, v: float = 0.2, omega0: float = 0.2):
    """The ``d <= n/2`` whose unicycle-loop linearisation under (17) is ``"marginal"``."""
    eqs = ring_equilibria(n, v=v, omega0=omega0, bearing_kappa=kappa)
    return [e.d for e in eqs if e.bearing_verdict == "marginal" and 2 * e.d <= n]


@dataclass(frozen=True)
class TrialDecay:
    """The centre spread of one trial over the fit window and the fits of it."""

    seed: int
    amplitude_m: float
    stayed: bool
    spread_start_m: float
    spread_end_m: float
    rate_m_per_s: float
    """``-ds/dt`` over the window (slope of a straight line through ``s(t)``)."""
    two_c: float
    """Slope of ``s^-2`` against ``t`` over the window (``m^-2 s^-1``): ``2 c`` of the law."""
    linear_residual: float
    """Relative rms residual of that straight line (small: ``s^-2`` is linear in ``t``)."""
    apparent_power: float
    """``a`` of ``s ~ C t^-a`` over the window (log-log slope)."""

    def time_to(self, tol_m: float, t_final: float) -> float:
        """When ``s^-2 = s_end^-2 + 2 c (t - t_final)`` reaches ``tol_m`` (s); 0 if it has."""
        if self.spread_end_m <= tol_m:
            return 0.0
        if self.two_c <= 0:
            return float("inf")
        return t_final + (tol_m**-2 - self.spread_end_m**-2) / self.two_c


@dataclass(frozen=True)
class MarginalDecay:
    """The decay of the centre spread near ``{n/d}``: per-trial fits and the pooled exponent."""

    n: int
    d: int
    kappa: float
    t_final: float
    fit_from_s: float
    trials: tuple[TrialDecay, ...]
    m: float
    """Exponent of ``ds/dt = -c s^m``, pooled over the trials that stayed (NaN if < 2)."""
    m_stderr: float
    t: np.ndarray = field(repr=False)
    spread: np.ndarray = field(repr=False)
    """``(B, T)`` centre spread (m) at the recorded times ``t``."""

    @property
    def kept(self) -> list[TrialDecay]:
        return [r for r in self.trials if r.stayed]

    def two_c(self) -> tuple[float, float, float]:
        """``2 c`` over the trials that stayed: ``(min, median, max)``."""
        values = [r.two_c for r in self.kept]
        if not values:
            return (float("nan"),) * 3
        return (min(values), float(np.median(values)), max(values))

    def time_to(self, tol_m: float = ROA_SPREAD_TOL_M) -> tuple[float, float, float]:
        """When the law reaches ``tol_m``, over the trials that stayed: ``(min, median, max)``."""
        values = [r.time_to(tol_m, self.t_final) for r in self.kept]
        if not values:
            return (float("nan"),) * 3
        return (min(values), float(np.median(values)), max(values))

    def as_dict(self) -> dict[str, Any]:
        lo, med, hi = self.two_c()
        return {
            "n": self.n,
            "polygon": f"{{{self.n}/{self.d}}}",
            "kappa": self.kappa,
            "t_final_s": self.t_final,
            "fit_window_s": [self.fit_from_s, self.t_final],
            "trials": len(self.trials),
            "stayed": len(self.kept),
            "m": self.m,
            "m_stderr": self.m_stderr,
            "two_c": {"min": lo, "median": med, "max": hi},
            "asymptote_K": None if not med > 0 else float(med**-0.5),
            "time_to_roa_tol_s": dict(zip(("min", "median", "max"), self.time_to(), strict=True)),
            "per_trial": [r.__dict__ for r in self.trials],
        }


def _line(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares ``y = a + b x``: ``(b, a, rms residual / rms(y))``."""
    b, a = np.polyfit(x, y, 1)
    resid = y - (a + b * x)
    return float(b), float(a), float(np.sqrt(np.mean(resid**2)) / np.sqrt(np.mean(y**2)))


def initial_near_polygon(
    n: int, d: int, seeds: Sequence[int], *, v: float, omega0: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(B, n, 3)`` starts near ``{n/d}`` and their amplitudes (see the module docstring)."""
    base = balanced_circle_state(n, d, v=v, omega0=omega0)
    lo, hi = AMPLITUDES_M
    x0, amps = [], []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        amp = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        x = base.copy()
        x[:, :2] += amp * rng.standard_normal((n, 2))
        x0.append(x)
        amps.append(amp)
    return np.stack(x0), np.array(amps)


def marginal_decay(
    n: int,
    d: int | None = None,
    *,
    seeds: Sequence[int],
    t_final: float = 1e5,
    dt: float = 0.1,
    record_dt: float = 10.0,
    v: float = 0.2,
    omega0: float = 0.2,
    kappa: float = 0.1,
    backend: str = "numba",
) -> MarginalDecay:
    """Measure the decay of the centre spread near the marginal polygon ``{n/d}``.

    Args:
        n: robots on the ring.
        d: the polygon (default: the first of :func:`marginal_polygons`).
        seeds: one per trial (the start's amplitude and displacement).
        t_final: horizon (s); the fits use its last decade.
        dt: sampled-data step (s), as the RoA study (10 Hz, zero-order hold, exact arcs).
        record_dt: spacing (s) of the recorded samples.
        v, omega0, kappa: speed, turn rate and gain of law (17) (the RoA study's by default).
        backend: ``"numba"`` (the compiled path; refuses what it cannot run) or ``"auto"``.
    """
    t_final = require_positive("t_final", t_final)
    if d is None:
        marginal = marginal_polygons(n, kappa=kappa, v=v, omega0=omega0)
        if not marginal:
            raise ConfigError("d", None, f"the ring of {n} has no marginal polygon under (17)")
        d = marginal[0]
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ConfigError("seeds", seeds, "expected at least one seed")
    x0, amps = initial_near_polygon(n, d, seeds, v=v, omega0=omega0)
    every = max(1, int(round(record_dt / dt)))
    traj = simulate(
        x0, graph=ring(n), law=BearingOnlyLaw(omega0, kappa), v=v, dt=dt, t_final=t_final,
        integrator="sampled", record_every=every, backend=backend,
    )  # fmt: skip
    if traj.status != "ok":
        raise RuntimeError(f"simulation {traj.status}")
    s = center_spread(traj.x, v, omega0)
    t = traj.t
    window = t >= FIT_WINDOW * t_final
    tw = t[window]
    trials = []
    for b, seed in enumerate(seeds):
        sw = s[b, window]
        stayed = ring_polygon(traj.x[b, -1, :, 2], tol=POLYGON_TOL_RAD)[0] == d
        slope, _, _ = _line(tw, sw)
        two_c, _, resid = _line(tw, sw**-2.0)
        power, _, _ = _line(np.log(tw), np.log(sw))
        trials.append(
            TrialDecay(
                seed=seed, amplitude_m=float(amps[b]), stayed=bool(stayed),
                spread_start_m=float(sw[0]), spread_end_m=float(sw[-1]),
                rate_m_per_s=-slope, two_c=two_c, linear_residual=resid,
                apparent_power=-power,
            )
        )  # fmt: skip
    level, rate = [], []
    edges = np.geomspace(tw[0], t_final, M_SUBWINDOWS + 1)
    for b, r in enumerate(trials):
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            sub = (t >= lo) & (t <= hi)
            slope, _, _ = _line(t[sub], s[b, sub])
            if r.stayed and slope < 0:
                level.append(np.log(np.mean(s[b, sub])))
                rate.append(np.log(-slope))
    m, m_err = float("nan"), float("nan")
    if len(level) >= 2:
        if len(level) > 3:  # enough points for a standard error of the slope
            coef, cov = np.polyfit(level, rate, 1, cov=True)
            m_err = float(np.sqrt(cov[0, 0]))
        else:
            coef = np.polyfit(level, rate, 1)
        m = float(coef[0])
    return MarginalDecay(
        n=n, d=d, kappa=kappa, t_final=t_final, fit_from_s=float(tw[0]), trials=tuple(trials),
        m=float(m), m_stderr=m_err, t=t, spread=s,
    )  # fmt: skip
