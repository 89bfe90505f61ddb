"""Cost of the MuJoCo plant against the kinematic unicycle, in the same run (issue 12).

Three figures, each beside the kinematic plant on the same config:

1. real-time factor (simulated s per wall s) of one fleet of 5 robots (examples/physics/fig8.toml)
   and of 50 robots (complete graph, law 21, a 4 m circle), through the whole loop;
2. trials per second of a batch of Fig. 8 trials stepped on ``--threads`` worker threads;
3. where the time goes (cProfile of the 5-robot run, top functions by own time).

The machine is shared: the load average is printed beside the figures, and each run is timed both
in wall time and in CPU time of this process (all its threads). On a loaded machine the wall
figures fall with the load; the CPU figures are what an idle machine would give (per core).

    python bench/physics.py [--t-final 200] [--batch 100] [--threads 2] [--quick]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import time

from circform.config import RunConfig, run_config

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
FIG8 = os.path.join(ROOT, "examples", "physics", "fig8.toml")


def fleet_of_50(t_final: float, plant: str) -> RunConfig:
    """50 Scarabs, complete graph, law (21), circle of radius 4 m (room for 50 bodies)."""
    cfg = RunConfig.from_toml(FIG8)
    return cfg.with_overrides(
        {
            "robots.n": 50,
            "law.omega0": 0.05,
            "init.arena": 10.0,
            "sim.t_final": t_final,
            "plant.kind": plant,
        }
    )


def timed(cfg: RunConfig) -> tuple[float, float, object]:
    """``(wall s, CPU s, trajectory)`` of one run."""
    started, cpu = time.perf_counter(), time.process_time()
    traj = run_config(cfg)
    return time.perf_counter() - started, time.process_time() - cpu, traj


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t-final", type=float, default=200.0, help="simulated s per run")
    ap.add_argument("--t-final-50", type=float, default=30.0, help="simulated s, 50 robots")
    ap.add_argument("--batch", type=int, default=100, help="Fig. 8 trials in the batch")
    ap.add_argument("--threads", type=int, default=2, help="worker threads of the batch")
    ap.add_argument("--quick", action="store_true", help="t-final 50 s, batch 20")
    args = ap.parse_args()
    if args.quick:
        args.t_final, args.t_final_50, args.batch = 50.0, 10.0, 20
    print(f"load average before: {os.getloadavg()[0]:.2f} (2 cores)")
    base = RunConfig.from_toml(FIG8).with_overrides(
        {"sim.t_final": args.t_final, "plant.threads": 1}
    )
    kinematic = base.with_overrides({"plant.kind": "kinematic"})
    run_config(kinematic.with_overrides({"sim.t_final": 1.0}))  # compile / warm up
    rows = []
    for label, cfg, t_sim in (
        ("5 robots, MuJoCo", base, args.t_final),
        ("5 robots, kinematic", kinematic, args.t_final),
        ("50 robots, MuJoCo", fleet_of_50(args.t_final_50, "mujoco"), args.t_final_50),
        ("50 robots, kinematic", fleet_of_50(args.t_final_50, "kinematic"), args.t_final_50),
    ):
        wall, cpu, _ = timed(cfg)
        rows.append((label, t_sim, wall, cpu))
    print("\nreal-time factor (B = 1, whole loop: sensing, law, actuator, plant)")
    print(
        f"{'run':24s} {'sim s':>7s} {'wall s':>8s} {'RTF wall':>9s} {'CPU s':>8s} {'RTF CPU':>9s}"
    )
    for label, t_sim, wall, cpu in rows:
        rtf_wall, rtf_cpu = t_sim / wall, t_sim / cpu
        print(f"{label:24s} {t_sim:7.0f} {wall:8.2f} {rtf_wall:9.1f} {cpu:8.2f} {rtf_cpu:9.1f}")

    batch = base.with_overrides({"init.batch": args.batch, "plant.threads": args.threads})
    wall_mj, cpu_mj, traj = timed(batch)
    converged = sum(s["converged"] for s in traj_summaries(traj))
    wall_kin, cpu_kin, traj_kin = timed(batch.with_overrides({"plant.kind": "kinematic"}))
    converged_kin = sum(s["converged"] for s in traj_summaries(traj_kin))
    n = args.batch
    print(
        f"\nbatch of {n} Fig. 8 trials ({args.t_final:.0f} s each), load {os.getloadavg()[0]:.1f}"
    )
    print(
        f"MuJoCo, {args.threads} threads: wall {wall_mj:7.1f} s = {n / wall_mj:6.2f} trials/s;"
        f" CPU {cpu_mj:7.1f} s = {n / cpu_mj:6.2f} trials per CPU s"
        f" (converged {converged}/{n})"
    )
    print(
        f"kinematic:          wall {wall_kin:7.2f} s = {n / wall_kin:6.1f} trials/s;"
        f" CPU {cpu_kin:7.2f} s = {n / cpu_kin:6.1f} trials per CPU s"
        f" (converged {converged_kin}/{n}; backend {batch.section('sim')['backend']})"
    )

    profiler = cProfile.Profile()
    profiler.enable()
    run_config(base)
    profiler.disable()
    text = io.StringIO()
    pstats.Stats(profiler, stream=text).sort_stats("tottime").print_stats(8)
    print("\nwhere the time goes (5 robots, MuJoCo, B = 1; own time per function):")
    lines = text.getvalue().splitlines()
    start = next(i for i, line in enumerate(lines) if "ncalls" in line)
    print("\n".join(lines[start : start + 9]))
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


def traj_summaries(traj) -> list[dict]:
    from circform.analysis.summary import summarize_all

    return summarize_all(traj)


if __name__ == "__main__":
    main()
