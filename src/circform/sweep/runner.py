"""`run_sweep`: the one front door for many runs (resumable, any executor)."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from circform.progress import Progress
from circform.studies.roa import wilson_interval
from circform.sweep.executors import make_executor
from circform.sweep.spec import SweepSpec
from circform.sweep.table import claim_folder, consolidate, done_chunks, read_table, write_part
from circform.sweep.trials import column_types, outcome_label, run_chunk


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
    """
    started = time.perf_counter()
    out_dir = Path(out_dir)
    spec_dict = spec.to_dict()
    types = column_types(spec)
    claim_folder(out_dir, spec_dict, spec.fingerprint())
    done = done_chunks(out_dir)
    chunks = spec.chunks()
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
    bar.close()
    table_path = consolidate(out_dir, types)
    summary = summarize_table(read_table(table_path), spec)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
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
