"""`circform sweep SWEEP.toml [--out DIR]`: many seeded runs over config fields, as a Parquet table.

Runs every trial of the sweep (grid and/or random axes over dotted config fields; see
``circform.sweep.spec``) on this machine's cores, or on Dask with ``--dask ADDRESS`` (an existing
scheduler) or ``--dask local`` (a LocalCluster of worker processes). Writes ``DIR/parts/`` as
chunks finish, then ``DIR/trials.parquet`` (one row per trial), ``DIR/summary.json`` and
``DIR/plots/``; ``DIR`` defaults to ``out/<file stem>`` under the current directory (``circform
sweep examples/sweeps/ring_roa_small.toml`` writes ``out/ring_roa_small/``). Run the same command
again after an interruption: finished trials are skipped and the final table is the same as an
uninterrupted run's. Needs the extra ``circform[sweep]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from circform.jsonsafe import dumps_strict


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a sweep (grid/random over config fields) into a Parquet table",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("spec", type=Path, help="sweep file (TOML)")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="results folder (default: out/<stem of SPEC>, e.g. out/ring_roa_small)",
    )
    p.add_argument(
        "--dask",
        default=None,
        metavar="ADDRESS",
        help="run on Dask: a scheduler address (tcp://host:8786) or 'local' (LocalCluster)",
    )
    p.add_argument("--workers", type=int, default=None, help="processes/workers (default: cores)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--json", action="store_true", help="print one JSON object (the summary)")
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from circform.sweep import load_sweep, run_sweep
    from circform.sweep.table import _pyarrow

    _pyarrow()  # a missing extra is a user error before anything runs
    spec = load_sweep(args.spec)
    out = args.out if args.out is not None else Path("out") / args.spec.stem
    result = run_sweep(
        spec,
        out,
        dask=args.dask,
        workers=args.workers,
        progress=not args.quiet and sys.stderr.isatty(),
        plots=not args.no_plots,
        notify=lambda message: print(f"circform: sweep: {message}", file=sys.stderr),
    )
    if args.json:
        print(
            dumps_strict(
                {
                    "table": str(result.table_path),
                    "total_trials": result.total_trials,
                    "ran_trials": result.ran_trials,
                    "resumed_trials": result.resumed_trials,
                    "summary": result.summary,
                },
                indent=None,
            )
        )
        return 0
    print(
        f"{spec.name}: {result.total_trials} trials ({result.ran_trials} run now, "
        f"{result.resumed_trials} resumed) in {result.wall_time_s:.1f} s -> {result.table_path}"
    )
    for point in result.summary["points"]:
        fields = " ".join(
            f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
            for k, v in point["overrides"].items()
        )
        counts = ", ".join(f"{k}: {c}" for k, c in point["counts"].items())
        print(f"  [{point['point']}] {fields or '(base)'}: {counts}")
    failed = sum(p["counts"].get("failed", 0) for p in result.summary["points"])
    return 1 if failed == result.total_trials else 0
