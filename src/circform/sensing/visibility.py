"""Who robot ``i`` can see now: field-of-view and range masks on neighbour slots.

With an on-board camera (the paper's Section VI outlook) robot ``i`` sees neighbour ``j`` only
when ``j`` lies inside its field of view and within range. The neighbour set then depends on the
state and is directed (``i`` may see ``j`` while ``j`` does not see ``i``); the potential
neighbours are the slots of the graph's neighbour table, and the visibility mask selects among
them at every measurement.

A neighbour is visible when::

    |beta_ij| <= fov / 2   and   rho_ij <= max_range

with ``beta_ij`` the true bearing in ``i``'s body frame (0 straight ahead). ``fov`` is the *full*
opening angle (360 degrees = omnidirectional, 90 degrees = +-45 about the heading). A neighbour
exactly on the boundary counts as visible; "exactly" allows :data:`BOUNDARY_TOL` for the round-off
of computing the bearing from coordinates.
"""

from __future__ import annotations

import math

import numpy as np

from circform.errors import ConfigError, require_limit, require_positive

BOUNDARY_TOL = 1e-9
"""Slack (rad for the field of view, m for the range) within which the boundary is inside."""

FULL_CIRCLE_DEG = 360.0


def check_fov_deg(field: str, fov_deg: float) -> float:
    """Validate a full field-of-view angle in degrees, ``0 < fov <= 360``."""
    value = require_positive(field, fov_deg)
    if value > FULL_CIRCLE_DEG:
        raise ConfigError(field, fov_deg, "must be in (0, 360] degrees (full opening angle)")
    return value


def check_max_range(field: str, max_range_m: float) -> float:
    """Validate a maximum range in metres: ``> 0``, ``inf`` for unlimited."""
    return require_limit(field, max_range_m, unit=" metres")


def visible_mask(
    bearing: np.ndarray,
    dist: np.ndarray,
    valid: np.ndarray,
    *,
    fov_deg: float = FULL_CIRCLE_DEG,
    max_range_m: float = math.inf,
) -> np.ndarray:
    """The slots robot ``i`` sees: valid, inside the field of view and within range.

    Args:
        bearing: ``(..., K)`` true bearings in (-pi, pi], body frame.
        dist: ``(..., K)`` true ranges, metres (``inf`` in invalid slots).
        valid: ``(..., K)`` slots that hold a (non-coincident) neighbour.
        fov_deg: full opening angle of the field of view, degrees (360: all around).
        max_range_m: largest range at which a neighbour is seen, metres.

    Returns:
        ``(..., K)`` bool mask.
    """
    fov_deg = check_fov_deg("sensing.fov_deg", fov_deg)
    max_range_m = check_max_range("sensing.max_range_m", max_range_m)
    seen = np.asarray(valid, dtype=bool)
    if fov_deg < FULL_CIRCLE_DEG:
        half = math.radians(fov_deg) / 2
        seen = seen & (np.abs(bearing) <= half + BOUNDARY_TOL)
    if math.isfinite(max_range_m):
        seen = seen & (dist <= max_range_m + BOUNDARY_TOL)
    return seen


def dropout_mask(
    rng: np.random.Generator, shape: tuple[int, ...], probability: float
) -> np.ndarray:
    """Slots that survive a dropout of ``probability`` (each slot independently), as bool.

    ``probability = 0`` draws nothing from ``rng`` and keeps every slot.
    """
    if probability == 0.0:
        return np.ones(shape, dtype=bool)
    return rng.random(shape) >= probability


def check_probability(field: str, value: float) -> float:
    """Validate a probability in ``[0, 1)``."""
    number = require_positive(field, value, allow_zero=True)
    if number >= 1.0:
        raise ConfigError(field, value, "must be a probability in [0, 1)")
    return number
