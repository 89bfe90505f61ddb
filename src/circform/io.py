"""Writing a run's results: summary.json, trajectory.npz and its figures."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from circform.trajectory import Trajectory


def write_json(path: Path, data: Any) -> Path:
    """Write JSON atomically (a temporary file renamed into place)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)
    return path


def write_run_outputs(traj: Trajectory, out: str | Path, *, plots: bool = True) -> dict:
    """Write ``summary.json``, ``trajectory.npz`` and (optionally) the PNG figures into ``out``.

    Figures: ``paths.png`` (graph at the snapshot times), ``metrics.png`` (|p| and centre spread),
    ``energy.png`` (potential energy). Returns the summary dict.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    traj.save(out / "trajectory.npz")
    summary = traj.summary()
    write_json(out / "summary.json", summary)
    if plots:
        from circform import viz

        viz.save(viz.plot_paths(traj), out / "paths.png")
        viz.save(viz.plot_metrics(traj), out / "metrics.png")
        viz.save(viz.plot_energy(traj), out / "energy.png")
    return summary
