"""Figures of a Trajectory: paths with the graph at snapshot times (Figs. 6, 8, 9), order parameter
and centre spread against time, and potential energy (Fig. 7). matplotlib is imported here only.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from circform.analysis.metrics import center_spread, order_parameter, potential_energy
from circform.analysis.summary import energy_d0, graph_of


def _plt():
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _index_at(t: np.ndarray, when: float) -> int:
    return int(np.clip(np.searchsorted(t, when - 1e-9), 0, len(t) - 1))


def _draw_robots(ax: Any, state: np.ndarray, size: float, colors: list) -> None:
    for i, (px, py, th) in enumerate(state):
        tip = np.array([np.cos(th), np.sin(th)])
        side = np.array([-np.sin(th), np.cos(th)])
        poly = np.array(
            [
                [px, py] + size * tip,
                [px, py] - 0.6 * size * tip + 0.5 * size * side,
                [px, py] - 0.6 * size * tip - 0.5 * size * side,
            ]
        )
        ax.fill(poly[:, 0], poly[:, 1], color=colors[i], zorder=3)


def plot_paths(traj: Any, *, trial: int = 0, snapshots: Any = None, ax: Any = None):
    """One panel per snapshot time: paths so far, robots as triangles, graph edges as lines."""
    plt = _plt()
    t, x = traj.t, traj.x[trial]
    if snapshots is None:
        snapshots = traj.config.get("output", {}).get("snapshots") or list(
            np.linspace(t[0], t[-1], 4)
        )
    snapshots = [min(float(s), float(t[-1])) for s in snapshots]
    graph = graph_of(traj)
    edges = graph.undirected_edges() if graph.n <= 200 else np.zeros((0, 2), dtype=int)
    colors = [plt.cm.tab10(i % 10) for i in range(traj.n)]
    if ax is None:
        fig, axes = plt.subplots(1, len(snapshots), figsize=(4 * len(snapshots), 4), squeeze=False)
        axes = axes[0]
    else:
        fig, axes = ax.figure, [ax] * len(snapshots)
    lo = x[..., :2].min(axis=(0, 1)) - 0.3
    hi = x[..., :2].max(axis=(0, 1)) + 0.3
    size = 0.04 * float(np.max(hi - lo))
    for a, when in zip(axes, snapshots, strict=True):
        k = _index_at(t, when)
        for i in range(traj.n):
            a.plot(x[: k + 1, i, 0], x[: k + 1, i, 1], color=colors[i], lw=0.8, alpha=0.7)
        for i, j in edges:
            a.plot(x[k, [i, j], 0], x[k, [i, j], 1], color="0.5", lw=0.6, ls="--", zorder=2)
        _draw_robots(a, x[k], size, colors)
        a.set_title(f"t = {t[k]:.1f} s")
        a.set_xlim(lo[0], hi[0])
        a.set_ylim(lo[1], hi[1])
        a.set_aspect("equal")
        a.set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    fig.tight_layout()
    return fig


def plot_metrics(traj: Any, *, trial: int = 0):
    """``|p|`` and centre spread (m) against time, with the convergence tolerances."""
    plt = _plt()
    law, sim = traj.config["law"], traj.config["sim"]
    x = traj.x[trial]
    p = order_parameter(x[..., 2])
    spread = center_spread(x, sim["v"], law["omega0"])
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    a1.semilogy(traj.t, np.maximum(p, 1e-16))
    a1.set_ylabel("|p|")
    a2.semilogy(traj.t, np.maximum(spread, 1e-16))
    a2.set_ylabel("centre spread (m)")
    a2.set_xlabel("t (s)")
    tol = traj.config.get("convergence", {})
    if "order_parameter_tol" in tol:
        a1.axhline(tol["order_parameter_tol"], color="0.5", ls=":")
    if "center_spread_tol_m" in tol:
        a2.axhline(tol["center_spread_tol_m"], color="0.5", ls=":")
    fig.tight_layout()
    return fig


def energy_series(traj: Any, *, trial: int = 0, d0: float | None = None) -> np.ndarray:
    """Total potential energy ``f = sum_i f_i`` (eq. 18) at every sample of one trial."""
    graph = graph_of(traj)
    return potential_energy(traj.x[trial], graph, d0 if d0 is not None else energy_d0(traj, graph))


def plot_energy(
    traj: Any, *, trial: int = 0, ax: Any = None, label: str | None = None, d0: float | None = None
):
    """Potential energy against time (Fig. 7)."""
    plt = _plt()
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 3.5))
    else:
        fig = ax.figure
    ax.plot(traj.t, energy_series(traj, trial=trial, d0=d0), label=label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("potential energy f")
    if label:
        ax.legend()
    fig.tight_layout()
    return fig


def save(fig: Any, path: str | Path) -> Path:
    """Save a figure as PNG and close it."""
    plt = _plt()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
