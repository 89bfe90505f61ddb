"""What a scene shows, as plain arrays: the pure core behind the Foxglove writers.

A :class:`SceneFrame` is one instant of a run: every robot's pose, its trail, the graph edges (and,
when sensing is limited, the edges each robot can see), the circle centres, the design circle
(radius ``v/|omega0|`` about the mean circle centre, where a balanced formation circles) and the
metrics (order parameter ``|p|``, centre spread, potential energy (18)).

:class:`SceneBuilder` turns states into frames, one step at a time (a live run, the ROS recorder)
or from a recorded :class:`~circform.trajectory.Trajectory` (:func:`trajectory_frames`). It keeps
the trails; everything else is a function of the step's state.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np

from circform.analysis.metrics import (
    center_spread,
    circle_centers,
    order_parameter,
    potential_energy,
)
from circform.analysis.summary import energy_d0, graph_of
from circform.errors import ConfigError, StateError, require_positive
from circform.graphs import Graph
from circform.ros import ROBOT_PREFIX

ROOT_FRAME = "world"
"""The fixed frame every scene entity and robot frame hangs from."""

MAX_DRAWN_EDGES = 2000
"""Graphs with more edges are drawn without edges (a complete graph of 64+ robots)."""

METRIC_NAMES = ("order_parameter", "center_spread_m", "potential_energy")

CIRCLE_POINTS = 72
"""Points of the drawn design circle."""


def robot_frame(i: int) -> str:
    """The frame id of robot ``i``: its name in the ROS launch (``robot{i}``)."""
    return f"{ROBOT_PREFIX}{i}"


@dataclass(frozen=True)
class SceneStyle:
    """How the scene is drawn (sizes in metres, durations in simulated seconds)."""

    trail_s: float = 20.0
    """Length of each robot's trail."""
    trail_spacing_s: float = 0.5
    """Smallest time between two trail points (keeps a long trail light)."""
    body_radius_m: float | None = None
    """Robot body radius; default 8 % of the design circle's radius, at most 0.15 m."""

    def __post_init__(self) -> None:
        require_positive("scene.trail_s", self.trail_s, allow_zero=True)
        require_positive("scene.trail_spacing_s", self.trail_spacing_s, allow_zero=True)
        if self.body_radius_m is not None:
            require_positive("scene.body_radius_m", self.body_radius_m)


@dataclass(frozen=True, eq=False)
class SceneFrame:
    """One instant of a run, ready to draw. Arrays are in the root frame, metres and radians."""

    t: float
    """Simulated time, seconds."""
    poses: np.ndarray
    """``(N, 3)`` ``[px, py, theta]``."""
    trails: tuple[np.ndarray, ...]
    """``N`` arrays ``(K_i, 2)``: recent positions of each robot, oldest first, the pose last."""
    edges: np.ndarray
    """``(E, 2)`` undirected graph edges ``(i, j)``, ``i < j`` (empty when not drawn)."""
    visible: np.ndarray | None
    """``(V, 2)`` directed pairs ``(i, j)``: ``i`` sees ``j`` (as recorded by the run, else the
    field of view and range from the true poses); None when sensing sees every neighbour."""
    centers: np.ndarray
    """``(N, 2)`` circle centres ``c_i = r_i + (v/omega0) v_i_perp`` (Fig. 1)."""
    design_center: np.ndarray
    """``(2,)`` mean of the circle centres."""
    design_radius: float
    """``v/|omega0|``: the radius of the circle of a balanced formation."""
    body_radius: float
    metrics: dict[str, float] = field(default_factory=dict)
    mislabeled: np.ndarray | None = None
    """``(M, 2)`` directed pairs ``(i, j)`` of :attr:`visible`: what ``i`` took for ``j`` was
    another robot's detection (a misread marker, a track that took another robot), as the run
    recorded it; None for sensing that cannot get an identity wrong."""

    @property
    def n(self) -> int:
        return int(self.poses.shape[0])

    @property
    def stamp_ns(self) -> int:
        """Simulated time in integer nanoseconds (the log time of every message of the frame)."""
        return time_ns(self.t)

    def circle_points(self, count: int = CIRCLE_POINTS) -> np.ndarray:
        """``(count, 2)`` points of the design circle, counter-clockwise from angle 0."""
        angle = 2 * np.pi * np.arange(count) / count
        return self.design_center + self.design_radius * np.column_stack(
            [np.cos(angle), np.sin(angle)]
        )


def time_ns(t: float) -> int:
    """Seconds to integer nanoseconds, rounded."""
    return int(round(float(t) * 1e9))


