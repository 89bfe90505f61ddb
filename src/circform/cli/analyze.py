"""`circform analyze ring|roa|camera`: ring equilibria and their stability; regions of
attraction; the balanced polygon under a camera config's law (``analyze camera CONFIG``).

``analyze ring --n 3..12`` prints, for every polygon {N/d}, phi0 = 2 pi d/N and the Jacobian of
the phase model (11) two ways: the paper's J = kappa cos(phi0) B B^T and central finite
differences of circform's phase-model right-hand side. Extra columns, clearly separate: law (3)
with its exact 1/|z_ij| weights (every splay stable) and the unicycle closed loop under the
bearing law (17), linearised in a frame co-rotating with the formation.

``analyze roa --graph ring --n 3..12 --trials 1000`` runs seeded Monte Carlo trials of (17) and
prints the outcome frequencies per N with Wilson 95 % intervals (and a figure with ``--out``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from circform.cli.main import CLIError
from circform.errors import require_finite, require_positive
from circform.graphs import parameterless_kinds
from circform.jsonsafe import dumps_strict
from circform.outputs import OutputDir

N_MAX = 200
ROA_FILES = ("roa.json", "roa.png")


def parse_n_range(text: str) -> list[int]:
    """``"3..12"`` (inclusive), ``"5"`` or ``"3,5,8"``; every value an integer >= 3."""
    try:
        if ".." in text:
            lo, hi = (int(part) for part in text.split("..", 1))
            values = list(range(lo, hi + 1))
        else:
            values = [int(part) for part in text.split(",")]
    except ValueError:
        raise CLIError(f"--n: got {text!r}; expected e.g. 3..12, 5 or 3,5,8") from None
    if not values or min(values) < 3 or max(values) > N_MAX:
        raise CLIError(f"--n: got {text!r}; need robot counts in 3..{N_MAX} (a non-empty range)")
    return values


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "analyze",
        help="theory and Monte Carlo: ring equilibria/stability, regions of attraction",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    kinds = p.add_subparsers(dest="analysis", metavar="ANALYSIS", required=True)

    ring = kinds.add_parser("ring", help="equilibria {N/d} of the ring and their stability")
    ring.add_argument("--n", default="3..12", help="robot counts, e.g. 3..12 (default), 7, 4,6")
    ring.add_argument("--kappa", type=float, default=1.0, help="gain of (11) and (3) (default 1)")
    ring.add_argument(
        "--bearing-kappa", type=float, default=0.1, help="gain of (17) in the unicycle loop"
    )
    ring.add_argument("--v", type=float, default=0.2, help="speed of the unicycle loop, m/s")
    ring.add_argument("--omega0", type=float, default=0.2, help="turn rate of that loop, rad/s")
    ring.add_argument("--json", action="store_true", help="print one JSON object")
    ring.set_defaults(func=handle_ring)

    roa = kinds.add_parser("roa", help="regions of attraction by Monte Carlo (law 17)")
    roa.add_argument("--graph", default="ring", choices=parameterless_kinds())
    roa.add_argument("--n", default="3..8", help="robot counts, e.g. 3..12 (default 3..8)")
    roa.add_argument("--trials", type=int, default=200, help="trials per N (default 200)")
    roa.add_argument("--seed", type=int, default=0, help="study seed (default 0)")
    roa.add_argument("--t-final", type=float, default=None, help="horizon, s (default 300 + 150 N)")
    roa.add_argument("--batch", type=int, default=250, help="trials per batched simulation")
    roa.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    roa.add_argument(
        "--out", type=Path, default=None, metavar="DIR", help="write roa.json, roa.png"
    )
    roa.add_argument("--json", action="store_true", help="print one JSON object")
    roa.add_argument("--quiet", action="store_true", help="no progress line")
    roa.set_defaults(func=handle_roa)

    cam = kinds.add_parser(
        "camera", help="the balanced polygon under a camera config's law: linearisation"
    )
    cam.add_argument("config", type=Path, help="a run config with [sensing] kind = 'camera'")
    cam.add_argument("--json", action="store_true", help="print one JSON object")
    cam.set_defaults(func=handle_camera)


def _fmt_top(eigenvalues: np.ndarray) -> str:
    from circform.analysis.ring_theory import top_real_part_beyond

    return f"{top_real_part_beyond(eigenvalues, [0.0]):+.4f}"


def handle_ring(args: argparse.Namespace) -> int:
    from circform.analysis.ring_theory import ring_equilibria

    ns = parse_n_range(args.n)
    for flag in ("kappa", "bearing_kappa", "v"):
        require_positive(f"--{flag.replace('_', '-')}", getattr(args, flag))
    require_finite("--omega0", args.omega0)
    tables = [
        ring_equilibria(
            n, kappa=args.kappa, bearing_kappa=args.bearing_kappa, v=args.v, omega0=args.omega0
        )
        for n in ns
    ]
    rows = [eq for table in tables for eq in table]
    if args.json:
        print(
            dumps_strict(
                {
                    "analysis": "ring_equilibria",
                    "kappa": args.kappa,
                    "bearing_loop": {
                        "kappa": args.bearing_kappa,
                        "v": args.v,
                        "omega0": args.omega0,
                    },
                    "rows": [eq.as_row() for eq in rows],
                },
                indent=None,
            )
        )
        return 0
    print(
        "Ring equilibria {N/d}, phi0 = 2 pi d/N. Phase model (11) theta' = kappa B sin(B^T theta):"
        f" kappa = {args.kappa}\n"
        "  'analytic' = eig of the paper's J = kappa cos(phi0) B B^T, 'numeric' = eig of central"
        " differences of (11);\n  top = largest eigenvalue besides the rotation mode 0."
    )
    print(
        "  extra: 'law (3)' = exact rotating-frame law (1/|z_ij| weights kept); 'loop (17)' = "
        f"unicycles under the bearing law, kappa = {args.bearing_kappa}, v = {args.v},"
        f" omega0 = {args.omega0},\n  co-rotating frame, top Re beyond the 3 symmetry modes."
    )
    header = (
        f"{'N':>3} {'d':>3} {'phi0/pi':>8} {'top analytic':>13} {'top numeric':>12} "
        f"{'|Ja-Jn|max':>10} {'(11) Thm 3.5':>13} | {'law (3)':>8} | "
        f"{'loop (17)':>10} {'top Re':>8}"
    )
    print(header)
    print("-" * len(header))
    for eq in rows:
        print(
            f"{eq.n:>3} {eq.d:>3} {eq.phi0 / np.pi:>8.4f} {_fmt_top(eq.eigenvalues_analytic):>13} "
            f"{_fmt_top(eq.eigenvalues_numeric):>12} {eq.max_abs_error:>10.1e} "
            f"{eq.verdict:>13} | {eq.exact_verdict:>8} | {eq.bearing_verdict:>10} "
            f"{eq.bearing_top_real_part:>+8.4f}"
        )
    print(
        "Note: the paper's J is the Jacobian of the phase model (11), which drops the 1/|z_ij|"
        " weights of (3).\n  Under the exact law (3) every splay is locally stable"
        " (J = -(kappa/2)|sin(phi0/2)| L). The bearing law (17) on unicycles\n  is exponentially"
        " stable only at d = N/2 (even N) or (N +- 1)/2 (odd N) and unstable or marginal"
        " elsewhere."
    )
    return 0


def handle_camera(args: argparse.Namespace) -> int:
    """``analyze camera CONFIG``: :func:`circform.analysis.camera_theory.camera_equilibrium`."""
    from circform.analysis.camera_theory import camera_equilibrium, stability_threshold
    from circform.config import load_config
    from circform.errors import ConfigError

    cfg = load_config(args.config)
    sensor = cfg.make_sensor()
    camera = getattr(sensor, "camera", None)
    if camera is None:
        raise CLIError(f"{args.config}: [sensing] kind is not 'camera'")
    law, n = cfg.make_law(), cfg.n
    eq = camera_equilibrium(law, camera, n, v=cfg.v)
    threshold = None
    if hasattr(law, "kappa") and eq.verdict == "stable":
        params = {k: v for k, v in law.describe().items() if k != "kind"}
        try:
            threshold = stability_threshold(
                lambda k: type(law)(**{**params, "kappa": k}), camera, n, v=cfg.v,
                lo=law.kappa * 1e-3, hi=law.kappa, iters=30,
            )  # fmt: skip
        except ConfigError:
            threshold = None  # stable down to kappa/1000
    if args.json:
        print(dumps_strict({"analysis": "camera_equilibrium", "kappa_threshold": threshold,
                            **eq.as_row()}, indent=None))  # fmt: skip
        return 0
    print(
        f"{args.config}: {law.describe()['kind']} with a {camera.fov_deg:g} deg {camera.lens} "
        f"camera at yaw {camera.yaw_deg:g} deg, N = {n}, balanced {{{n}/1}} of radius "
        f"{cfg.v / abs(law.omega0):g} m (co-rotating frame, noise-free camera)"
    )
    print(
        f"  residual {eq.residual:.2e}  verdict {eq.verdict}  decay rate {eq.decay_rate:+.4f}/s"
        f"  robots seen {eq.visible}  nearest field-of-view edge {eq.margin_deg:.1f} deg"
    )
    if threshold is not None:
        print(f"  stable for kappa > {threshold:.4g} (bisection; the config has {law.kappa:g})")
    elif hasattr(law, "kappa") and eq.verdict == "stable":
        print(f"  stable for every kappa down to {law.kappa * 1e-3:g} (config: {law.kappa:g})")
    print("  eigenvalues (by real part): " + ", ".join(
        f"{e.real:+.4f}{e.imag:+.4f}i" for e in eq.eigenvalues))  # fmt: skip
    return 0 if eq.verdict != "none" else 1


def _roa_shares(rows: list[Any]) -> tuple[dict, dict]:
    shares = {row.n: row.frequencies for row in rows}
    errors = {row.n: row.intervals for row in rows}
    return shares, errors


def handle_roa(args: argparse.Namespace) -> int:
    from circform.errors import as_int
    from circform.progress import Progress
    from circform.studies.roa import default_horizon, roa_study
    from circform.sweep.executors import process_executor
    from circform.sweep.spec import MAX_SWEEP_TRIALS

    ns = parse_n_range(args.n)
    if args.trials < 1:
        raise CLIError(f"--trials: got {args.trials}; expected an integer >= 1")
    as_int("--seed", args.seed, minimum=0)  # a trial seed's entropy is a non-negative integer
    as_int("--batch", args.batch, minimum=1)
    if args.trials * len(ns) > MAX_SWEEP_TRIALS:
        raise CLIError(
            f"--trials: got {args.trials}; {args.trials * len(ns):,} trials in all, at most "
            f"{MAX_SWEEP_TRIALS:,} (use circform sweep in several folders)"
        )
    out = None if args.out is None else OutputDir.prepare(args.out, names=ROA_FILES)
    executor = process_executor(args.workers)
    total = args.trials * len(ns)
    bar = Progress(
        total, enabled=not args.quiet and sys.stderr.isatty(), label="roa", unit="trials"
    )
    try:
        rows = roa_study(
            ns,
            args.trials,
            graph=args.graph,
            seed=args.seed,
            t_final=args.t_final,
            batch_size=args.batch,
            executor=executor,
            on_chunk=bar.update,
        )
    except BaseException:
        if out is not None:
            out.abandon()
        raise
    bar.close()
    horizons = {n: args.t_final or default_horizon(n) for n in ns}
    result = {
        "analysis": "roa",
        "graph": args.graph,
        "law": "bearing_only (17), omega0 = 0.2, kappa = 0.1, v = 0.2",
        "trials_per_n": args.trials,
        "seed": args.seed,
        "horizon_s": horizons,
        "per_n": [row.as_dict() for row in rows],
    }
    if out is not None:
        from circform.viz.outcomes import outcome_bars

        out.write_json("roa.json", result)
        shares, errors = _roa_shares(rows)
        title = f"regions of attraction, {args.graph}, law (17), {args.trials} trials per N"
        outcome_bars(shares, out.path("roa.png"), xlabel="N", title=title, errors=errors)
        out.commit()
    if args.json:
        print(dumps_strict(result, indent=None))
        return 0
    print(
        f"Regions of attraction: {args.graph}, law (17) (omega0 = 0.2, kappa = 0.1, v = 0.2), "
        f"{args.trials} trials per N, seed {args.seed}; Wilson 95 % intervals"
    )
    for row in rows:
        d = row.as_dict()
        line = f"N = {row.n:>2} (horizon {horizons[row.n]:.0f} s)"
        if d["largest"] is not None:
            line += f": largest {d['largest']}"
        if d["paper_largest"] is not None:
            verdict = "confirms" if d["confirms_paper"] else "does not confirm"
            line += f", paper {' or '.join(d['paper_largest'])}: {verdict}"
        print(line)
        for label, count in d["counts"].items():
            lo, hi = d["wilson95"][label]
            print(f"    {label:>14} {count:>6} {count / row.trials:>7.3f} [{lo:.3f}, {hi:.3f}]")
        if d["not_converged_phase_polygons"]:
            print(f"    not converged but phase-locked: {d['not_converged_phase_polygons']}")
    if args.out is not None:
        print(f"-> {args.out / 'roa.json'}, {args.out / 'roa.png'}")
    return 0
