"""What every view of a run needs: its title, robot colours, the design circle, special times.

Pure NumPy (no matplotlib): the figures, the animation and the report page share these.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from circform.analysis.metrics import (
    center_spread,
    circle_centers,
    convergence,
    order_parameter,
)
from circform.analysis.summary import criteria_of, graph_of
from circform.angles import wrap

MAX_DRAWN_EDGES = 2000
"""Graphs with more edges than this are not drawn (a 200-robot complete graph has 19 900)."""


@dataclass(frozen=True)
class RunView:
    """The facts of one trial that the figures and the animation draw.

    Attributes:
        t: ``(T,)`` sample times, s.
        x: ``(T, N, 3)`` states of the trial.
        v, omega0: speed (m/s) and nominal turn rate (rad/s); the design radius is ``v/|omega0|``.
        edges: ``(E, 2)`` undirected graph edges to draw (empty when too many to draw).
        title: experiment, law and graph in one line.
    """

    t: np.ndarray
    x: np.ndarray
    v: float
    omega0: float
    edges: np.ndarray
    title: str
    convergence_time_s: float | None
    config: dict

    @property
    def n(self) -> int:
        return int(self.x.shape[1])

    @property
    def radius(self) -> float:
        """Design radius ``v/|omega0|`` (m)."""
        return self.v / abs(self.omega0)

    def centers(self) -> np.ndarray:
        """``(T, N, 2)`` circle centres ``c_i`` of every robot."""
        return circle_centers(self.x, self.v, self.omega0)

    def order_parameter(self) -> np.ndarray:
        return order_parameter(self.x[..., 2])

    def center_spread(self) -> np.ndarray:
        return center_spread(self.x, self.v, self.omega0)

    def closest_approach(self) -> tuple[int, float, int, int]:
        """``(sample index, distance m, i, j)`` of the smallest distance between two robots."""
        p = self.x[..., :2]
        n = self.n
        if n < 2:
            return 0, float("inf"), 0, 0
        iu, ju = np.triu_indices(n, k=1)
        if len(iu) <= 50_000:
            d = np.linalg.norm(p[:, iu] - p[:, ju], axis=-1)  # (T, pairs)
            flat = int(np.argmin(d))
            k, pair = divmod(flat, d.shape[1])
            return k, float(d[k, pair]), int(iu[pair]), int(ju[pair])
        from scipy.spatial import cKDTree

        best = (0, float("inf"), 0, 1)
        for k in range(len(self.t)):  # large swarms: nearest neighbours by k-d tree, O(N log N)
            dist, idx = cKDTree(p[k]).query(p[k], k=2)
            i = int(np.argmin(dist[:, 1]))
            if dist[i, 1] < best[1]:
                a, b = sorted((i, int(idx[i, 1])))
                best = (k, float(dist[i, 1]), a, b)
        return best

    def index_at(self, when: float) -> int:
        """Index of the first sample at or after ``when`` (clipped to the run)."""
        return int(np.clip(np.searchsorted(self.t, when - 1e-9), 0, len(self.t) - 1))

    def states_at(self, times: np.ndarray) -> np.ndarray:
        """``(F, N, 3)`` states at ``times`` by linear interpolation between samples (headings
        along the shorter arc), clipped to the recorded span."""
        times = np.clip(np.asarray(times, dtype=float), self.t[0], self.t[-1])
        hi = np.clip(np.searchsorted(self.t, times, side="right"), 1, len(self.t) - 1)
        lo = hi - 1
        span = self.t[hi] - self.t[lo]
        w = np.where(span > 0, (times - self.t[lo]) / np.where(span > 0, span, 1.0), 0.0)
        w = np.clip(w, 0.0, 1.0)[:, None]
        a, b = self.x[lo], self.x[hi]
        out = np.empty_like(a)
        out[..., :2] = a[..., :2] + w[..., None] * (b[..., :2] - a[..., :2])
        out[..., 2] = wrap(a[..., 2] + w * wrap(b[..., 2] - a[..., 2]))
        if len(self.t) == 1:
            out[:] = self.x[0]
        return out


def _law_text(law: dict) -> str:
    gains = ", ".join(
        f"{key} = {law[key]:.3g}"
        for key in ("kappa", "kappa_s", "d0")
        if isinstance(law.get(key), int | float)
    )
    return f"law {law.get('kind', '?')}" + (f" ({gains})" if gains else "")


def run_title(config: dict, n: int) -> str:
    """``"fig8: complete graph, N = 5, law bearing_avoidance (kappa = 0.08, ...)"``."""
    name = config.get("name") or config.get("user_config", {}).get("name")
    graph = config.get("graph", {}).get("kind", "?")
    sensor = config.get("sensor", {})
    parts = [f"{graph} graph, N = {n}", _law_text(config.get("law", {}))]
    if sensor.get("kind") not in (None, "ideal"):
        limits = [
            f"{name} {sensor[key]:g}{unit}"
            for key, name, unit, default in (
                ("fov_deg", "fov", " deg", 360.0),
                ("max_range_m", "range", " m", None),
                ("noise_deg", "noise", " deg", 0.0),
                ("dropout", "dropout", "", 0.0),
            )
            if isinstance(sensor.get(key), int | float) and sensor[key] != default
        ]
        parts.append(f"sensing {sensor['kind']}" + (f" ({', '.join(limits)})" if limits else ""))
    return (f"{name}: " if name else "") + ", ".join(parts)


def view_of(traj: Any, trial: int = 0) -> RunView:
    """The :class:`RunView` of trial ``trial`` of a Trajectory."""
    if not 0 <= trial < traj.batch:
        from circform.errors import ConfigError

        raise ConfigError(
            "trial", trial, f"must be in 0..{traj.batch - 1} (the run has {traj.batch})"
        )
    cfg = traj.config
    v = float(cfg["sim"]["v"])
    omega0 = float(cfg["law"]["omega0"])
    graph = graph_of(traj)
    edges = graph.undirected_edges()
    if len(edges) > MAX_DRAWN_EDGES:
        edges = np.zeros((0, 2), dtype=int)
    x = traj.x[trial]
    conv = convergence(traj.t, x[None], v=v, omega0=omega0, criteria=criteria_of(traj))
    t_conv = float(conv["convergence_time_s"][0])
    return RunView(
        t=np.asarray(traj.t, dtype=float),
        x=x,
        v=v,
        omega0=omega0,
        edges=np.asarray(edges, dtype=int).reshape(-1, 2),
        title=run_title(cfg, traj.n),
        convergence_time_s=None if np.isnan(t_conv) else t_conv,
        config=cfg,
    )


def robot_colors(n: int) -> list[tuple[float, float, float, float]]:
    """One colour per robot: tab10 up to 10 robots, then evenly spaced hues."""
    from matplotlib import colormaps

    if n <= 10:
        cmap = colormaps["tab10"]
        return [cmap(i) for i in range(n)]
    cmap = colormaps["hsv"]
    return [cmap(i / n) for i in range(n)]


@dataclass(frozen=True)
class Snapshot:
    """A panel of the paths figure: a time and why it was chosen."""

    time: float
    label: str


def default_snapshots(view: RunView) -> list[Snapshot]:
    """The config's ``output.snapshots`` (the paper's times for its figures), the convergence
    time (the end when the run did not converge) and the closest approach, in time order."""
    t_end = float(view.t[-1])
    chosen = view.config.get("output", {}).get("snapshots") or list(
        np.linspace(view.t[0], t_end, 4)
    )
    shots = [Snapshot(min(float(s), t_end), "") for s in chosen]
    if view.convergence_time_s is not None:
        shots.append(Snapshot(view.convergence_time_s, "converged"))
    else:
        shots.append(Snapshot(t_end, "end, not converged"))
    k, dist, i, j = view.closest_approach()
    if np.isfinite(dist):
        shots.append(Snapshot(float(view.t[k]), f"closest approach {dist:.3f} m ({i}-{j})"))
    shots.sort(key=lambda s: s.time)
    return shots
