"""Log-log plot of step time against N for the complete graph and the ring (README figure)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_scaling(scaling: dict[str, list[tuple[int, float]]], path: str) -> Path:
    """``scaling[kind] = [(N, seconds per RK4 step), ...]``; draws N^2 and N guide slopes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    styles = {"complete": ("o-", "complete graph"), "ring": ("s-", "ring")}
    for kind, points in scaling.items():
        n, t = np.array(points, dtype=float).T
        marker, label = styles[kind]
        ax.loglog(n, t * 1e3, marker, label=f"{label} (compiled, RK4)")
        # guide slope through the largest size: N^2 for the complete graph, N for the ring
        power = 2 if kind == "complete" else 1
        guide = t[-1] * 1e3 * (n / n[-1]) ** power
        ax.loglog(n, guide, "--", color="grey", lw=1)
        ax.annotate(f"$\\propto N^{power}$" if power == 2 else "$\\propto N$",
                    (n[len(n) // 2], guide[len(n) // 2]), textcoords="offset points",
                    xytext=(-30, 8), color="grey")  # fmt: skip
    ax.set_xlabel("robots N")
    ax.set_ylabel("time per RK4 step (ms)")
    ax.set_title("circform compiled path, 2 cores, float64")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
