"""What the compiled camera path records of each image's neighbour slots, and its unpacking.

Per image the kernel (:mod:`~circform.fast.camera_lanes`) keeps, for observer ``i`` and robot
``j``, one byte ``saw[i, j, lane]``: :data:`SEEN` when robot ``i`` took a detection for robot
``j`` (after identities: marker codes read, tracks matched), plus :data:`MISLABELED` when that
detection was not robot ``j``'s marker (column ``src[j] != j``: another robot's marker or a false
detection). Recorded at record steps only, into ``(B, T, N, N)`` bytes, then packed into the
trajectory's bit records over the graph's neighbour slots (:func:`slot_records`), as the reference
records ``Measurements.valid`` and ``Measurements.mislabeled`` (``Trajectory.seen`` and
``Trajectory.mislabeled``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

SEEN, MISLABELED = 1, 2
"""Bits of a slot's record byte."""


@njit(cache=True, forceinline=True)
def slot_record(i, vis, src, identities, saw):
    """``saw[i, j, lane]`` for every robot ``j != i``: robot ``i`` saw ``j`` (``vis[j]``), and
    (``identities``) whether the detection it took for ``j`` was detection column ``src[j, lane]
    != j``. ``vis (D, L)``, ``src (N, L)``, ``saw (N, N, L)`` uint8."""
    n, lanes = saw.shape[1], saw.shape[2]
    for j in range(n):
        if j == i:
            continue
        for lane in range(lanes):
            seen = vis[j, lane]
            wrong = identities and seen and src[j, lane] != j
            saw[i, j, lane] = (SEEN if seen else 0) + (MISLABELED if wrong else 0)


def slot_records(
    sensor, table: np.ndarray, n_visible: np.ndarray, saw: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None]:
    """``(Trajectory.seen, Trajectory.mislabeled)`` from the recorded bytes ``saw (B, T, N, N)``:
    the bit-packed ``valid`` of each robot's measurement slots, and of those the mislabelled ones
    (None unless ``sensor.records_identities``). Anonymous slots hold the detections first
    (``n_visible`` of them); other slots are the graph's neighbours ``table (N, K)``, seen when
    the robot took a detection for that neighbour."""
    if sensor.identity == "anonymous":
        valid = np.arange(sensor.slots) < n_visible[..., None]
        return np.packbits(valid, axis=-1), None
    rows = np.arange(table.shape[0])[:, None]
    slots = saw[:, :, rows, np.maximum(table, 0)] * (table >= 0)
    seen = np.packbits(slots & SEEN, axis=-1)
    if not sensor.records_identities:
        return seen, None
    return seen, np.packbits(slots & MISLABELED, axis=-1)
