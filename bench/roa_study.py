"""Benchmark: a 10,000-trial region-of-attraction study (ring, law 17, N = 3..12, 1000 each).

Times, in the same run:
- the sweep machinery: ``circform.sweep.run_sweep`` with the local process executor (all cores),
  trials batched ``--chunk`` at a time in one ``simulate`` call;
- the naive reference: one trial at a time (``B = 1``) in a plain loop, on ``--naive`` trials of
  every N (a full naive run would take hours); its total is extrapolated per N.
Checks that the naive rows equal the sweep's rows for the same trials, prints trials/s of both and
the ratio, and the load averages before and after each part (the machine may be shared). The
study is one run of minutes, not repeated: quote it with its load.

    python bench/roa_study.py            # the full study (about 10-20 min on 2 free cores)
    python bench/roa_study.py --quick    # N = 3..6, 100 trials each
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import load  # noqa: E402

from circform.studies.roa import ROA_BASE, default_horizon, roa_config, run_trials, trial_seed
from circform.sweep import read_table, run_sweep, sweep_from_dict

CHECK_FIELDS = ("outcome", "polygon_d", "convergence_time_s", "min_neighbor_distance_m")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="N = 3..6, 100 trials per N")
    ap.add_argument("--trials", type=int, default=1000, help="trials per N (default 1000)")
    ap.add_argument("--naive", type=int, default=6, help="naive trials timed per N (default 6)")
    ap.add_argument("--chunk", type=int, default=250, help="trials per batched task")
    ap.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    ap.add_argument("--out", type=Path, default=None, help="keep the sweep folder here")
    args = ap.parse_args(argv)
    ns = list(range(3, 7)) if args.quick else list(range(3, 13))
    trials = 100 if args.quick else args.trials
    grid = [[n, default_horizon(n)] for n in ns]
    spec = sweep_from_dict(
        {
            "base": ROA_BASE,
            "sweep": {
                "name": "bench_roa",
                "seed": 2026,
                "trials": trials,
                "chunk": args.chunk,
                "grid": {"robots.n,sim.t_final": grid},
            },
        }
    )
    print(
        f"ROA study: ring, law (17), N = {ns[0]}..{ns[-1]}, {trials} trials per N "
        f"({spec.total_trials} trials), horizons 300 + 150 N s, dt = 0.1 s"
    )
    print("before:", load())
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_roa_"))
    started = time.perf_counter()
    result = run_sweep(spec, out, workers=args.workers, progress=sys.stderr.isatty())
    fast_s = time.perf_counter() - started
    if result.ran_trials != spec.total_trials:
        print(f"note: {result.resumed_trials} trials were resumed from {out}; time is partial")
    fast_rate = result.ran_trials / fast_s
    print(
        f"sweep (processes, chunk {args.chunk}): {result.ran_trials} trials in {fast_s:.1f} s "
        f"= {fast_rate:.2f} trials/s"
    )
    print("after sweep:", load())

    table = read_table(result.table_path)
    naive_total = 0.0
    mismatches = 0
    for point, n in enumerate(ns):
        cfg = roa_config(n)
        started = time.perf_counter()
        records = [run_trials(cfg, [trial_seed(2026, (point, k))])[0] for k in range(args.naive)]
        per_trial = (time.perf_counter() - started) / args.naive
        naive_total += per_trial * trials
        rows = table[(table["point"] == point) & (table["trial"] < args.naive)]
        for record, row in zip(records, rows.to_dict("records"), strict=True):
            for key in CHECK_FIELDS:
                a, b = record[key], row[key]
                same = (a is None and b != b) or a == b or (a is None and b is None)
                mismatches += not same
        print(f"  naive N = {n:>2}: {per_trial:.2f} s/trial ({args.naive} trials)")
    naive_rate = spec.total_trials / naive_total
    print(
        f"naive loop (B = 1, one process), extrapolated: {naive_total:.0f} s "
        f"= {naive_rate:.3f} trials/s"
    )
    print(f"ratio sweep/naive: {fast_rate / naive_rate:.1f}x")
    print(f"naive rows equal the sweep's: {mismatches == 0} ({mismatches} mismatching fields)")
    print("after naive:", load())
    counts = table.groupby("robots.n")["outcome"].value_counts().unstack(fill_value=0)
    print(counts.to_string())
    return 0 if mismatches == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
