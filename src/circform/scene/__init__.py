"""Scenes of a run for Foxglove: the pure frame builder, MCAP files and a live WebSocket view.

- :mod:`circform.scene.model`: :class:`SceneFrame` and :class:`SceneBuilder` (NumPy only);
- :mod:`circform.scene.encode`: frames as ``foxglove.SceneUpdate`` / ``FrameTransforms`` / JSON
  metrics (needs ``pip install "circform[foxglove]"``);
- :func:`write_mcap`: a recorded run as an MCAP file; :func:`stream_live`: a run to Foxglove
  over its WebSocket protocol.
"""

from __future__ import annotations

from typing import Any

from circform.scene.model import (
    METRIC_NAMES,
    ROOT_FRAME,
    SceneBuilder,
    SceneFrame,
    SceneStyle,
    robot_frame,
    trajectory_frames,
)

__all__ = [
    "METRIC_NAMES",
    "ROOT_FRAME",
    "SceneBuilder",
    "SceneFrame",
    "SceneStyle",
    "robot_frame",
    "stream_live",
    "trajectory_frames",
    "write_mcap",
]


def __getattr__(name: str) -> Any:
    if name == "write_mcap":
        from circform.scene.mcap import write_mcap

        return write_mcap
    if name == "stream_live":
        from circform.scene.live import stream_live

        return stream_live
    raise AttributeError(f"module 'circform.scene' has no attribute {name!r}")
