"""`run_sweep`: the one front door for many runs (resumable, any executor)."""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from circform import stop
from circform.io import write_json
from circform.outputs import check_out_path
from circform.progress import Progress
from circform.studies.roa import wilson_interval
from circform.sweep.executors import Executor, process_executor
from circform.sweep.spec import SweepSpec
from circform.sweep.table import (
    claim_folder,
    consolidate,
    done_chunks,
    lock_folder,
    read_table,
    write_part,
)
from circform.sweep.trials import chunk_seeds, column_types, outcome_label, run_chunk


def make_executor(*, dask: str | None = None, workers: int | None = None) -> Executor:
    """The local process executor, or the Dask one for ``dask = ADDRESS`` or ``"local"``
    (:mod:`circform.sweep.dask_executor`, imported only then: it needs ``circform[sweep]``)."""
    if dask is None:
        return process_executor(workers)
    from circform.sweep.dask_executor import dask_executor

    return dask_executor(dask, workers=workers)


@dataclass(frozen=True)
class SweepResult:
    """What a sweep left in its folder, and how much of it this call computed."""

    out_dir: Path
    table_path: Path
    total_trials: int
    ran_trials: int
    resumed_trials: int
    wall_time_s: float
    summary: dict[str, Any]


def summarize_table(table: Any, spec: SweepSpec) -> dict[str, Any]:
    """Outcome counts, frequencies and Wilson 95 % intervals per point."""
    points = []
    for point in spec.points():
        rows = table[table["point"] == point.index].to_dict("records")
        counts: dict[str, int] = {}
        for row in rows:
            label = outcome_label(row)
            counts[label] = counts.get(label, 0) + 1
        total = len(rows)
        points.append(
            {
                "point": point.index,
                "overrides": point.overrides,
                "trials": total,
                "counts": dict(sorted(counts.items())),
                "frequencies": {k: c / total for k, c in sorted(counts.items())},
                "wilson95": {k: list(wilson_interval(c, total)) for k, c in sorted(counts.items())},
            }
        )
    return {"name": spec.name, "seed": spec.seed, "axes": spec.axes, "points": points}


def run_sweep(
    spec: SweepSpec,
    out_dir: str | Path,
    *,
    dask: str | None = None,
    workers: int | None = None,
    progress: bool = False,
    plots: bool = False,
    notify: Callable[[str], None] | None = None,
) -> SweepResult:
    """Run (or resume) a sweep into ``out_dir``.

    Chunks already in ``out_dir/parts`` are skipped; every finished chunk is written at once;
    the consolidated ``trials.parquet`` is rebuilt from all parts at the end, sorted by
    ``(point, trial)``, so it is the same whatever the executor and however often the sweep was
    interrupted.

    Args:
        spec: the sweep.
        out_dir: results folder (created; must hold this sweep or nothing).
        dask: None for local processes; a scheduler address, or ``"local"`` for a LocalCluster.
        workers: processes (local) or Dask workers (``"local"``); default: every core.
        progress: print done/total, rate and ETA to stderr.
        plots: write ``plots/outcomes_vs_<axis>.png`` (matplotlib).
        notify: called with a one-line message for every part file that failed its check and
            was quarantined (default: a :class:`SweepPartWarning`).
    """
    out_dir = check_out_path(out_dir, names=("sweep.json", "trials.parquet", "summary.json"))
    spec_dict = spec.to_dict()
    types = column_types(spec)
    lock = lock_folder(out_dir)
    try:
        return _run_locked(spec, spec_dict, types, out_dir, dask, workers, progress, plots, notify)
    finally:
        lock.close()


def _notice(message: str) -> None:
    warnings.warn(message, SweepPartWarning, stacklevel=3)


class SweepPartWarning(UserWarning):
    """A part file of a resumed sweep failed its check and was quarantined."""


def _run_locked(spec, spec_dict, types, out_dir, dask, workers, progress, plots, notify):
    started = time.perf_counter()
    claim_folder(out_dir, spec_dict, spec.fingerprint())
    chunks = spec.chunks()
    seeds = chunk_seeds(spec)
    done = done_chunks(out_dir, chunks, types, seeds_of=seeds.__getitem__, notify=notify or _notice)
    todo = [c for c in chunks if c not in done]
    resumed = sum(stop - start for _, start, stop in chunks if (_, start, stop) in done)
    remaining = sum(stop - start for _, start, stop in todo)
    bar = Progress(remaining, enabled=progress and remaining > 0, label="sweep", unit="trials")
    ran = 0
    if todo:
        executor = make_executor(dask=dask, workers=workers)
        for task, rows in executor(run_chunk, [(spec_dict, *c) for c in todo]):
            chunk = tuple(task[1:])
            write_part(out_dir, chunk, rows, types)
            ran += chunk[2] - chunk[1]
            bar.update(ran)
            stop.check()  # asked to stop: the parts written so far stay, the rest is not run
    bar.close()
    table_path = consolidate(out_dir, types, chunks)
    summary = summarize_table(read_table(table_path), spec)
    write_json(out_dir / "summary.json", summary)
    if plots:
        from circform.sweep.plots import plot_sweep

        plot_sweep(read_table(table_path), spec, out_dir / "plots")
    return SweepResult(
        out_dir,
        table_path,
        spec.total_trials,
        ran,
        resumed,
        time.perf_counter() - started,
        summary,
    )
