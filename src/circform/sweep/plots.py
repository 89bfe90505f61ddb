"""Figures of many runs: outcome frequencies against a swept field, with Wilson intervals
(drawn by :mod:`circform.viz.outcomes`; matplotlib lazily)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from circform.viz.outcomes import outcome_bars, shares_with_intervals

__all__ = ["outcome_bars", "plot_sweep"]


def plot_sweep(table: Any, spec: Any, out_dir: str | Path) -> list[Path]:
    """One PNG per swept field of a sweep table: outcome shares at each value of the field."""
    from circform.sweep.trials import outcome_label

    out_dir = Path(out_dir)
    labels = [outcome_label(r) for r in table.to_dict("records")]
    written = []
    for axis in spec.axes:
        if axis not in table.columns:
            continue
        values = table[axis].tolist()
        by_value = {
            value: [lab for lab, v in zip(labels, values, strict=True) if v == value]
            for value in sorted(set(values), key=lambda v: (v is None, str(type(v)), v))
        }
        shares, errors = shares_with_intervals(by_value)
        name = f"outcomes_vs_{axis.replace('.', '_')}.png"
        title = f"{spec.name}: outcomes vs {axis} (Wilson 95 % intervals)"
        written.append(
            outcome_bars(shares, out_dir / name, xlabel=axis, title=title, errors=errors)
        )
    return written
