"""Cost of the issue-4 sensing models against the ideal sensor, in the same run.

Times `simulate` of Fig. 8 (5 robots, law 21, 10 Hz sampled control) with each sensing model and
prints min / median / max seconds per run over ``--repeat`` runs after one warm-up run of each
model (the models take turns, so that a change of load hits them alike) and the ratio of the
medians to the ideal sensor's (the reference path). The machine may be shared: the load averages
are printed before and after.

    python bench/sensing.py [--batch 1 16 64] [--t-final 200] [--repeat 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from circform.dynamics.actuation import DifferentialDrive
from circform.graphs import complete
from circform.laws import BearingAvoidanceLaw, balanced_d0
from circform.sensing import BearingSensor, DelayedSensor, IdealSensor, TrackingSensor
from circform.sim import random_initial_states, simulate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import load, spread  # noqa: E402

MODELS = {
    "ideal (reference)": lambda: IdealSensor(),
    "bearing 5deg fov180 drop0.2": lambda: BearingSensor(noise_deg=5, fov_deg=180, dropout=0.2),
    "tracking + EKF": lambda: TrackingSensor(),
    "tracking + EKF, delay 0.3 s": lambda: DelayedSensor(TrackingSensor(), 0.3),
}


def run_time(make, x0, graph, law, t_final, actuator=None) -> float:
    """Seconds of one ``simulate`` of Fig. 8 with the sensing model ``make()``."""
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
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 16, 64])
    parser.add_argument("--t-final", type=float, default=200.0)
    parser.add_argument("--repeat", type=int, default=5, help="timed runs per model")
    args = parser.parse_args()
    graph = complete(5)
    law = BearingAvoidanceLaw(0.2, 0.08, 0.1, balanced_d0(graph, 1.0))
    print(f"{load()}; Fig. 8, N = 5, {args.t_final:g} s at 10 Hz, {args.repeat} runs + 1 warm-up")
    print(f"{'model':<30} {'B':>4} {'seconds min / median / max':>28} {'x ideal':>8}")
    drive = DifferentialDrive(0.21, 0.05, 5.0, 1.5)
    cases = [(name, make, None) for name, make in MODELS.items()]
    cases.append(("ideal + differential drive", MODELS["ideal (reference)"], drive))
    for batch in args.batch:
        x0 = random_initial_states(np.random.default_rng(0), batch, 5, arena=3.0)
        for _, make, actuator in cases:  # warm-up: compile, caches
            run_time(make, x0, graph, law, args.t_final, actuator)
        # interleave the cases across repeats so that load changes hit them alike
        samples: dict[str, list[float]] = {name: [] for name, _, _ in cases}
        for _ in range(args.repeat):
            for name, make, actuator in cases:
                samples[name].append(run_time(make, x0, graph, law, args.t_final, actuator))
        ref = statistics.median(samples["ideal (reference)"])
        for name, secs in samples.items():
            ratio = statistics.median(secs) / ref
            print(f"{name:<30} {batch:>4} {spread(secs, '.3f'):>28} {ratio:>8.2f}")
    print(load())


if __name__ == "__main__":
    main()
