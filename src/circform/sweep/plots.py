"""Figures of many runs: outcome frequencies against a swept field (matplotlib, lazily)."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def outcome_bars(
    shares: dict[Any, dict[str, float]],
    path: str | Path,
    *,
    xlabel: str,
    title: str,
    errors: dict[Any, dict[str, tuple[float, float]]] | None = None,
) -> Path:
    """Stacked bars: for each x value, the share of each outcome label (and, given ``errors``,
    the Wilson interval of each share as a whisker at the top of its segment)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = list(shares)
    labels = sorted({label for row in shares.values() for label in row})
    fig, ax = plt.subplots(figsize=(max(4.5, 0.7 * len(xs) + 2.5), 3.6))
    bottom = [0.0] * len(xs)
    cmap = plt.get_cmap("tab20")
    names = [str(x) for x in xs]
    for k, label in enumerate(labels):
        heights = [shares[x].get(label, 0.0) for x in xs]
        ax.bar(names, heights, bottom=bottom, label=label, color=cmap(k % 20))
        if errors is not None:
            tops = [b + h for b, h in zip(bottom, heights, strict=True)]
            lo = [h - errors[x].get(label, (h, h))[0] for x, h in zip(xs, heights, strict=True)]
            hi = [errors[x].get(label, (h, h))[1] - h for x, h in zip(xs, heights, strict=True)]
            ax.errorbar(names, tops, yerr=[lo, hi], fmt="none", ecolor="k", lw=0.6, capsize=2)
        bottom = [b + h for b, h in zip(bottom, heights, strict=True)]
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of trials")
    ax.set_ylim(0, 1.05)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, bbox_to_anchor=(1.02, 1), loc="upper left")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_sweep(table: Any, spec: Any, out_dir: str | Path) -> list[Path]:
    """One PNG per swept field of a sweep table: outcome shares at each value of the field."""
    from circform.sweep.trials import outcome_label

    out_dir = Path(out_dir)
    labels = [outcome_label(r) for r in table.to_dict("records")]
    written = []
    for axis in spec.axes:
        if axis not in table.columns:
            continue
        shares: dict[Any, dict[str, float]] = {}
        values = table[axis].tolist()
        for value in sorted(set(values), key=lambda v: (v is None, str(type(v)), v)):
            picked = [lab for lab, v in zip(labels, values, strict=True) if v == value]
            shares[value] = {lab: picked.count(lab) / len(picked) for lab in set(picked)}
        name = f"outcomes_vs_{axis.replace('.', '_')}.png"
        title = f"{spec.name}: outcomes vs {axis}"
        written.append(outcome_bars(shares, out_dir / name, xlabel=axis, title=title))
    return written
