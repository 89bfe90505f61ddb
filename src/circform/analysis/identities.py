"""Identity errors of a run: how many of the neighbour slots a robot saw held another robot.

A sensor that can get an identity wrong (a camera reading colour-coded markers, or keeping
identities by association) records, at each sample, which of the seen neighbour slots held
another robot's detection (``Trajectory.mislabeled``, a subset of ``Trajectory.seen``, both
bit-packed over the graph's neighbour slots). The figure of merit is the *mislabel fraction*:
mislabelled slots over seen slots, over every robot and recorded sample, for the whole run and
for its first and second half (samples with ``t < t_end / 2`` and the rest): a transient's
errors and those that last.
"""

from __future__ import annotations

from typing import Any

import numpy as np

_POPCOUNT = np.array([bin(v).count("1") for v in range(256)], dtype=np.int64)
"""Set bits of each byte value (the packed records are zero-padded)."""


def slot_counts(bits: np.ndarray) -> np.ndarray:
    """``(B, T)`` set slots of a bit-packed ``(B, T, N, ceil(K/8))`` slot record."""
    return _POPCOUNT[bits].sum(axis=(2, 3))


def mislabel_counts(traj: Any) -> dict[str, np.ndarray] | None:
    """Per trial ``(B,)`` int arrays: ``seen``, ``mislabeled`` over the run, and
    ``seen_first, mislabeled_first, seen_second, mislabeled_second`` over its halves; None when
    the run recorded no identities (``traj.mislabeled`` is None)."""
    if getattr(traj, "mislabeled", None) is None:
        return None
    if traj.seen is None or traj.seen.shape != traj.mislabeled.shape:
        raise ValueError("mislabeled needs the visibility record seen of the same shape")
    seen, wrong = slot_counts(traj.seen), slot_counts(traj.mislabeled)
    t = np.asarray(traj.t, dtype=float)
    first = t < 0.5 * t[-1]
    return {
        "seen": seen.sum(axis=1),
        "mislabeled": wrong.sum(axis=1),
        "seen_first": seen[:, first].sum(axis=1),
        "mislabeled_first": wrong[:, first].sum(axis=1),
        "seen_second": seen[:, ~first].sum(axis=1),
        "mislabeled_second": wrong[:, ~first].sum(axis=1),
    }


def _fraction(wrong: int, seen: int) -> float | None:
    return None if seen == 0 else wrong / seen


def mislabel_summary(counts: dict[str, np.ndarray] | None, b: int) -> dict[str, Any] | None:
    """``summary.json``'s ``mislabeled`` of trial ``b`` from :func:`mislabel_counts`: the seen
    and mislabelled slot counts and the fractions (None where nothing was seen)."""
    if counts is None:
        return None
    c = {key: int(value[b]) for key, value in counts.items()}
    return {
        "seen_slots": c["seen"],
        "mislabeled_slots": c["mislabeled"],
        "fraction": _fraction(c["mislabeled"], c["seen"]),
        "first_half": _fraction(c["mislabeled_first"], c["seen_first"]),
        "second_half": _fraction(c["mislabeled_second"], c["seen_second"]),
    }
