"""The decay of the centre spread near the marginal ring polygons, and what it means for the RoA.

For N = 4, 6, 8, 10, 12 (polygons {4/1}, {6/2}, {8/3}, {10/4}, {12/5}; law (17), v = omega0 =
0.2, kappa = 0.1, 10 Hz sampled control, as the RoA study), ``--seeds`` starts near the polygon
run on the compiled path for ``--t-final`` seconds; the last decade gives the rate law
``ds/dt = -c s^m`` (:mod:`circform.studies.marginal_decay`): the pooled exponent ``m``, the
constant ``2 c`` of ``s^-2 = s1^-2 + 2 c (t - t1)``, the asymptote ``s ~ K t^(-1/2)`` with
``K = (2 c)^(-1/2)``.

Then ``--roa-trials`` seeded trials of the RoA study (:func:`circform.studies.roa.roa_chunk`,
the same seeds as ``circform analyze roa``) at its horizon 300 + 150 N s: of those not
converged, how many have their headings locked at a marginal polygon, their centre spread, and
when the measured law says that spread reaches the study's 0.02 m tolerance.

    python bench/marginal_decay.py                       # about 5 minutes on 2 busy cores
    python bench/marginal_decay.py --t-final 20000 --seeds 4 --roa-trials 50 --n 4,6
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from timing import load  # noqa: E402

from circform.studies.marginal_decay import (  # noqa: E402
    ROA_SPREAD_TOL_M,
    marginal_decay,
    marginal_polygons,
)
from circform.studies.roa import COLLISION_DISTANCE_M, default_horizon, roa_chunk  # noqa: E402

DAY_S = 86400.0


def human(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "never"
    if seconds < 3600:
        return f"{seconds:.0f} s"
    if seconds < 2 * DAY_S:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / DAY_S:.0f} d"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--n", default="4,6,8,10,12", help="ring sizes (even)")
    ap.add_argument("--seeds", type=int, default=8, help="starts near each polygon")
    ap.add_argument("--t-final", type=float, default=1e5, help="horizon of the decay runs (s)")
    ap.add_argument("--roa-trials", type=int, default=200, help="RoA trials per N (0: none)")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args(argv)
    ns = [int(n) for n in args.n.split(",")]
    print(f"decay near the marginal polygons, law (17), kappa 0.1, {args.seeds} starts, "
          f"{args.t_final:.0f} s, fit over the last decade; {load()}")  # fmt: skip
    head = (
        f"{'N':>3} {'polygon':<8} {'stayed':>6} {'m (se)':>14} {'2c (m^-2/s) min/med/max':>32}"
        f" {'K (m s^1/2)':>12} {'apparent a':>11} {'wall':>7}"
    )
    print(head)
    print("-" * len(head))
    results = {}
    for n in ns:
        start = time.perf_counter()
        r = marginal_decay(n, seeds=range(1000 * n, 1000 * n + args.seeds), t_final=args.t_final)
        lo, med, hi = r.two_c()
        powers = [t.apparent_power for t in r.kept]
        results[n] = r
        polygon = f"{{{n}/{r.d}}}"
        print(
            f"{n:>3} {polygon:<8} {len(r.kept):>3}/{len(r.trials):<2} "
            f"{r.m:>7.3f} ({r.m_stderr:.3f}) {lo:>10.4g} {med:>10.4g} {hi:>10.4g} "
            f"{med**-0.5:>12.1f} {min(powers):>5.2f}-{max(powers):.2f} "
            f"{time.perf_counter() - start:>6.1f}s"
        )
    print(f"{load()}")
    roa_rows = []
    if args.roa_trials:
        print(
            f"\nRoA study trials ({args.roa_trials} per N, seeds of `circform analyze roa`): "
            f"not converged at the horizon; when the law reaches {ROA_SPREAD_TOL_M} m"
        )
        head = (
            f"{'N':>3} {'horizon':>8} {'not conv.':>9} {'at marginal':>11} "
            f"{'spread at horizon (m) min/med/max':>34} {'t to 0.02 m: min / median / max':>34}"
        )
        print(head)
        print("-" * len(head))
        for n in ns:
            horizon = default_horizon(n)
            records = roa_chunk(
                n, 0, args.roa_trials, seed=0, graph="ring", t_final=None, base=None,
                collision_distance_m=COLLISION_DISTANCE_M,
            )  # fmt: skip
            marginal = set(marginal_polygons(n)) | {n - d for d in marginal_polygons(n)}
            stuck = [r for r in records if r["outcome"] == "not_converged"]
            at_marg = [r for r in stuck if r["polygon_d"] in marginal]
            two_c = results[n].two_c()[1] if n in results else float("nan")
            spreads = [r["final_center_spread_m"] for r in at_marg]
            times = [horizon + max(0.0, ROA_SPREAD_TOL_M**-2 - s**-2) / two_c for s in spreads]
            row = {
                "n": n, "horizon_s": horizon, "trials": len(records), "not_converged": len(stuck),
                "at_marginal_polygon": len(at_marg), "spread_at_horizon_m": spreads,
                "time_to_tol_s": times, "two_c": two_c,
            }  # fmt: skip
            roa_rows.append(row)
            if spreads:
                sp = f"{min(spreads):.3f} / {np.median(spreads):.3f} / {max(spreads):.3f}"
                tt = f"{human(min(times))} / {human(float(np.median(times)))} / {human(max(times))}"
            else:
                sp = tt = "-"
            print(
                f"{n:>3} {horizon:>7.0f}s {len(stuck):>5}/{len(records):<3} {len(at_marg):>11} "
                f"{sp:>34} {tt:>34}"
            )
        print(f"{load()}")
    if args.json:
        payload = {
            "decay": [r.as_dict() for r in results.values()],
            "roa": roa_rows,
        }
        args.json.write_text(json.dumps(payload, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
