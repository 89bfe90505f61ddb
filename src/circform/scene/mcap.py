"""A run's scene as an MCAP file for Foxglove (``circform run CONFIG --mcap FILE``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from circform.outputs import atomic_path
from circform.scene.encode import SceneChannels, sdk
from circform.scene.model import SceneStyle, check_trial, trajectory_frames


def write_mcap(
    traj: Any,
    path: str | Path,
    *,
    trial: int = 0,
    every: int = 1,
    style: SceneStyle | None = None,
) -> Path:
    """Write trial ``trial`` of ``traj`` to ``path`` (MCAP, protobuf Foxglove schemas).

    Topics ``/scene``, ``/tf``, ``/metrics`` (see :mod:`circform.scene.encode`), one message each
    per sample (every ``every``-th and the last), logged at the sample's simulated time. The run's
    description is stored as the metadata record ``circform`` (``config`` as JSON, ``trial``,
    ``status``). The file is written beside ``path`` and renamed into place when complete.
    """
    foxglove = sdk()
    trial = check_trial(traj, trial)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = atomic_path(path)
    context = foxglove.Context()
    writer = foxglove.open_mcap(tmp, allow_overwrite=True, context=context)
    try:
        channels = SceneChannels(context)
        for frame in trajectory_frames(traj, trial=trial, every=every, style=style):
            channels.log(frame)
        writer.write_metadata(
            "circform",
            {
                "config": json.dumps(traj.config),
                "trial": str(trial),
                "status": traj.status,
            },
        )
        channels.close()
    except BaseException:
        writer.close()
        tmp.unlink(missing_ok=True)
        raise
    writer.close()
    tmp.replace(path)
    return path