class SceneBuilder:
    """Frames of a run from its states, one step at a time.

    Args:
        graph: who may see whom.
        v: forward speed, m/s.
        omega0: nominal turn rate, rad/s (the design circle has radius ``v/|omega0|``).
        d0: the potential's ``d0`` for the energy (18), metres.
        fov_deg, max_range_m: the sensor's field of view and range (360 and inf: sees all).
        style: sizes and trail length.
    """

    def __init__(
        self,
        graph: Graph,
        *,
        v: float,
        omega0: float,
        d0: float,
        fov_deg: float = 360.0,
        max_range_m: float = math.inf,
        style: SceneStyle | None = None,
    ) -> None:
        if not isinstance(graph, Graph):
            raise ConfigError("graph", type(graph).__name__, "expected a circform.graphs.Graph")
        self.graph = graph
        self.v = require_positive("v", v)
        if not (isinstance(omega0, int | float) and math.isfinite(omega0) and omega0 != 0):
            raise ConfigError("omega0", omega0, "must be a finite non-zero number (rad/s)")
        self.omega0 = float(omega0)
        self.d0 = require_positive("d0", d0, allow_zero=True)
        self.fov_deg = float(fov_deg)
        self.max_range_m = float(max_range_m)
        self.style = style or SceneStyle()
        self.radius = self.v / abs(self.omega0)
        self.body_radius = (
            self.style.body_radius_m
            if self.style.body_radius_m is not None
            else min(0.15, 0.08 * self.radius)
        )
        edges = graph.undirected_edges()
        self.edges = edges if len(edges) <= MAX_DRAWN_EDGES else np.zeros((0, 2), dtype=int)
        self.limited = self.fov_deg < 360.0 or math.isfinite(self.max_range_m)
        self._trails: list[deque] = [deque() for _ in range(graph.n)]

    @classmethod
    def from_description(cls, config: dict[str, Any], *, style: SceneStyle | None = None):
        """A builder for a run from its description (a Trajectory's ``config``)."""
        holder = SimpleNamespace(config=config)
        if "omega0" not in config.get("law", {}):
            law = config.get("law", {}).get("kind")
            raise ConfigError("law", law, "a scene needs the law's omega0 (the circle's turn rate)")
        graph = graph_of(holder)
        sensor = config.get("sensor") or {}
        max_range = sensor.get("max_range_m")
        return cls(
            graph,
            v=float(config["sim"]["v"]),
            omega0=float(config["law"]["omega0"]),
            d0=energy_d0(holder, graph),
            fov_deg=float(sensor.get("fov_deg") or 360.0),
            max_range_m=math.inf if max_range is None else float(max_range),
            style=style,
        )

    @property
    def n(self) -> int:
        return self.graph.n

    def reset(self) -> None:
        """Forget the trails (a new run)."""
        for trail in self._trails:
            trail.clear()

    def step(
        self,
        t: float,
        x: np.ndarray,
        *,
        seen: np.ndarray | None = None,
        mislabeled: np.ndarray | None = None,
    ) -> SceneFrame:
        """The frame at simulated time ``t`` (s) of the state ``x`` ``(N, 3)``; extends trails.

        ``seen``: ``(N, K)`` bool over the graph's neighbour slots, what each robot saw at this
        sample as the run recorded it (:meth:`~circform.trajectory.Trajectory.visibility`);
        without it, a limited sensor's visible edges come from the geometry
        (:meth:`visible_pairs`). ``mislabeled``: ``(N, K)`` bool, which of the seen slots held
        another robot's detection (:meth:`~circform.trajectory.Trajectory.mislabels`; needs
        ``seen``), drawn as the frame's :attr:`SceneFrame.mislabeled` pairs.
        """
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n, 3):
            raise StateError(f"scene state: shape {x.shape}; expected ({self.n}, 3)")
        if not np.all(np.isfinite(x)):
            raise StateError(f"scene state at t = {t:g} s is not finite")
        t = float(t)
        self.advance(t, x)
        trails = []
        for i, trail in enumerate(self._trails):
            points = np.array([(px, py) for _, px, py in trail]).reshape(-1, 2)
            if not len(points) or not np.array_equal(points[-1], x[i, :2]):
                points = np.vstack([points, x[i, :2]])
            trails.append(points)
        centers = circle_centers(x, self.v, self.omega0)
        return SceneFrame(
            t=t,
            poses=x.copy(),
            trails=tuple(trails),
            edges=self.edges,
            visible=self._visible(x, seen),
            centers=centers,
            design_center=centers.mean(axis=0),
            design_radius=self.radius,
            body_radius=self.body_radius,
            metrics=self.metrics(x),
            mislabeled=self._mislabeled(seen, mislabeled),
        )

    def advance(self, t: float, x: np.ndarray) -> None:
        """Extend the trails by the state ``x`` ``(N, 3)`` at time ``t`` without building a
        frame (:meth:`step` does this too; a live view calls it for the frames it skips)."""
        t = float(t)
        for i, trail in enumerate(self._trails):
            if trail and t < trail[-1][0]:
                trail.clear()  # time went back: a new run
            if not trail or t - trail[-1][0] >= self.style.trail_spacing_s:
                trail.append((t, x[i, 0], x[i, 1]))
            while trail and t - trail[0][0] > self.style.trail_s:
                trail.popleft()

    def metrics(self, x: np.ndarray) -> dict[str, float]:
        """``|p|``, centre spread (m) and potential energy (18) of one state ``(N, 3)``."""
        return {
            "order_parameter": float(order_parameter(x[:, 2])),
            "center_spread_m": float(center_spread(x, self.v, self.omega0)),
            "potential_energy": float(potential_energy(x, self.graph, self.d0)),
        }

    def _visible(self, x: np.ndarray, seen: np.ndarray | None) -> np.ndarray | None:
        if seen is None:
            return self.visible_pairs(x) if self.limited else None
        seen = np.asarray(seen, dtype=bool)
        if seen.shape != self.graph.neighbor_table().shape:
            expected = self.graph.neighbor_table().shape
            raise StateError(f"scene: seen has shape {seen.shape}; expected {expected}")
        return self._pairs(seen)

    def _mislabeled(self, seen: np.ndarray | None, wrong: np.ndarray | None) -> np.ndarray | None:
        if wrong is None:
            return None
        if seen is None:
            raise StateError("scene: mislabeled needs seen (the slots it marks must be seen)")
        wrong = np.asarray(wrong, dtype=bool)
        if wrong.shape != self.graph.neighbor_table().shape:
            expected = self.graph.neighbor_table().shape
            raise StateError(f"scene: mislabeled has shape {wrong.shape}; expected {expected}")
        return self._pairs(wrong & np.asarray(seen, dtype=bool))

    def _pairs(self, seen: np.ndarray) -> np.ndarray:
        """``(V, 2)`` pairs ``(i, j)`` of the neighbour slots set in ``seen`` ``(N, K)``."""
        table = self.graph.neighbor_table()
        rows, cols = np.nonzero(seen & (table >= 0))
        return np.stack([rows, table[rows, cols]], axis=-1).astype(int)

    def visible_pairs(self, x: np.ndarray) -> np.ndarray:
        """``(V, 2)`` directed pairs ``(i, j)`` of neighbours ``i`` sees from the true poses.

        The geometric part of the sensor (field of view, range); random dropouts are not known
        after the fact and are not shown.
        """
        from circform.sensing.visibility import visible_mask

        table = self.graph.neighbor_table()
        slot = table >= 0
        safe = np.where(slot, table, np.arange(self.n)[:, None])
        diff = x[safe, :2] - x[:, None, :2]
        dist = np.linalg.norm(diff, axis=-1)
        bearing = np.angle(np.exp(1j * (np.arctan2(diff[..., 1], diff[..., 0]) - x[:, None, 2])))
        valid = slot & (dist > 0)
        seen = visible_mask(
            bearing,
            np.where(valid, dist, np.inf),
            valid,
            fov_deg=self.fov_deg,
            max_range_m=self.max_range_m,
        )
        return self._pairs(seen)


