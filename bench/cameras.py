"""Throughput of the compiled camera path against today's ideal compiled path, in one run.

    python bench/cameras.py                # B = 10^4 trials of N = 5, 2000 steps (a few minutes)
    python bench/cameras.py --batch 2000   # quicker

Workload (the issue's): B trials of N = 5 robots on the complete graph, law (17) (kappa 0.08,
omega0 = v = 0.2), sampled control at dt = 0.1 s, 2000 steps, |omega| <= 1.5. Cases:

- ``ideal``: the ideal sensor on backend ``numba`` (today's fast path);
- ``camera180``: a 180 deg omni camera facing into the circle, occlusion, pixel quantisation, no
  random draws (the issue's target: >= 25% of ``ideal``);
- ``camera180_noisy``: **the issue's case**, the realistic camera: ``CameraModel``'s defaults
  (0.5 px centroid noise, whole-pixel quantisation, the detection probability falling with the
  marker's size, half at 1 px, slope 0.25 px) with occlusion and the 180 deg lens, plus 1 deg
  bearing noise (counter-based random draws hashed in the kernel,
  :mod:`circform.fast.camera_draws`; the issue asks >= 25% of ``ideal`` for every camera model);
- ``pursuit90``: the bearing pursuit law with the 90 deg pinhole of ``fov90.toml`` (noisy);
- ``markers180``: ``camera180_noisy`` with colour-coded marker IDs (2% misreads) and false
  detections (0.5 per image, at most 2);
- ``avoid90``: ``examples/cameras/fov90_avoid.toml`` (pursuit with avoidance, monocular ranges);
- ``associate180`` / ``identified180``: law (17) on the ring with the noisy 180 deg camera,
  identities by Kalman association / the true ones (what association costs).

Each case runs ``--warmup`` untimed runs (compilation, cache loads), then ``--repeat`` timed
rounds in which every case runs once in turn (so that a change of the machine's load hits all
cases alike). One line per case: trials/s min / median / max over the rounds (wall clock), the
ratio of medians to ``ideal``, the same per CPU second of this process (less sensitive to a shared
machine's load) and the load averages before and after (``bench/timing.py``). A last line
gives the verdict for the issue's case (``ISSUE_CASE``): met or not, by either measure.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import Timing, load, load_average, spread  # noqa: E402

from circform.graphs import complete, ring  # noqa: E402
from circform.laws import BearingOnlyLaw  # noqa: E402
from circform.laws.bearing_pursuit import BearingPursuitLaw  # noqa: E402
from circform.laws.pursuit_avoidance import PursuitAvoidanceLaw  # noqa: E402
from circform.sensing.camera import CameraSensor  # noqa: E402
from circform.sensing.camera_model import CameraModel  # noqa: E402
from circform.sim import random_initial_states, simulate  # noqa: E402

N = 5
STEPS = 2000
DT = 0.1
CLEAN = {"centroid_noise_px": 0.0, "detect_half_px": 0.0}
ISSUE_CASE = "camera180_noisy"
TARGET = 0.25
"""The issue's target: the realistic camera at >= 25% of the ideal path's throughput."""


def cases() -> dict:
    """``name: (law, sensor, backend[, graph])`` (default graph: complete)."""
    law17 = BearingOnlyLaw(0.2, 0.08)
    omni = {"fov_deg": 180.0, "lens": "omni", "yaw_deg": 90.0}
    false = {"false_rate": 0.5, "max_false": 2}
    return {
        "ideal": (law17, None, "numba"),
        "camera180": (law17, CameraSensor(CameraModel(**omni, **CLEAN)), "camera"),
        "camera180_noisy": (law17, CameraSensor(CameraModel(**omni, noise_deg=1.0)), "camera"),
        "pursuit90": (
            BearingPursuitLaw(0.2, 0.5, N, omega_search=1.0),
            CameraSensor(CameraModel(fov_deg=90.0, yaw_deg=36.0, noise_deg=1.0)),
            "camera",
        ),
        "markers180": (
            law17,
            CameraSensor(
                CameraModel(**omni, noise_deg=1.0, **false), identity="marker", misid_rate=0.02
            ),
            "camera",
        ),
        # examples/cameras/fov90_avoid.toml: pursuit with avoidance from monocular ranges
        "avoid90": (
            PursuitAvoidanceLaw(0.2, 0.5, N, safety_m=0.85, kappa_c=10.0, omega_search=1.0),
            CameraSensor(CameraModel(fov_deg=90.0, yaw_deg=54.0, noise_deg=1.0)),
            "camera",
        ),
        # the ring: Kalman association (tracks, joint assignment, held matches) vs true identities
        "associate180": (
            law17,
            CameraSensor(CameraModel(**omni, noise_deg=1.0), identity="associate", speed_mps=0.2),
            "camera",
            ring(N),
        ),
        "identified180": (
            law17,
            CameraSensor(CameraModel(**omni, noise_deg=1.0), identity="identified"),
            "camera",
            ring(N),
        ),
    }


def time_case(x0, law, sensor, backend, graph=None) -> tuple[float, float]:
    """``(wall seconds, CPU seconds of this process)`` of one run."""
    started, cpu = time.perf_counter(), time.process_time()
    simulate(
        x0,
        graph=complete(N) if graph is None else graph,
        law=law,
        v=0.2,
        dt=DT,
        t_final=STEPS * DT,
        integrator="sampled",
        control_dt=DT,
        omega_max=1.5,
        sensor=sensor,
        record_every=STEPS,
        rng=np.random.default_rng(1),
        backend=backend,
    )
    return time.perf_counter() - started, time.process_time() - cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--cases", default=",".join(cases()))
    args = ap.parse_args()
    x0 = random_initial_states(np.random.default_rng(0), args.batch, N, arena=3.0)
    table = cases()
    names = args.cases.split(",")
    unknown = sorted(set(names) - set(table))
    if unknown:
        ap.error(f"--cases: unknown {', '.join(unknown)}; allowed: {', '.join(table)}")
    if "ideal" not in names:
        names.insert(0, "ideal")
    print(f"B={args.batch} N={N} steps={STEPS}; {load()}", flush=True)
    for name in names:
        for _ in range(args.warmup):
            time_case(x0[:64], *table[name])  # compile / load the kernels
    walls: dict[str, list[float]] = {name: [] for name in names}
    cpus: dict[str, list[float]] = {name: [] for name in names}
    loads = {name: [] for name in names}
    for _ in range(args.repeat):
        for name in names:
            loads[name].append(load_average()[0])
            wall, cpu = time_case(x0, *table[name])
            walls[name].append(wall)
            cpus[name].append(cpu)
            loads[name].append(load_average()[0])
    ideal_rate = args.batch / statistics.median(walls["ideal"])
    ideal_cpu = args.batch / statistics.median(cpus["ideal"])
    ratios = {}
    for name in names:
        timing = Timing(tuple(walls[name]), args.warmup, loads[name][0], loads[name][-1])
        rate = args.batch / timing.median
        cpu_rate = args.batch / statistics.median(cpus[name])
        rates = [args.batch / w for w in walls[name]]
        ratios[name] = (rate / ideal_rate, cpu_rate / ideal_cpu)
        print(
            f"{name:16s} trials/s min/median/max {spread(rates, '.0f')} "
            f"({rate / ideal_rate:.1%} of ideal); per CPU second {cpu_rate:.0f} "
            f"({cpu_rate / ideal_cpu:.1%}); wall {timing.describe()}",
            flush=True,
        )
    if ISSUE_CASE in ratios:
        wall, cpu = ratios[ISSUE_CASE]
        verdict = "met" if min(wall, cpu) >= TARGET else "NOT met"
        print(
            f"issue's case {ISSUE_CASE}: {wall:.1%} of ideal by the wall clock, {cpu:.1%} per "
            f"CPU second; target {TARGET:.0%}: {verdict}",
            flush=True,
        )
    print(f"done; {load()}", flush=True)


if __name__ == "__main__":
    main()
