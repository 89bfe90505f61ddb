"""Colours of the scene (RGBA in [0, 1]): robot ``i`` has the ``i``-th tab10 colour, as in viz."""

from __future__ import annotations

TAB10 = (
    (0.122, 0.467, 0.706),
    (1.000, 0.498, 0.055),
    (0.173, 0.627, 0.173),
    (0.839, 0.153, 0.157),
    (0.580, 0.404, 0.741),
    (0.549, 0.337, 0.294),
    (0.890, 0.467, 0.761),
    (0.498, 0.498, 0.498),
    (0.737, 0.741, 0.133),
    (0.090, 0.745, 0.812),
)
EDGE = (0.6, 0.6, 0.6, 0.6)
DESIGN = (0.1, 0.1, 0.1, 0.8)
TEXT = (1.0, 1.0, 1.0, 1.0)
MISLABEL = (0.9, 0.0, 0.0, 0.9)
"""A seen slot that held another robot's detection (drawn over the visible edge)."""


def robot_rgba(i: int, alpha: float = 1.0) -> tuple[float, float, float, float]:
    """Robot ``i``'s colour with opacity ``alpha``."""
    r, g, b = TAB10[i % len(TAB10)]
    return r, g, b, alpha
