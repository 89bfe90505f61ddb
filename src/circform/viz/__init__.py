"""Seeing a run: figures (:mod:`~circform.viz.figures`), outcome plots of many runs
(:mod:`~circform.viz.outcomes`), animations (:mod:`~circform.viz.animation`) and a
self-contained HTML report (:mod:`~circform.viz.report`). matplotlib is imported lazily."""

from __future__ import annotations

from circform.viz.backend import has_display, headless_backend
from circform.viz.figures import (
    draw_snapshot,
    energy_series,
    plot_energy,
    plot_energy_panels,
    plot_metrics,
    plot_paths,
    save,
)
from circform.viz.run_view import RunView, Snapshot, default_snapshots, view_of

__all__ = [
    "RunView",
    "Snapshot",
    "default_snapshots",
    "draw_snapshot",
    "energy_series",
    "has_display",
    "headless_backend",
    "plot_energy",
    "plot_energy_panels",
    "plot_metrics",
    "plot_paths",
    "save",
    "view_of",
]
