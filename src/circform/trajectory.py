"""The record of a run: what the simulator returns and what `circform run` saves.

File schema ``circform.trajectory/1`` (NumPy ``.npz``, no pickles):

| key | shape | meaning |
|---|---|---|
| ``schema`` | () str | ``"circform.trajectory/1"`` |
| ``t`` | (T,) | sample times, seconds |
| ``x`` | (B, T, N, 3) | states ``[px, py, theta]``, metres and radians |
| ``omega`` | (B, T, N) | turn rate applied from each sample on, rad/s |
| ``speed`` | (B, T, N) | forward speed applied from each sample on, m/s (optional) |
| ``contacts`` | (C,) | contact rows ``(t, trial, i, j, impulse)`` (optional) |
| ``n_visible`` | (B, T, N) | neighbours each robot saw at each sample |
| ``seen`` | (B, T, N, ceil(K/8)) | which neighbour slots each robot saw, packed bits (optional) |
| ``mislabeled`` | (B, T, N, ceil(K/8)) | seen slots that held another robot, packed (optional) |
| ``coincident_events`` | (B,) | measurements skipped because two robots were at one point |
| ``config`` | () str | the run's config as JSON |
| ``status`` | () str | ``"ok"`` or why the run stopped early |
| ``wall_time_s`` | () | seconds the run took |
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from circform.errors import ConfigError, StateError, TrajectoryFileError, as_int

SCHEMA = "circform.trajectory/1"


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A batched run: ``B`` trials of ``N`` robots sampled at ``T`` times."""

    t: np.ndarray
    x: np.ndarray
    omega: np.ndarray
    n_visible: np.ndarray
    coincident_events: np.ndarray
    config: dict[str, Any] = field(default_factory=dict)
    status: str = "ok"
    wall_time_s: float = 0.0
    speed: np.ndarray | None = None
    """``(B, T, N)`` applied forward speed from each sample on, m/s (None: not recorded)."""
    contacts: np.ndarray | None = None
    """Contacts the plant reported: rows of :data:`circform.plants.CONTACT_DTYPE` (None: no
    record)."""
    seen: np.ndarray | None = None
    """``(B, T, N, ceil(K/8))`` uint8: which of the ``K`` neighbour slots of the graph
    (``graph.neighbor_table()``) each robot saw at each sample, packed with ``np.packbits`` along
    the last axis; recorded when sensing is limited (None: the ideal sensor, which sees every
    neighbour). Read it with :meth:`visibility`."""
    mislabeled: np.ndarray | None = None
    """``(B, T, N, ceil(K/8))`` uint8, packed as :attr:`seen`: which of the seen neighbour slots
    held another robot's detection (a marker misread, an association swap, a false detection
    taken as the neighbour), a subset of :attr:`seen`; recorded by sensors that can get an
    identity wrong (a camera with ``identity = "marker"`` or ``"associate"``; None otherwise).
    Read it with :meth:`mislabels`; ``summary.json``'s ``mislabeled`` gives its fractions."""

    @property
    def batch(self) -> int:
        return int(self.x.shape[0])

    @property
    def n(self) -> int:
        return int(self.x.shape[2])

    @property
    def final_state(self) -> np.ndarray:
        """``(B, N, 3)`` states at the last sample."""
        return self.x[:, -1]

    def check_trial(self, trial: Any, field: str = "trial") -> int:
        """``trial`` as an index ``0..B-1`` of this run, else a :class:`ConfigError` naming it."""
        b = as_int(field, trial, minimum=0)
        if b >= self.batch:
            raise ConfigError(
                field, b, f"must be in 0..{self.batch - 1} (the run has {self.batch})"
            )
        return b

    def trial(self, b: int) -> Trajectory:
        """Trial ``b`` alone, as a ``B = 1`` trajectory."""
        b = self.check_trial(b)
        sl = slice(b, b + 1)
        return Trajectory(
            self.t,
            self.x[sl],
            self.omega[sl],
            self.n_visible[sl],
            self.coincident_events[sl],
            dict(self.config),
            self.status,
            self.wall_time_s,
            None if self.speed is None else self.speed[sl],
            None if self.contacts is None else _trial_contacts(self.contacts, b),
            None if self.seen is None else self.seen[sl],
            None if self.mislabeled is None else self.mislabeled[sl],
        )

    def visibility(self, trial: int = 0) -> tuple[np.ndarray | None, np.ndarray | None]:
        """``(seen (T, N, K) bool, neighbours (N, K) int)``: whether robot ``i`` saw the
        neighbour in slot ``k`` (robot ``neighbours[i, k]``; ``-1`` pads) at each sample;
        ``(None, None)`` when the run did not record it (ideal sensing: every neighbour seen)."""
        trial = self.check_trial(trial)
        if self.seen is None:
            return None, None
        from circform.analysis.summary import graph_of

        table = graph_of(self).neighbor_table()
        slots = table.shape[1]
        if self.seen.shape[-1] != -(-slots // 8):
            raise StateError(
                f"seen has {self.seen.shape[-1]} bytes per robot; the graph has {slots} slots"
            )
        mask = np.unpackbits(self.seen[trial], axis=-1, count=slots).astype(bool)
        return mask, table

    def mislabels(self, trial: int = 0) -> np.ndarray | None:
        """``(T, N, K)`` bool: whether the slot-``k`` neighbour robot ``i`` saw at each sample was
        in fact another robot's detection (slots as :meth:`visibility`'s); None when the run did
        not record identities (sensors that cannot get one wrong)."""
        trial = self.check_trial(trial)
        if self.mislabeled is None:
            return None
        seen, _ = self.visibility(trial)
        slots = seen.shape[-1]
        return np.unpackbits(self.mislabeled[trial], axis=-1, count=slots).astype(bool)

    # -- persistence ------------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """Write the trajectory to ``path`` (``.npz``, schema ``circform.trajectory/1``).

        Written to a temporary file in the same folder and renamed into place, so ``path`` holds
        either the previous file or the complete new one, never half of it."""
        path = _save_path(path)
        optional = {}
        if self.speed is not None:
            optional["speed"] = self.speed
        if self.contacts is not None:
            optional["contacts"] = self.contacts
        if self.seen is not None:
            optional["seen"] = self.seen
        if self.mislabeled is not None:
            optional["mislabeled"] = self.mislabeled
        from circform.outputs import atomic_path

        tmp = atomic_path(path)
        try:
            with open(tmp, "wb") as fh:
                np.savez_compressed(
                    fh,
                    **optional,
                    schema=np.array(SCHEMA),
                    t=self.t,
                    x=self.x,
                    omega=self.omega,
                    n_visible=self.n_visible,
                    coincident_events=self.coincident_events,
                    config=np.array(json.dumps(self.config)),
                    status=np.array(self.status),
                    wall_time_s=np.array(self.wall_time_s),
                )
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a trajectory written by :meth:`save`, checked against the schema.

        Raises:
            TrajectoryFileError: (a ``ValueError``) naming the file and what is wrong with it:
                missing, truncated or corrupt, a missing key, a wrong shape, ``t`` and ``x`` of
                different lengths, non-finite states (see :mod:`circform.trajectory_schema`).
        """
        from circform.trajectory_schema import read_trajectory_arrays

        return cls(**read_trajectory_arrays(path))

    def equals(self, other: Trajectory) -> bool:
        """Bit-for-bit equality of every array and of the config."""
        return (
            np.array_equal(self.t, other.t)
            and np.array_equal(self.x, other.x)
            and np.array_equal(self.omega, other.omega)
            and np.array_equal(self.n_visible, other.n_visible)
            and np.array_equal(self.coincident_events, other.coincident_events)
            and _optional_equal(self.speed, other.speed)
            and _optional_equal(self.contacts, other.contacts)
            and _optional_equal(self.seen, other.seen)
            and _optional_equal(self.mislabeled, other.mislabeled)
            and self.config == other.config
            and self.status == other.status
        )

    # -- views ------------------------------------------------------------------------------

    def summary(self, **convergence_options: float) -> dict[str, Any]:
        """The ``summary.json`` of trial 0 (see :func:`circform.analysis.summary.summarize`).

        ``convergence_options`` are fields of
        :class:`~circform.analysis.metrics.ConvergenceCriteria` (``order_parameter_tol``,
        ``center_spread_tol_m``, ``dwell_s``) replacing the run's own criteria."""
        from dataclasses import fields, replace

        from circform.analysis.summary import criteria_of, summarize

        if not convergence_options:
            return summarize(self)
        base = criteria_of(self)
        allowed = [f.name for f in fields(base)]
        for key in convergence_options:
            if key not in allowed:
                raise ConfigError(key, convergence_options[key], f"allowed: {', '.join(allowed)}")
        return summarize(self, criteria=replace(base, **convergence_options))

    def to_pandas(self, trial: int = 0):
        """Long table of trial ``trial``: one row per sample and robot (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:
            from circform.errors import MissingExtraError

            raise MissingExtraError("Trajectory.to_pandas", "sweep") from None

        trial = self.check_trial(trial)
        t_count, n = self.x.shape[1], self.x.shape[2]
        return pd.DataFrame(
            {
                "t": np.repeat(self.t, n),
                "robot": np.tile(np.arange(n), t_count),
                "px": self.x[trial, :, :, 0].ravel(),
                "py": self.x[trial, :, :, 1].ravel(),
                "theta": self.x[trial, :, :, 2].ravel(),
                "omega": self.omega[trial].ravel(),
                "n_visible": self.n_visible[trial].ravel(),
            }
        )

    def plot_paths(self, *, trial: int = 0, snapshots: Any = None, ax: Any = None):
        """Robot paths with the graph drawn at snapshot times (paper's Figs. 6, 8, 9); a new
        Figure, or ``ax`` drawn into (see :func:`circform.viz.plot_paths`)."""
        from circform import viz

        self.check_trial(trial)
        return viz.plot_paths(self, trial=trial, snapshots=snapshots, ax=ax)

    def plot_metrics(self, *, trial: int = 0):
        """``|p|`` and centre spread against time."""
        from circform import viz

        self.check_trial(trial)
        return viz.plot_metrics(self, trial=trial)

    def plot_energy(self, *, trial: int = 0, ax: Any = None, label: str | None = None):
        """Total potential energy against time (paper's Fig. 7)."""
        from circform import viz

        self.check_trial(trial)
        return viz.plot_energy(self, trial=trial, ax=ax, label=label)

    def animate(self, out: str | Path, **options: Any):
        """Render a trial as ``.mp4``, ``.webm`` or ``.gif`` (options of
        :func:`circform.viz.animation.animate`: ``trial``, ``fps``, ``speed``, ``size``,
        ``start``, ``end``, ``trail_s``, ``compact``, ``progress``)."""
        from circform.viz.animation import animate

        return animate(self, out, **options)


def _save_path(path: Any) -> Path:
    """Where :meth:`Trajectory.save` may write: a file path whose folders exist or can be made."""
    if not isinstance(path, str | os.PathLike) or str(path) == "":
        raise TrajectoryFileError(f"{path!r}: expected a file path (trajectory.npz)")
    from circform.outputs import check_file_target

    path = check_file_target(path, "path")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _optional_equal(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return a.dtype == b.dtype and np.array_equal(a, b)


def _trial_contacts(contacts: np.ndarray, b: int) -> np.ndarray:
    """The contacts of trial ``b``, renumbered as trial 0."""
    mine = contacts[contacts["trial"] == b].copy()
    mine["trial"] = 0
    return mine