def trajectory_frames(
    traj: Any,
    *,
    trial: int = 0,
    every: int = 1,
    style: SceneStyle | None = None,
) -> Iterator[SceneFrame]:
    """The frames of trial ``trial`` of a recorded run, every ``every``-th sample (and the last).

    Where the run recorded what each robot saw (limited sensing), the visible edges are those;
    where it recorded identity errors (``Trajectory.mislabeled``), the frames mark them.
    """
    check_trial(traj, trial)
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ConfigError("every", every, "must be an integer >= 1")
    builder = SceneBuilder.from_description(traj.config, style=style)
    recorded = getattr(traj, "visibility", None)
    seen, _ = recorded(trial) if recorded is not None else (None, None)
    wrong = traj.mislabels(trial) if getattr(traj, "mislabeled", None) is not None else None
    samples = list(range(0, len(traj.t), every))
    if samples and samples[-1] != len(traj.t) - 1:
        samples.append(len(traj.t) - 1)
    for k in samples:
        yield builder.step(
            float(traj.t[k]),
            traj.x[trial, k],
            seen=None if seen is None else seen[k],
            mislabeled=None if wrong is None else wrong[k],
        )


def check_trial(traj: Any, trial: int) -> int:
    """``trial`` if it names a trial of the batch, else a ConfigError naming the range."""
    batch = int(traj.x.shape[0])
    if (
        isinstance(trial, bool)
        or not isinstance(trial, int | np.integer)
        or not (0 <= trial < batch)
    ):
        raise ConfigError("trial", trial, f"allowed: an integer in 0..{batch - 1} (B = {batch})")
    return int(trial)
