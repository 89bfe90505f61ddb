"""Is the potential energy monotone? The largest rise over any interval (Fig. 7(b)).

The paper says that under law (21) "the potential energy of the 5-agent system monotonically
decreases" (Section V, Fig. 7(b)). A function ``E(t)`` sampled at ``t_0 < ... < t_{T-1}`` is
non-increasing exactly when its largest rise over any interval,

    R = max_{s <= t} (E(t) - E(s)),

is zero. :func:`energy_rise` measures ``R`` (absolute, and as a fraction of the energy's range
``max E - min E``), when it happens (from ``t_from_s`` to ``t_to_s``), and the same after the
energy's peak (a descent that later climbs back). No part of the run is skipped and no rise is
forgiven: the only allowance is floating-point noise, :data:`ROUNDOFF_REL` of ``max |E|``, far
below any physical change.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

ROUNDOFF_REL = 1e-9
"""A rise of at most ``ROUNDOFF_REL * max|E|`` is round-off of the energy's evaluation (a sum of
``N (N - 1)`` terms of order one in float64 is exact to about 1e-14 of its size), not a rise."""


@dataclass(frozen=True)
class EnergyRise:
    """The largest rise of one energy series ``E(t)`` over any interval.

    ``rise`` is ``max_{s <= t} E(t) - E(s)`` (>= 0), ``rise_fraction`` that over ``max E - min E``
    (0 when the series is constant), between ``t_from_s`` and ``t_to_s``. ``after_peak_*`` is the
    same restricted to ``s >= t_peak_s``, the time of the energy's maximum: whether the energy,
    once falling from its peak, ever climbs back. ``monotone`` is ``rise <= ROUNDOFF_REL *
    max|E|`` (non-increasing up to round-off). ``rising_fraction`` is the fraction of sample
    steps over which ``E`` rose by more than round-off.
    """

    rise: float
    rise_fraction: float
    t_from_s: float
    t_to_s: float
    t_peak_s: float
    after_peak_rise: float
    after_peak_rise_fraction: float
    after_peak_t_from_s: float
    after_peak_t_to_s: float
    energy_range: float
    rising_fraction: float
    monotone: bool

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def describe(self) -> str:
        """One line: ``rises 45.0% of its range (+13.8, 0.0-3.1 s); after its peak 6.1% ...``."""
        if self.monotone:
            return "non-increasing (largest rise within round-off)"
        text = (
            f"rises {100 * self.rise_fraction:.1f}% of its range (+{self.rise:.3g}, "
            f"{self.t_from_s:.1f}-{self.t_to_s:.1f} s)"
        )
        if self.after_peak_rise > 0:
            text += (
                f"; after its peak at {self.t_peak_s:.1f} s, "
                f"{100 * self.after_peak_rise_fraction:.1f}% "
                f"({self.after_peak_t_from_s:.1f}-{self.after_peak_t_to_s:.1f} s)"
            )
        return text


def largest_rise(energy: np.ndarray) -> tuple[float, int, int]:
    """``(R, i, j)``: ``R = E[j] - E[i] = max_{i <= j} E[j] - E[i]`` of a series ``(T,)``."""
    e = np.asarray(energy, dtype=float)
    if e.ndim != 1 or e.size == 0:
        raise ValueError(f"energy: expected a non-empty 1-D series, got shape {e.shape}")
    if not np.all(np.isfinite(e)):
        raise ValueError("energy: the series holds NaN or infinite values")
    running_min = np.minimum.accumulate(e)
    up = e - running_min
    j = int(np.argmax(up))
    i = int(np.argmin(e[: j + 1]))
    return float(up[j]), i, j


def energy_rise(energy: np.ndarray, t: np.ndarray) -> EnergyRise:
    """The largest rise of ``energy`` ``(T,)`` sampled at times ``t`` ``(T,)`` (see module)."""
    e = np.asarray(energy, dtype=float)
    t = np.asarray(t, dtype=float)
    if t.shape != e.shape:
        raise ValueError(f"t: shape {t.shape} does not match energy's {e.shape}")
    rise, i, j = largest_rise(e)
    span = float(np.ptp(e))
    scale = max(float(np.max(np.abs(e))), np.finfo(float).tiny)
    noise = ROUNDOFF_REL * scale
    peak = int(np.argmax(e))
    rise_after, ia, ja = largest_rise(e[peak:])
    steps = np.diff(e)
    return EnergyRise(
        rise=rise,
        rise_fraction=rise / span if span > noise else 0.0,
        t_from_s=float(t[i]),
        t_to_s=float(t[j]),
        t_peak_s=float(t[peak]),
        after_peak_rise=rise_after,
        after_peak_rise_fraction=rise_after / span if span > noise else 0.0,
        after_peak_t_from_s=float(t[peak + ia]),
        after_peak_t_to_s=float(t[peak + ja]),
        energy_range=span,
        rising_fraction=float(np.mean(steps > noise)) if steps.size else 0.0,
        monotone=bool(rise <= noise),
    )
