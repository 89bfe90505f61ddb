"""`circform robustness CONFIG... --out DIR`: success rate and convergence time against bearing
noise, delay, field of view and dropout (see :mod:`circform.studies.robustness`).

Prints one table per scenario and writes ``DIR/robustness.csv``, ``DIR/robustness.json`` and
``DIR/robustness_<scenario>.png``.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from circform.analysis.metrics import ConvergenceCriteria
from circform.config import RunConfig
from circform.errors import ConfigError, require_positive
from circform.outputs import OutputDir, output_dir
from circform.studies.robustness import AXES, COLUMNS, breaking_points, robustness_study

AXIS_LABELS = {
    "noise_deg": "bearing noise (deg)",
    "delay_s": "measurement delay (s)",
    "fov_deg": "field of view (deg)",
    "dropout": "dropout probability",
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "robustness",
        help="success rate and convergence time against noise, delay, field of view, dropout",
        description=(
            "For each CONFIG (e.g. examples/paper/fig8.toml and fig9.toml), replace [sensing] by "
            "the direct bearing sensor and vary one impairment at a time: bearing noise "
            "(0-10 deg), delay (0-0.5 s), field of view (360-90 deg), dropout (0-50 percent), with "
            "SEEDS batched trials per point. Prints tables; writes robustness.csv, "
            "robustness.json and one PNG per scenario into DIR."
        ),
    )
    p.add_argument("configs", nargs="+", type=Path, metavar="CONFIG", help="run configs (TOML)")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("out/robustness"),
        metavar="DIR",
        help="output folder (default out/robustness)",
    )
    p.add_argument("--seeds", type=int, default=16, help="trials per point (default 16)")
    p.add_argument(
        "--axes",
        default=",".join(AXES),
        help=f"comma-separated impairments (default all: {','.join(AXES)})",
    )
    p.add_argument(
        "--values",
        action="append",
        default=[],
        metavar="AXIS=V1,V2,...",
        help="values of one axis, e.g. --values noise_deg=0,5,10,20 (repeatable)",
    )
    p.add_argument("--t-final", type=float, default=None, help="override [sim] t_final (s)")
    p.add_argument("--order-tol", type=float, default=None, help="override |p| tolerance")
    p.add_argument("--spread-tol", type=float, default=None, help="override spread tolerance (m)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=handle)


def parse_axes(names: str, values: list[str]) -> dict[str, tuple[float, ...]]:
    """The impairments to vary and their values, from ``--axes`` and ``--values``."""
    axes: dict[str, tuple[float, ...]] = {}
    for name in filter(None, (n.strip() for n in names.split(","))):
        if name not in AXES:
            raise ConfigError("--axes", name, f"allowed: {', '.join(AXES)}")
        axes[name] = AXES[name]
    for text in values:
        name, _, listed = text.partition("=")
        if name not in AXES or not listed:
            raise ConfigError("--values", text, f"expected AXIS=V1,V2 with AXIS in {list(AXES)}")
        try:
            axes[name] = tuple(float(v) for v in listed.split(","))
        except ValueError:
            raise ConfigError("--values", text, "values must be numbers") from None
    if not axes:
        raise ConfigError("--axes", names, "name at least one impairment")
    return axes


def _criteria(cfg: RunConfig, args: argparse.Namespace) -> ConvergenceCriteria:
    conv = dict(cfg.data["convergence"])
    if args.order_tol is not None:
        conv["order_parameter_tol"] = require_positive("--order-tol", args.order_tol)
    if args.spread_tol is not None:
        conv["center_spread_tol_m"] = require_positive("--spread-tol", args.spread_tol)
    return ConvergenceCriteria(**conv)


def format_table(rows: list[dict[str, Any]]) -> str:
    """Rows of one scenario as a fixed-width text table."""
    head = f"{'axis':<10} {'value':>7} {'balanced':>9} {'circular':>9} {'median_t_s':>11} "
    head += f"{'radius_m':>9} {'visible':>8}"
    lines = [head, "-" * len(head)]
    for r in rows:
        t = "-" if math.isnan(r["median_time_s"]) else f"{r['median_time_s']:.1f}"
        lines.append(
            f"{r['axis']:<10} {r['value']:>7g} {r['balanced_rate']:>9.2f} "
            f"{r['circular_rate']:>9.2f} {t:>11} {r['radius_m']:>9.3f} {r['visible']:>8.2f}"
        )
    return "\n".join(lines)


def handle(args: argparse.Namespace) -> int:
    axes = parse_axes(args.axes, args.values)
    if args.seeds < 1:
        raise ConfigError("--seeds", args.seeds, "must be >= 1")
    configs = []
    for path in args.configs:
        cfg = RunConfig.from_toml(path)
        if args.t_final is not None:
            cfg = cfg.with_overrides({"sim.t_final": args.t_final})
        configs.append((path, cfg))
    out = OutputDir.prepare(args.out, names=("robustness.csv", "robustness.json"))
    try:
        all_rows, meta = _run_studies(configs, axes, args)
        write_outputs(all_rows, meta, out, plots=not args.no_plots, seeds=args.seeds)
    except BaseException:
        out.abandon()
        raise
    out.commit()
    for (scenario, axis), value in breaking_points(all_rows).items():
        if value is None:
            verdict = "balanced in at least half the trials over the whole range"
        else:
            verdict = f"balanced in fewer than half the trials from {value:g}"
        print(f"{scenario}: {axis}: {verdict}")
    print(f"-> {args.out}")
    return 0


def _run_studies(configs: list, axes: dict, args: argparse.Namespace) -> tuple[list, list]:
    all_rows: list[dict[str, Any]] = []
    meta = []
    for path, cfg in configs:
        name = cfg.data.get("name") or path.stem
        criteria = _criteria(cfg, args)
        started = time.perf_counter()
        rows = robustness_study(cfg, scenario=name, axes=axes, seeds=args.seeds, criteria=criteria)
        wall = time.perf_counter() - started
        print(
            f"{name} ({path}): {cfg.data['graph']['kind']} graph, {cfg.data['law']['kind']}, "
            f"{args.seeds} seeds/point, t_final {cfg.data['sim']['t_final']:g} s, balanced: "
            f"|p| <= {criteria.order_parameter_tol:g}, centre spread <= "
            f"{criteria.center_spread_tol_m:g} m for {criteria.dwell_s:g} s  [{wall:.1f} s]"
        )
        print(format_table(rows))
        print()
        all_rows.extend(rows)
        meta.append(
            {
                "scenario": name,
                "config": str(path),
                "criteria": vars(criteria),
                "t_final_s": cfg.data["sim"]["t_final"],
                "wall_time_s": wall,
            }
        )
    return all_rows, meta


def figure_name(scenario: str) -> str:
    """``robustness_<scenario>.png`` with the scenario name made a safe file name."""
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", scenario).strip("._") or "scenario"
    return f"robustness_{safe}.png"


def write_outputs(
    rows: list[dict[str, Any]], meta: list[dict], out: Path | OutputDir, *, plots: bool, seeds: int
) -> None:
    """``robustness.csv``, ``robustness.json`` and (with ``plots``) one PNG per scenario."""
    if not isinstance(out, OutputDir):
        with output_dir(out) as target:
            write_outputs(rows, meta, target, plots=plots, seeds=seeds)
        return
    with open(out.path("robustness.csv"), "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    payload = {"schema": "circform.robustness/1", "seeds": seeds, "scenarios": meta, "rows": rows}
    out.write_json("robustness.json", payload)  # NaN (no converged trial) is null
    if plots:
        for scenario in dict.fromkeys(r["scenario"] for r in rows):
            fig = plot_rows([r for r in rows if r["scenario"] == scenario], title=scenario)
            fig.savefig(out.path(figure_name(scenario)), dpi=120, bbox_inches="tight")
            fig.clear()
            _close(fig)


def _close(fig: Any) -> None:
    import matplotlib.pyplot as plt

    plt.close(fig)


def rate_intervals(rates: Any, trials: Any) -> tuple[np.ndarray, np.ndarray]:
    """Wilson 95 % intervals ``(lo, hi)`` of success rates measured over ``trials`` each (the
    bounds clipped to the rate against round-off at 0 and 1)."""
    from circform.studies.roa import wilson_interval

    rates = np.asarray(rates, dtype=float)
    bounds = np.array(
        [wilson_interval(round(r * n), n) for r, n in zip(rates, trials, strict=True)]
    ).reshape(-1, 2)
    return np.minimum(bounds[:, 0], rates), np.maximum(bounds[:, 1], rates)


def plot_rows(rows: list[dict[str, Any]], *, title: str):
    """One panel per impairment: success rates (left axis) and median time (right axis)."""
    import matplotlib.pyplot as plt

    axes_names = list(dict.fromkeys(r["axis"] for r in rows))
    fig, panels = plt.subplots(
        1, len(axes_names), figsize=(4 * len(axes_names), 3.4), squeeze=False
    )
    for ax, name in zip(panels[0], axes_names, strict=True):
        sel = [r for r in rows if r["axis"] == name]
        xs = [r["value"] for r in sel]
        for key, fmt, label in (("balanced_rate", "o-", "balanced (radius v/omega0)"),
                                ("circular_rate", "s--", "on a common circle")):  # fmt: skip
            rates = np.array([r[key] for r in sel], dtype=float)
            lo, hi = rate_intervals(rates, [r["seeds"] for r in sel])
            ax.errorbar(xs, rates, yerr=[rates - lo, hi - rates], fmt=fmt, capsize=2, label=label)
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(AXIS_LABELS[name])
        ax.set_ylabel("success rate (95 % Wilson interval)")
        if name == "fov_deg":
            ax.invert_xaxis()
        twin = ax.twinx()
        times = [r["median_time_s"] for r in sel]
        twin.plot(xs, times, "^:", color="tab:red")
        finite = [t for t in times if math.isfinite(t)]
        twin.set_ylim(0, 1.15 * max(finite) if finite else 1.0)  # from 0: honest proportions
        twin.set_ylabel("median convergence time (s)", color="tab:red")
    panels[0][0].legend(loc="lower left", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig
