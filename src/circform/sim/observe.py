"""Watching a run while it goes: the observer seam of :func:`circform.sim.simulate`.

``simulate(..., observer=f)`` calls ``f(sample)`` with every recorded :class:`Sample`, in order,
as the simulator produces it (``circform run --live`` publishes each one to Foxglove). The
observer only reads: the run's numbers are the same bits with and without one
(``tests/test_sim_observe.py``).

- The reference loop (:func:`circform.sim.reference.run_numpy`) calls it at every recorded step.
- The compiled path (backend ``"numba"``) runs the kernel in spans of steps, each continuing
  exactly where the last stopped, and calls the observer with the records of a span when it
  ends (:data:`circform.fast.backend.OBSERVE_SPAN_STEPS` steps, at most).
- A backend that cannot be observed (registered without ``observe=True``, e.g. the compiled
  camera path) is skipped by ``backend="auto"`` when an observer is given: the run takes the
  next observable backend (the reference loop, equal to the camera path to round-off). Named
  explicitly, it runs whole, then its samples are handed to the observer in order
  (:func:`replay`): the observer sees the same samples, only not before the run ends.

An observer with a ``start(config)`` method is first handed the run's description (the
``config`` the trajectory will carry) by :func:`circform.sim.run_problem`.

An exception raised by the observer (``KeyboardInterrupt`` on Ctrl-C) stops the run and
propagates out of :func:`~circform.sim.simulate`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True, eq=False)
class Sample:
    """One recorded sample of a run, for all trials. Arrays are read-only views."""

    index: int
    """Position in the trajectory's records (``Trajectory.t[index] == t``)."""
    t: float
    """Simulated time, s."""
    x: np.ndarray
    """``(B, N, 3)`` states ``[px, py, theta]``."""
    omega: np.ndarray
    """``(B, N)`` executed turn rates, rad/s."""
    n_visible: np.ndarray
    """``(B, N)`` neighbours each robot measured."""
    seen: np.ndarray | None = None
    """``(B, N, ceil(K/8))`` uint8, the packed neighbour slots each robot saw (limited sensing,
    as ``Trajectory.seen``), else None."""
    mislabeled: np.ndarray | None = None
    """``(B, N, ceil(K/8))`` uint8, the packed seen slots that held another robot's detection
    (a camera that can get identities wrong, as ``Trajectory.mislabeled``), else None."""

    def visible(self, trial: int, slots: int) -> np.ndarray | None:
        """``(N, K)`` bool: the neighbour slots trial ``trial``'s robots saw (None: all)."""
        if self.seen is None:
            return None
        return np.unpackbits(self.seen[trial], axis=-1, count=slots).astype(bool)

    def mislabels(self, trial: int, slots: int) -> np.ndarray | None:
        """``(N, K)`` bool: the seen slots that held another robot's detection (None: the
        sensor cannot get an identity wrong)."""
        if self.mislabeled is None:
            return None
        return np.unpackbits(self.mislabeled[trial], axis=-1, count=slots).astype(bool)


Observer = Callable[[Sample], Any]
"""What :func:`circform.sim.simulate` calls with each recorded sample."""


def _frozen(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


def sample(
    index: int,
    t: float,
    x: np.ndarray,
    omega: np.ndarray,
    n_visible: np.ndarray,
    seen: np.ndarray | None = None,
    mislabeled: np.ndarray | None = None,
) -> Sample:
    """A :class:`Sample` of read-only views of the given record arrays."""
    return Sample(
        index=int(index),
        t=float(t),
        x=_frozen(x),
        omega=_frozen(omega),
        n_visible=_frozen(n_visible),
        seen=None if seen is None else _frozen(seen),
        mislabeled=None if mislabeled is None else _frozen(mislabeled),
    )


def replay(traj: Any, observer: Observer, *, start: int = 0) -> None:
    """Hand the recorded samples ``start, start + 1, ...`` of a finished run to ``observer``."""
    for k in range(start, len(traj.t)):
        observer(
            sample(
                k,
                traj.t[k],
                traj.x[:, k],
                traj.omega[:, k],
                traj.n_visible[:, k],
                None if traj.seen is None else traj.seen[:, k],
                None if traj.mislabeled is None else traj.mislabeled[:, k],
            )
        )


class Skipping:
    """An observer that passes on only the samples from ``start`` on (a rerun after a fallback
    must not show the samples already shown again)."""

    def __init__(self, observer: Observer, start: int) -> None:
        self.observer, self.start = observer, start

    def __call__(self, s: Sample) -> None:
        if s.index >= self.start:
            self.observer(s)


def partial_trajectory(samples: list[Sample], config: dict, status: str) -> Any:
    """The run so far from the samples an observer kept (a live view stopped by Ctrl-C): a
    :class:`~circform.trajectory.Trajectory` of those samples with ``status``. What a sample
    does not carry is not recorded: ``speed`` (None) and the coincidence count (zeros; the
    status says so). What each robot saw (``seen``) and which of it held another robot's
    detection (``mislabeled``) are kept where the samples carry them."""
    from circform.plants import no_contacts
    from circform.trajectory import Trajectory

    if not samples:
        raise ValueError("no samples: the run produced none before it stopped")
    x = np.stack([s.x for s in samples], axis=1)
    seen = None if samples[0].seen is None else np.stack([s.seen for s in samples], axis=1)
    wrong = samples[0].mislabeled
    wrong = None if wrong is None else np.stack([s.mislabeled for s in samples], axis=1)
    return Trajectory(
        t=np.array([s.t for s in samples]),
        x=x,
        omega=np.stack([s.omega for s in samples], axis=1),
        n_visible=np.stack([s.n_visible for s in samples], axis=1),
        coincident_events=np.zeros(x.shape[0], dtype=np.int64),
        config=config,
        status=f"{status} (coincident measurements not counted)",
        contacts=no_contacts(),
        seen=seen,
        mislabeled=wrong,
    )
