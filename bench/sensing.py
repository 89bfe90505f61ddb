"""Cost of the issue-4 sensing models against the ideal sensor, in the same run.

Times `simulate` of Fig. 8 (5 robots, law 21, 10 Hz sampled control) with each sensing model and
prints seconds per run and the ratio to the ideal sensor (the reference path). The machine is
shared: note `uptime` next to the figures.

    python bench/sensing.py [--batch 1 16 64] [--t-final 200] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from circform.dynamics.actuation import DifferentialDrive
from circform.graphs import complete
from circform.laws import BearingAvoidanceLaw, balanced_d0
from circform.sensing import BearingSensor, DelayedSensor, IdealSensor, TrackingSensor
from circform.sim import random_initial_states, simulate

MODELS = {
    "ideal (reference)": lambda: IdealSensor(),
    "bearing 5deg fov180 drop0.2": lambda: BearingSensor(noise_deg=5, fov_deg=180, dropout=0.2),
    "tracking + EKF": lambda: TrackingSensor(),
    "tracking + EKF, delay 0.3 s": lambda: DelayedSensor(TrackingSensor(), 0.3),
}


def best_time(make, x0, graph, law, t_final, repeat, actuator=None) -> float:
    best = float("inf")
    for _ in range(repeat):
        started = time.perf_counter()
        simulate(
            x0,
            graph=graph,
            law=law,
            v=0.2,
            dt=0.1,
            t_final=t_final,
            integrator="sampled",
            sensor=make(),
            actuator=actuator,
            rng=np.random.default_rng(1),
        )
        best = min(best, time.perf_counter() - started)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 16, 64])
    parser.add_argument("--t-final", type=float, default=200.0)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    graph = complete(5)
    law = BearingAvoidanceLaw(0.2, 0.08, 0.1, balanced_d0(graph, 1.0))
    print(f"load average {os.getloadavg()}; Fig. 8, N = 5, {args.t_final:g} s at 10 Hz")
    print(f"{'model':<30} {'B':>4} {'seconds':>9} {'x ideal':>8}")
    drive = DifferentialDrive(0.21, 0.05, 5.0, 1.5)
    cases = [(name, make, None) for name, make in MODELS.items()]
    cases.append(("ideal + differential drive", MODELS["ideal (reference)"], drive))
    for batch in args.batch:
        x0 = random_initial_states(np.random.default_rng(0), batch, 5, arena=3.0)
        # interleave the cases across repeats so that load changes hit them alike
        best = {name: float("inf") for name, _, _ in cases}
        for _ in range(args.repeat):
            for name, make, actuator in cases:
                sec = best_time(make, x0, graph, law, args.t_final, 1, actuator)
                best[name] = min(best[name], sec)
        ref = best["ideal (reference)"]
        for name, sec in best.items():
            print(f"{name:<30} {batch:>4} {sec:>9.3f} {sec / ref:>8.2f}")


if __name__ == "__main__":
    main()
