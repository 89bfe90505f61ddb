"""Figures of a Trajectory: paths with the graph at snapshot times (Figs. 6, 8, 9), order parameter
and centre spread against time, and potential energy (Fig. 7).

matplotlib is imported lazily and no backend is forced: in IPython or Jupyter the figures show as
usual; the ``circform`` commands pick a non-interactive backend when no display is set
(:func:`circform.viz.headless_backend`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from circform.analysis.metrics import potential_energy
from circform.analysis.summary import energy_d0, graph_of
from circform.viz.run_view import RunView, Snapshot, default_snapshots, robot_colors, view_of

ROBOT_IDS_MAX = 30
"""Robots are labelled with their index up to this many robots."""
LEGEND_ROBOTS_MAX = 10
"""Each robot gets a legend entry up to this many robots."""


def pyplot() -> Any:
    """``matplotlib.pyplot``, imported on first use (whatever backend the user has)."""
    import matplotlib.pyplot as plt

    return plt


def robot_triangle(px: float, py: float, theta: float, size: float) -> np.ndarray:
    """``(3, 2)`` corners of a robot drawn as a triangle pointing along its heading."""
    tip = np.array([np.cos(theta), np.sin(theta)])
    side = np.array([-np.sin(theta), np.cos(theta)])
    centre = np.array([px, py])
    return np.array(
        [
            centre + size * tip,
            centre - 0.6 * size * tip + 0.5 * size * side,
            centre - 0.6 * size * tip - 0.5 * size * side,
        ]
    )


def _extent(view: RunView) -> tuple[np.ndarray, np.ndarray]:
    lo = view.x[..., :2].min(axis=(0, 1)) - 0.3
    hi = view.x[..., :2].max(axis=(0, 1)) + 0.3
    return lo, hi


def draw_snapshot(
    ax: Any,
    view: RunView,
    shot: Snapshot,
    *,
    colors: Sequence[Any] | None = None,
    robot_size: float | None = None,
    extent: tuple[np.ndarray, np.ndarray] | None = None,
) -> Any:
    """Draw one panel into ``ax``: paths up to ``shot.time``, robots (triangles along their
    headings, with their index), graph edges, every robot's circle centre ``c_i`` (x), the design
    circle of radius ``v/|omega0|`` about the mean centre and that centre (+). Returns ``ax``."""
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle

    colors = list(colors) if colors is not None else robot_colors(view.n)
    lo, hi = extent if extent is not None else _extent(view)
    size = robot_size if robot_size is not None else 0.04 * float(np.max(hi - lo))
    k = view.index_at(shot.time)
    x = view.x
    for i in range(view.n):
        ax.plot(x[: k + 1, i, 0], x[: k + 1, i, 1], color=colors[i], lw=0.8, alpha=0.7)
    if len(view.edges):
        segs = x[k][view.edges][..., :2]
        ax.add_collection(
            LineCollection(segs, colors="0.45", linewidths=0.7, linestyles="--", zorder=2)
        )
    centers = view.centers()[k]
    mean = centers.mean(axis=0)
    ax.add_patch(Circle(mean, view.radius, fill=False, color="0.2", lw=1.0, ls=":", zorder=1))
    ax.plot(*mean, marker="+", color="k", ms=10, mew=1.5, zorder=4)
    ax.scatter(centers[:, 0], centers[:, 1], marker="x", s=18, c=colors, lw=1.0, zorder=4)
    for i, (px, py, th) in enumerate(x[k]):
        tri = robot_triangle(px, py, th, size)
        ax.fill(tri[:, 0], tri[:, 1], color=colors[i], zorder=5)
        if view.n <= ROBOT_IDS_MAX:
            ax.annotate(
                str(i), (px, py), xytext=(4, 4), textcoords="offset points", fontsize=7, zorder=6
            )
    if shot.label.startswith("closest approach"):
        _, _, i, j = view.closest_approach()
        ax.plot(x[k, [i, j], 0], x[k, [i, j], 1], color="red", lw=1.5, zorder=4)
    title = f"t = {view.t[k]:.1f} s" + (f"\n{shot.label}" if shot.label else "")
    ax.set_title(title, fontsize=9)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    return ax


def legend_handles(view: RunView, colors: Sequence[Any], *, closest: bool = True) -> list[Any]:
    """Legend entries: robots (up to :data:`LEGEND_ROBOTS_MAX`), edges, centres, design circle,
    and (``closest``) the closest pair."""
    from matplotlib.lines import Line2D

    handles = []
    if view.n <= LEGEND_ROBOTS_MAX:
        handles += [
            Line2D([], [], color=colors[i], marker="^", lw=0.8, label=f"robot {i}")
            for i in range(view.n)
        ]
    else:
        handles.append(Line2D([], [], color="0.3", marker="^", lw=0.8, label=f"{view.n} robots"))
    if len(view.edges):
        handles.append(Line2D([], [], color="0.45", ls="--", lw=0.7, label="graph edge"))
    handles += [
        Line2D([], [], color="0.3", marker="x", ls="none", label="circle centre $c_i$"),
        Line2D([], [], color="k", marker="+", ls="none", ms=9, label="mean centre"),
        Line2D([], [], color="0.2", ls=":", label=f"design circle r = {view.radius:g} m"),
    ]
    if closest:
        handles.append(Line2D([], [], color="red", lw=1.5, label="closest pair"))
    return handles


def _as_snapshots(view: RunView, snapshots: Any) -> list[Snapshot]:
    if snapshots is None:
        return default_snapshots(view)
    if np.isscalar(snapshots):
        snapshots = [snapshots]
    t_end = float(view.t[-1])
    return [s if isinstance(s, Snapshot) else Snapshot(min(float(s), t_end), "") for s in snapshots]


def plot_paths(traj: Any, *, trial: int = 0, snapshots: Any = None, ax: Any = None) -> Any:
    """Robot paths with the graph drawn at snapshot times (the paper's Figs. 6, 8, 9).

    Args:
        traj: a :class:`~circform.trajectory.Trajectory`.
        trial: which trial of a batch.
        snapshots: times in seconds (a number or a sequence). Default: the config's
            ``output.snapshots`` (the paper's times for its experiments) plus the convergence time
            and the closest approach of two robots.
        ax: draw into this Axes (one snapshot: the given time, or the end of the run when
            ``snapshots`` is None) or into each Axes of a sequence (one per snapshot).

    Returns:
        The new Figure when ``ax`` is None; otherwise ``ax`` (what was given), as matplotlib's own
        Axes-level functions and pandas' ``plot(ax=...)`` do.
    """
    view = view_of(traj, trial)
    colors = robot_colors(view.n)
    extent = _extent(view)
    if ax is not None:
        axes = list(np.ravel(ax)) if isinstance(ax, Sequence | np.ndarray) else [ax]
        if snapshots is None:
            shots = [Snapshot(float(view.t[-1]), "")] if len(axes) == 1 else None
            if shots is None:
                shots = default_snapshots(view)
        else:
            shots = _as_snapshots(view, snapshots)
        if len(shots) != len(axes):
            from circform.errors import ConfigError

            raise ConfigError(
                "snapshots",
                [s.time for s in shots],
                f"{len(shots)} snapshot(s) for {len(axes)} Axes; pass one time per Axes",
            )
        for a, shot in zip(axes, shots, strict=True):
            draw_snapshot(a, view, shot, colors=colors, extent=extent)
        return ax
    shots = _as_snapshots(view, snapshots)
    plt = pyplot()
    rows = -(-len(shots) // 4)
    cols = -(-len(shots) // rows)
    fig, grid = plt.subplots(
        rows, cols, figsize=(3.6 * cols, 3.8 * rows + 0.9), squeeze=False, layout="constrained"
    )
    for a, shot in zip(grid.flat, shots, strict=False):
        draw_snapshot(a, view, shot, colors=colors, extent=extent)
    for a in list(grid.flat)[len(shots) :]:
        a.set_visible(False)
    for r in range(rows):
        grid[r, 0].set_ylabel("y (m)")
    fig.suptitle(view.title, fontsize=10)
    closest = any(s.label.startswith("closest approach") for s in shots)
    handles = legend_handles(view, colors, closest=closest)
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 8), fontsize=7)
    return fig


def plot_metrics(traj: Any, *, trial: int = 0) -> Any:
    """``|p|`` and centre spread (m) against time, with the convergence tolerances and time."""
    view = view_of(traj, trial)
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    a1.semilogy(view.t, np.maximum(view.order_parameter(), 1e-16), label="|p|")
    a1.set_ylabel("|p|")
    a2.semilogy(view.t, np.maximum(view.center_spread(), 1e-16), label="centre spread")
    a2.set_ylabel("centre spread (m)")
    a2.set_xlabel("t (s)")
    tol = view.config.get("convergence", {})
    if "order_parameter_tol" in tol:
        a1.axhline(tol["order_parameter_tol"], color="0.5", ls=":", label="tolerance")
    if "center_spread_tol_m" in tol:
        a2.axhline(tol["center_spread_tol_m"], color="0.5", ls=":", label="tolerance")
    if view.convergence_time_s is not None:
        for a in (a1, a2):
            a.axvline(view.convergence_time_s, color="tab:green", lw=0.8, label="converged")
    a1.legend(fontsize=7, loc="upper right")
    a2.legend(fontsize=7, loc="upper right")
    fig.suptitle(view.title, fontsize=9)
    fig.tight_layout()
    return fig


def energy_series(traj: Any, *, trial: int = 0, d0: float | None = None) -> np.ndarray:
    """Total potential energy ``f = sum_i f_i`` (eq. 18) at every sample of one trial."""
    graph = graph_of(traj)
    return potential_energy(traj.x[trial], graph, d0 if d0 is not None else energy_d0(traj, graph))


def plot_energy(
    traj: Any, *, trial: int = 0, ax: Any = None, label: str | None = None, d0: float | None = None
) -> Any:
    """Potential energy against time (Fig. 7). Returns the Figure, or ``ax`` when given."""
    plt = pyplot()
    given = ax is not None
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.set_title(view_of(traj, trial).title, fontsize=9)
    else:
        fig = ax.figure
    ax.plot(traj.t, energy_series(traj, trial=trial, d0=d0), label=label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("potential energy f")
    if label:
        ax.legend()
    if given:
        return ax
    fig.tight_layout()
    return fig


def plot_energy_panels(runs: Mapping[str, Any], *, d0: float, trial: int = 0) -> Any:
    """Fig. 7 as in the paper: one panel per run (each with its own energy axis, so a law whose
    energy peaks at 220 does not flatten one that peaks at 30), all with the same ``d0``."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(runs), figsize=(5.2 * len(runs), 3.6), squeeze=False)
    for ax, (label, traj) in zip(axes[0], runs.items(), strict=True):
        energy = energy_series(traj, trial=trial, d0=d0)
        ax.plot(traj.t, energy, color="tab:blue")
        k = int(np.argmax(energy))
        ax.plot(traj.t[k], energy[k], "v", color="tab:red", label=f"peak {energy[k]:.1f}")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("potential energy f")
        ax.legend(fontsize=8)
    fig.suptitle(f"potential energy (eq. 18), d0 = {d0:.3f} m, same initial poses", fontsize=10)
    fig.tight_layout()
    return fig


def save(fig: Any, path: str | Path, *, dpi: int = 110, **options: Any) -> Path:
    """Save a figure (PNG unless ``path`` says otherwise) and close it.

    Atomic: drawn into a temporary sibling and renamed into place, so ``path`` holds the previous
    figure or the complete new one, never half a file (a full disk, an interrupt)."""
    from circform.outputs import atomic_path

    plt = pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = atomic_path(path)
    try:
        fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".").lower() or "png", **options)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
        plt.close(fig)
    return path
