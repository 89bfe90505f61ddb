"""`circform paper --out DIR`: the paper's experiments (Figs. 6-9) and one table.

Runs ``fig6.toml``, ``fig8.toml`` and ``fig9.toml`` from the configs folder (default
``examples/paper``) into ``DIR/fig6`` etc., then the Fig. 7 comparison: the potential energy of
the bearing-only law (17) and of law (21) from the same initial poses, in ``DIR/fig7_energy.png``.
Prints one row per experiment; ``DIR/table.json`` holds the same rows.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from circform.analysis.energy import EnergyRise, energy_rise
from circform.budget import check_config
from circform.cli.main import CLIError
from circform.config import RunConfig, run_config
from circform.io import run_output_names, write_run_outputs
from circform.outputs import OutputDir, output_dir

PAPER_TIMES_S = {"fig6": 25.0, "fig8": 36.0, "fig9": 80.0}
"""Time to balance the paper reports on hardware (Figs. 6, 8, 9)."""

EXPERIMENTS = ("fig6", "fig8", "fig9")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "paper",
        help="reproduce the paper's experiments (Figs. 6-9) and print a table",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", type=Path, default=Path("out/paper"), metavar="DIR")
    p.add_argument(
        "--configs",
        type=Path,
        default=Path("examples/paper"),
        metavar="DIR",
        help="folder holding fig6.toml, fig8.toml, fig9.toml (default: examples/paper)",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=handle)


def _row(name: str, cfg: RunConfig, summary: dict) -> dict:
    return {
        "experiment": name,
        "graph": summary["graph"],
        "law": cfg.section("law")["kind"],
        "converged": summary["converged"],
        "convergence_time_s": summary["convergence_time_s"],
        "paper_time_s": PAPER_TIMES_S.get(name),
        "final_polygon_d": summary["final_polygon_d"],
        "min_pairwise_distance_m": summary["min_pairwise_distance_m"],
        "potential_energy_monotone": summary["potential_energy_monotone"],
        "potential_energy_rise": summary["potential_energy_rise"],
    }


def _fmt(value: object, spec: str = "") -> str:
    if value is None:
        return "-"
    return format(value, spec) if spec else str(value)


def _rise_cell(row: dict) -> str:
    """The largest rise of the energy over any interval, in % of its range (``-``: not computed)."""
    rise = row.get("potential_energy_rise")
    return "-" if rise is None else f"{100 * rise['rise_fraction']:.1f}%"


def energy_verdict(rows: list[dict]) -> list[str]:
    """Fig. 7(b)'s claim, "by using (21) the potential energy monotonically decreases", against
    the measured largest rise of each run's energy (law (17) in Fig. 6 for contrast)."""
    by_name = {r["experiment"]: r for r in rows}
    fig8 = by_name["fig8"]["potential_energy_rise"]
    holds = fig8["monotone"]
    lines = [
        "fig7(b) 'under (21) the potential energy decreases monotonically': "
        + ("holds" if holds else "does NOT hold")
        + " (largest rise over any interval of the run)"
    ]
    labels = {"fig8": "law (21), complete", "fig9": "law (21), ring", "fig6": "law (17), contrast"}
    for name in ("fig8", "fig9", "fig6"):
        rise = by_name[name].get("potential_energy_rise")
        if rise is not None:
            lines.append(f"  {name} {labels[name]}: energy {EnergyRise(**rise).describe()}")
    return lines


def print_table(rows: list[dict]) -> None:
    head = (
        f"{'experiment':<12}{'graph':<10}{'law':<19}{'converged':<11}{'t_conv (s)':>11}"
        f"{'paper (s)':>11}{'polygon':>9}{'min dist (m)':>14}{'energy mono':>13}"
        f"{'energy rise':>13}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        polygon = f"{{5/{r['final_polygon_d']}}}" if r["final_polygon_d"] else "-"
        print(
            f"{r['experiment']:<12}{r['graph']:<10}{r['law']:<19}{_fmt(r['converged']):<11}"
            f"{_fmt(r['convergence_time_s'], '.1f'):>11}{_fmt(r['paper_time_s'], '.0f'):>11}"
            f"{polygon:>9}{_fmt(r['min_pairwise_distance_m'], '.3f'):>14}"
            f"{_fmt(r['potential_energy_monotone']):>13}{_rise_cell(r):>13}"
        )


def handle(args: argparse.Namespace) -> int:
    configs = {}
    for name in EXPERIMENTS:
        path = args.configs / f"{name}.toml"
        if not path.is_file():
            raise CLIError(f"--configs: {args.configs} has no {name}.toml (run from the repo root)")
        configs[name] = RunConfig.from_toml(path)
        check_config(configs[name].data)
    plots = not args.no_plots
    names = [f for e in EXPERIMENTS for f in run_output_names(e, plots=plots)]
    names += ["table.json", *(["fig7_energy.png"] if plots else [])]
    rows, trajs = [], {}
    with output_dir(args.out, names=names) as out:  # checked before the first run
        for name, cfg in configs.items():
            print(f"running {name} ...", file=sys.stderr, flush=True)
            traj = run_config(cfg, progress=sys.stderr.isatty())
            trajs[name] = traj
            summary = write_run_outputs(traj, out, plots=plots, prefix=name)
            rows.append(_row(name, cfg, summary))
        rows.append(fig7_row(trajs["fig6"], trajs["fig8"], out, plots=plots))
        # Fig. 7(a): law (17) has no potential of its own; its energy is f with (21)'s d0
        rows[0]["potential_energy_rise"] = rows[-1]["potential_energy_rise_no_avoidance"]
        rows[0]["potential_energy_monotone"] = rows[0]["potential_energy_rise"]["monotone"]
        out.write_json("table.json", rows)
    print_table(rows)
    fig7 = rows[-1]
    print(
        f"fig7: peak potential energy {fig7['peak_energy_no_avoidance']:.1f} with law (17), "
        f"{fig7['peak_energy_avoidance']:.1f} with law (21), same initial poses: "
        f"{fig7['same_initial_poses']}"
    )
    for line in energy_verdict(rows):
        print(line)
    print(f"results in {args.out}/")
    return 0


def fig7_row(no_avoid, avoid, out: OutputDir, *, plots: bool) -> dict:
    """Fig. 7: energies of (17) and (21) from the same initial poses, with (21)'s d0."""
    import numpy as np

    from circform import viz

    d0 = float(avoid.config["law"]["d0"])
    e_plain = viz.energy_series(no_avoid, d0=d0)
    e_avoid = viz.energy_series(avoid, d0=d0)
    if plots:
        runs = {"law (17), no avoidance": no_avoid, "law (21), with avoidance": avoid}
        viz.save(viz.plot_energy_panels(runs, d0=d0), out.path("fig7_energy.png"))
    same_start = bool(np.array_equal(no_avoid.x[:, 0], avoid.x[:, 0]))
    rise_plain = energy_rise(e_plain, no_avoid.t)
    rise_avoid = energy_rise(e_avoid, avoid.t)
    return {
        "experiment": "fig7",
        "graph": "complete",
        "law": "(17) vs (21)",
        "converged": None,
        "convergence_time_s": None,
        "paper_time_s": None,
        "final_polygon_d": None,
        "min_pairwise_distance_m": None,
        "potential_energy_monotone": rise_avoid.monotone,
        "potential_energy_rise": rise_avoid.as_dict(),
        "potential_energy_rise_no_avoidance": rise_plain.as_dict(),
        "peak_energy_no_avoidance": float(e_plain.max()),
        "peak_energy_avoidance": float(e_avoid.max()),
        "same_initial_poses": same_start,
    }
