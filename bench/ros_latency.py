"""ROS 2 runtime: command latency and achieved control rate for 5 and 20 robots.

For each fleet size the same config (complete graph, law 21, 10 Hz control) runs through
`circform ros launch` twice:

- ``realtime``: the fleet simulator paced at real time (``--real-time-factor 1``), as robots run;
  the achieved control rate should be the configured 10 Hz.
- ``lockstep``: as fast as the nodes answer (no pacing): the achieved rate in wall time is the
  throughput of the whole tracker -> controller -> simulator loop.

Reported: command latency inside the controllers (measurement received -> Twist published, wall
time), the loop latency seen by the recorder (odometry received -> that robot's next cmd_vel),
the achieved control rate (commands per robot per second of simulated and of wall time), and, as
the reference in the same run, the in-process law evaluation (ControllerCore.command) and the
in-process `circform run` of the same config (wall seconds per step), with the ratios.

    python bench/ros_latency.py            # 5 and 20 robots, 20 s of simulated time each
    python bench/ros_latency.py --quick    # 5 robots only, 10 s
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import Timing, load, measure  # noqa: E402

from circform.config import RunConfig, run_config
from circform.ros.control import ControllerCore, ControllerSettings
from circform.ros.launch import LaunchOptions, launch


def config(n: int, t_final: float) -> RunConfig:
    return RunConfig.from_dict(
        {
            "robots": {"n": n, "v": 0.2, "omega_max": 1.5},
            "graph": {"kind": "complete"},
            "law": {
                "kind": "bearing_avoidance",
                "omega0": 0.2,
                "kappa": 0.08,
                "kappa_s": 0.1,
                "d0": "balanced",
            },
            "sim": {"integrator": "sampled", "dt": 0.1, "control_dt": 0.1, "t_final": t_final},
            "init": {"seed": 1, "arena": 3.0 if n <= 5 else 8.0, "min_separation": 0.4},
        }
    )


def law_latency_ms(cfg: RunConfig, repeats: int = 2000) -> Timing:
    """Wall time of ``repeats`` controller commands computed in-process (the reference): 5
    timed runs after one warm-up; ``median`` etc. are per command, in ms."""
    x = cfg.initial_states()[0]
    n = len(x)
    names = tuple(f"robot{j}" for j in range(1, n))
    core = ControllerCore(ControllerSettings("robot0", names, cfg.make_law(), 0.2))

    def commands() -> None:
        for k in range(repeats):
            core.measure(0.1 * (k + 1), x[0], x[1:, :2])
            core.command(0.1 * (k + 1))

    t = measure(commands, repeat=5, warmup=1)
    return Timing(tuple(1e3 * s / repeats for s in t.samples), 1, t.load_before, t.load_after)


def sim_step_ms(cfg: RunConfig) -> Timing:
    """Wall time per step of `circform run` of the same config (in-process), ms: 5 timed runs
    after one warm-up."""
    steps = int(round(cfg.section("sim")["t_final"] / cfg.section("sim")["dt"]))
    t = measure(lambda: run_config(cfg), repeat=5, warmup=1)
    return Timing(tuple(1e3 * s / steps for s in t.samples), 1, t.load_before, t.load_after)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="5 robots, 10 s of sim time")
    args = parser.parse_args()
    sizes = [5] if args.quick else [5, 20]
    t_final = 10.0 if args.quick else 20.0
    os.environ.setdefault("ROS_DOMAIN_ID", str(90 + os.getpid() % 10))
    print(f"before: {load()}")
    rows = []
    for n in sizes:
        cfg = config(n, t_final)
        law_t, step_t = law_latency_ms(cfg), sim_step_ms(cfg)
        ref_law, ref_step = law_t.median, step_t.median
        print(
            f"  in-process law: {law_t.describe('ms')}; circform run: {step_t.describe('ms/step')}"
        )
        for mode, rtf in (("realtime", 1.0), ("lockstep", 0.0)):
            with tempfile.TemporaryDirectory() as tmp:
                opts = LaunchOptions(
                    real_time_factor=rtf, stop_on_convergence=False, lockstep_timeout=0.5
                )
                s = launch(cfg, Path(tmp) / "out", opts)["ros"]
            sim_s, wall_s = s["sim_time_s"], s["running_wall_time_s"]
            rate_sim = float(np.mean([r for r in s["control_rate_hz"]["achieved_sim"] if r]))
            lat = s["command_latency_ms"]
            rows.append(
                (
                    n,
                    mode,
                    lat["mean"],
                    lat["max"],
                    s["loop_latency_ms"]["mean"],
                    s["loop_latency_ms"]["p95"],
                    rate_sim,
                    float(np.mean(s["control_rate_hz"]["achieved_wall"])),
                    s["real_time_factor"],
                    s["lockstep_misses"],
                    ref_law,
                    ref_step,
                    1e3 * wall_s / (sim_s / 0.1),
                )
            )
            total = s["wall_time_s"]
            print(f"  done: {n} robots, {mode} ({total:.1f} s wall with start-up)", flush=True)
    head = (
        f"{'N':>3} {'mode':>8} {'cmd lat':>8} {'max':>7} {'loop':>7} {'p95':>7} "
        f"{'rate sim':>8} {'rate wall':>9} {'RTF':>5} {'miss':>4} | {'law ref':>8} "
        f"{'lat/ref':>7} | {'run ms/st':>9} {'ros ms/st':>9} {'ratio':>6}"
    )
    print(
        "\nlatencies in ms (wall), rates in Hz per robot; one ROS run per row (its latencies are "
        "over all its commands); ref = same computation in-process, median of 5 runs"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        n, mode, lat, lat_max, loop, p95, rsim, rwall, rtf, miss, law, step, ros_step = r
        print(
            f"{n:>3} {mode:>8} {lat:8.3f} {lat_max:7.2f} {loop:7.2f} {p95:7.2f} "
            f"{rsim:8.2f} {rwall:9.2f} {rtf:5.2f} {miss:>4} | {law:8.3f} {lat / law:7.1f} | "
            f"{step:9.3f} {ros_step:9.2f} {ros_step / step:6.0f}"
        )
    print(f"after: {load()}")


if __name__ == "__main__":
    main()
