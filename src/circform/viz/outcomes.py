"""Outcome frequencies of many runs (regions of attraction, sweeps) with their Wilson intervals.

Each outcome is its own bar, side by side within a group per x value, and its 95 % Wilson
interval is a whisker about the bar's own top: the frequency and its interval are read off the
same axis, from 0 to 1 (stacked segments would put the whiskers at cumulative heights).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np


def outcome_axes(
    ax: Any,
    shares: Mapping[Any, Mapping[str, float]],
    *,
    errors: Mapping[Any, Mapping[str, tuple[float, float]]] | None = None,
    xlabel: str = "",
) -> dict[str, list[Any]]:
    """Draw ``shares[x][label]`` into ``ax``: one group of bars per x value, one bar per outcome
    present at that x (an outcome keeps its colour in every group); with
    ``errors[x][label] = (lo, hi)`` each bar gets a whisker from ``lo`` to ``hi`` about its own
    top. Returns ``{label: [Rectangle per x where it occurs]}``."""
    from matplotlib import colormaps

    xs = list(shares)
    labels = sorted({label for row in shares.values() for label in row})
    colour = {label: colormaps["tab20"](k % 20) for k, label in enumerate(labels)}
    widest = max((len(row) for row in shares.values()), default=1)
    width = 0.8 / max(widest, 1)
    bars: dict[str, list[Any]] = {label: [] for label in labels}
    for c, x in enumerate(xs):
        present = sorted(shares[x])
        left = c - width * len(present) / 2
        for k, label in enumerate(present):
            where = left + (k + 0.5) * width
            height = float(shares[x][label])
            legend = label if not bars[label] else "_nolegend_"
            (rect,) = ax.bar(where, height, width=width, color=colour[label], label=legend)
            bars[label].append(rect)
            if errors is not None and label in errors.get(x, {}):
                lo, hi = errors[x][label]
                ax.errorbar(
                    where,
                    height,
                    yerr=[
                        [max(height - lo, 0.0)],
                        [max(hi - height, 0.0)],
                    ],  # round-off at p = 0, 1
                    fmt="none",
                    ecolor="k",
                    lw=0.7,
                    capsize=2,
                )
    ax.set_xticks(np.arange(len(xs)), [str(x) for x in xs])
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of trials" + (" (95 % Wilson interval)" if errors else ""))
    ax.set_ylim(0, 1.0)
    return bars


def outcome_bars(
    shares: Mapping[Any, Mapping[str, float]],
    path: str | Path,
    *,
    xlabel: str,
    title: str,
    errors: Mapping[Any, Mapping[str, tuple[float, float]]] | None = None,
) -> Path:
    """Write a PNG of :func:`outcome_axes` (one group of bars per x value) to ``path``."""
    import matplotlib.pyplot as plt

    bars = sum(len(row) for row in shares.values())
    fig, ax = plt.subplots(figsize=(max(4.5, 0.3 * bars + 3.0), 3.6))
    outcome_axes(ax, shares, errors=errors, xlabel=xlabel)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, bbox_to_anchor=(1.02, 1), loc="upper left")
    fig.tight_layout()
    from circform.viz.figures import save

    return save(fig, path, dpi=120)


def shares_with_intervals(
    labels_by_x: Mapping[Any, list[str]],
) -> tuple[dict[Any, dict[str, float]], dict[Any, dict[str, tuple[float, float]]]]:
    """Frequencies and Wilson 95 % intervals of outcome labels, per x value."""
    from circform.studies.roa import wilson_interval

    shares: dict[Any, dict[str, float]] = {}
    errors: dict[Any, dict[str, tuple[float, float]]] = {}
    for x, picked in labels_by_x.items():
        total = len(picked)
        counts = {label: picked.count(label) for label in sorted(set(picked))}
        shares[x] = {label: c / total for label, c in counts.items()}
        errors[x] = {label: wilson_interval(c, total) for label, c in counts.items()}
    return shares, errors
