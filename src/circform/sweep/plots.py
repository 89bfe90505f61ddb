"""Figures of a sweep: outcome frequencies against each swept field (matplotlib, lazily)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from circform.sweep.spec import SweepSpec


def plot_sweep(table: Any, spec: SweepSpec, out_dir: str | Path) -> list[Path]:
    """One stacked-bar PNG per swept field: the share of each outcome at each field value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from circform.sweep.runner import outcome_label

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    table = table.copy()
    table["label"] = [outcome_label(r) for r in table.to_dict("records")]
    labels = sorted(table["label"].unique())
    written = []
    for axis in spec.axes:
        column = axis if axis in table.columns else None
        if column is None:
            continue
        values = sorted(table[column].dropna().unique(), key=lambda v: (str(type(v)), v))
        shares = table.groupby(column)["label"].value_counts(normalize=True).unstack(fill_value=0.0)
        fig, ax = plt.subplots(figsize=(max(4.0, 0.7 * len(values) + 2), 3.5))
        bottom = [0.0] * len(values)
        cmap = plt.get_cmap("tab20")
        for k, label in enumerate(labels):
            heights = [
                float(shares.loc[v, label]) if label in shares.columns else 0.0 for v in values
            ]
            ax.bar([str(v) for v in values], heights, bottom=bottom, label=label, color=cmap(k))
            bottom = [b + h for b, h in zip(bottom, heights, strict=True)]
        ax.set_xlabel(axis)
        ax.set_ylabel("fraction of trials")
        ax.set_ylim(0, 1)
        ax.set_title(f"{spec.name}: outcomes vs {axis}")
        ax.legend(fontsize=7, bbox_to_anchor=(1.02, 1), loc="upper left")
        fig.tight_layout()
        path = out_dir / f"outcomes_vs_{axis.replace('.', '_')}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
    return written
