"""Is the rise of the potential energy a property of the law or of one start? Many seeded starts.

:func:`energy_rise_study` runs one config from ``len(seeds)`` seeded initial poses (trial ``b``
exactly as ``init.seed = seeds[b]``, :func:`circform.studies.roa.initial_states_for_seeds`), as
one batched :func:`circform.sim.simulate` call, and measures each trial's largest energy rise
(:func:`circform.analysis.energy.energy_rise`, eq. (18) summed over robots). The result gives the
fraction of runs whose energy never rises and the distribution of the largest rise.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from circform.analysis.energy import EnergyRise, energy_rise
from circform.analysis.metrics import potential_energy
from circform.config import RunConfig
from circform.laws import balanced_d0
from circform.sim import simulate
from circform.studies.roa import initial_states_for_seeds

QUANTILES = (0.0, 0.1, 0.5, 0.9, 1.0)
"""Quantiles of the largest rise reported by :meth:`EnergyStudy.as_dict`."""


@dataclass(frozen=True)
class EnergyStudy:
    """The largest energy rise of every seeded trial of one config."""

    name: str
    law: str
    graph: str
    d0: float
    seeds: tuple[int, ...]
    rises: tuple[EnergyRise, ...]

    @property
    def monotone_fraction(self) -> float:
        """Fraction of trials whose energy never rises (beyond round-off)."""
        return float(np.mean([r.monotone for r in self.rises]))

    def quantiles(self, field: str = "rise_fraction") -> dict[str, float]:
        """Quantiles (:data:`QUANTILES`) of one :class:`EnergyRise` field over the trials."""
        values = np.array([getattr(r, field) for r in self.rises], dtype=float)
        return {f"q{int(100 * q)}": float(np.quantile(values, q)) for q in QUANTILES}

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "law": self.law,
            "graph": self.graph,
            "d0": self.d0,
            "trials": len(self.rises),
            "monotone_fraction": self.monotone_fraction,
            "rise_fraction": self.quantiles("rise_fraction"),
            "after_peak_rise_fraction": self.quantiles("after_peak_rise_fraction"),
            "rise_end_s": self.quantiles("t_to_s"),
            "rising_fraction": self.quantiles("rising_fraction"),
            "trials_detail": [
                {"seed": s, **r.as_dict()} for s, r in zip(self.seeds, self.rises, strict=True)
            ],
        }


def study_d0(cfg: RunConfig) -> float:
    """The ``d0`` of the energy: the law's when it has one (law (21)), else the balanced one."""
    law_d0 = getattr(cfg.make_law(), "d0", None)
    if law_d0 is not None:
        return float(law_d0)
    return balanced_d0(cfg.make_graph(), cfg.radius)


def energy_rise_study(
    cfg: RunConfig, seeds: Sequence[int], *, d0: float | None = None, name: str | None = None
) -> EnergyStudy:
    """The largest energy rise of ``cfg`` from every seed (see the module docstring).

    Args:
        cfg: a run config with the ideal (deterministic) sensor: the trials run as one batch.
        seeds: one ``init.seed`` per trial.
        d0: the potential's desired distance (default :func:`study_d0`: the law's, else the
            balanced one); pass law (21)'s to compare law (17) on the same energy, as Fig. 7 does.
        name: a label for the result (default: the config's name).
    """
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("seeds: expected at least one seed")
    d0 = study_d0(cfg) if d0 is None else float(d0)
    graph = cfg.make_graph()
    kwargs = cfg.simulate_kwargs()
    kwargs["config"] = None
    traj = simulate(initial_states_for_seeds(cfg, seeds), **kwargs)
    if traj.status != "ok":
        raise RuntimeError(f"simulation {traj.status}")
    rises = tuple(
        energy_rise(potential_energy(traj.x[b], graph, d0), traj.t) for b in range(len(seeds))
    )
    return EnergyStudy(
        name=name or str(cfg.data.get("name") or "run"),
        law=cfg.section("law")["kind"],
        graph=graph.kind,
        d0=d0,
        seeds=seeds,
        rises=rises,
    )
