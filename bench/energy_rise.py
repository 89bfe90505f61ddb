"""Fig. 7(b) over many starts: is the rise of the potential energy under law (21) the law's?

The paper says that under law (21) the potential energy decreases monotonically. For each of
Fig. 8 (complete graph, law 21), Fig. 9 (ring, law 21) and Fig. 6 (complete graph, law 17, on
the energy with law (21)'s ``d0``, as Fig. 7(a) draws it), this runs ``--trials`` seeded random
starts (3 m square, at least 0.4 m apart, as the paper configs) over the configs' horizons and
prints the fraction of runs whose energy never rises, and quantiles of the largest rise over any
interval, as a fraction of the energy's range, over the whole run and after the energy's peak
(:mod:`circform.studies.energy_rise`).

    python bench/energy_rise.py                 # 200 starts per config
    python bench/energy_rise.py --trials 20 --json out.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from timing import load  # noqa: E402

from circform.config import RunConfig  # noqa: E402
from circform.studies.energy_rise import energy_rise_study, study_d0  # noqa: E402
from circform.studies.roa import trial_seed  # noqa: E402

CONFIGS = (("fig8", "law (21), complete"), ("fig9", "law (21), ring"), ("fig6", "law (17)"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--trials", type=int, default=200, help="seeded starts per config")
    ap.add_argument("--seed", type=int, default=2026, help="study seed")
    ap.add_argument("--configs", type=Path, default=HERE.parent / "examples" / "paper")
    ap.add_argument("--json", type=Path, default=None, help="write every trial's rise here")
    args = ap.parse_args(argv)
    seeds = [trial_seed(args.seed, (k,)) for k in range(args.trials)]
    d0 = study_d0(RunConfig.from_toml(args.configs / "fig8.toml"))
    print(f"{args.trials} seeded starts per config, study seed {args.seed}, {load()}")
    head = (
        f"{'config':<6} {'law':<20} {'monotone':>9}  {'largest rise, % of range':<26}"
        f"{'after the peak, %':<22}{'rise ends at (s)':<18}"
    )
    print(head)
    print(f"{'':<38}{'min / median / 90% / max':<26}{'median / 90% / max':<22}{'median / max'}")
    print("-" * len(head))
    rows = []
    for name, label in CONFIGS:
        cfg = RunConfig.from_toml(args.configs / f"{name}.toml")
        start = time.perf_counter()
        # law (17) has no potential: it is drawn on law (21)'s (Fig. 7(a)); (21) uses its own d0
        study = energy_rise_study(cfg, seeds, d0=d0 if name == "fig6" else None, name=name)
        row = study.as_dict()
        rows.append(row)
        q, qa, te = row["rise_fraction"], row["after_peak_rise_fraction"], row["rise_end_s"]
        print(
            f"{name:<6} {label:<20} {row['monotone_fraction']:>9.3f}  "
            f"{100 * q['q0']:>4.1f} / {100 * q['q50']:>4.1f} / {100 * q['q90']:>4.1f} / "
            f"{100 * q['q100']:>5.1f}    "
            f"{100 * qa['q50']:>4.1f} / {100 * qa['q90']:>4.1f} / {100 * qa['q100']:>4.1f}    "
            f"{te['q50']:>5.1f} / {te['q100']:>5.1f}   ({time.perf_counter() - start:.1f} s)"
        )
    print(f"done, {load()}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
