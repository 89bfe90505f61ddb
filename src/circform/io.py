"""Writing a run's results: summary.json, trajectory.npz and its figures."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from circform.jsonsafe import dumps_strict
from circform.outputs import OutputDir, atomic_path, output_dir
from circform.trajectory import Trajectory

RUN_FILES = ("summary.json", "trajectory.npz")
RUN_FIGURES = ("paths.png", "metrics.png", "energy.png")


def write_json(path: str | Path, data: Any) -> Path:
    """Write strict JSON (:func:`circform.jsonsafe.dumps_strict`) atomically (temp + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = atomic_path(path)
    try:
        tmp.write_text(dumps_strict(data) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def run_output_names(prefix: str = "", *, plots: bool = True) -> list[str]:
    """The files :func:`write_run_outputs` writes (under ``prefix/`` when given)."""
    names = [*RUN_FILES, *(RUN_FIGURES if plots else ())]
    return [f"{prefix}/{name}" if prefix else name for name in names]


def write_run_outputs(
    traj: Trajectory, out: str | Path | OutputDir, *, plots: bool = True, prefix: str = ""
) -> dict:
    """Write ``summary.json``, ``trajectory.npz`` and (optionally) the PNG figures.

    ``out`` is a folder (checked, written all at once: see :mod:`circform.outputs`) or an
    :class:`~circform.outputs.OutputDir` being filled (then the files go under ``prefix/``).
    Figures: ``paths.png`` (graph at the snapshot times), ``metrics.png`` (|p| and centre
    spread), ``energy.png`` (potential energy). Returns the summary dict.
    """
    if not isinstance(out, OutputDir):
        with output_dir(out, names=run_output_names(plots=plots)) as target:
            return write_run_outputs(traj, target, plots=plots)

    def name(file: str) -> str:
        return f"{prefix}/{file}" if prefix else file

    traj.save(out.path(name("trajectory.npz")))
    summary = traj.summary()
    out.write_json(name("summary.json"), summary)
    if plots:
        from circform import viz

        viz.save(viz.plot_paths(traj), out.path(name("paths.png")))
        viz.save(viz.plot_metrics(traj), out.path(name("metrics.png")))
        viz.save(viz.plot_energy(traj), out.path(name("energy.png")))
    return summary
