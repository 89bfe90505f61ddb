"""Speed of camera association, compiled against the reference, in the same run.

    python bench/association_speed.py                 # N = 5 and 10, both associators
    python bench/association_speed.py --robots 10 --trials 32 --rounds 3

The ring of N robots, law (17), an omnidirectional 360 deg camera with the default pixel model
(0.5 px centroid and width noise, 1 px quantum, detection probability), 1 deg extra bearing
noise, occlusion by 0.15 m bodies and false detections (``false_rate`` 0.3, at most 2 per
image); ``identity = "associate"`` with the Kalman (joint assignment: permutations for up to 7
detection columns, shortest augmenting paths beyond, i.e. at N = 10) or the greedy associator.
B random starts, 300 control steps of 0.1 s. Each round runs the reference (``backend =
"numpy"``) and the compiled path (``backend = "camera"``, after one warm-up run that compiles it)
on the same problem, and checks they agree; the figure is trial-steps per second, the median
over rounds, by the wall clock and per CPU second of the process (all its threads), with the
machine's load average, which on the shared 2-core machine decides the wall clock. Writes
``bench/results/association_speed.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from circform.graphs import ring
from circform.laws import BearingOnlyLaw
from circform.sensing.camera import CameraSensor
from circform.sensing.camera_model import CameraModel
from circform.sim import random_initial_states, simulate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import load, load_average, spread  # noqa: E402

STEPS = 300


def _run(backend: str, x0: np.ndarray, association: str) -> tuple[float, float, np.ndarray]:
    """Wall and CPU seconds (every thread of the process) of one run, and its poses."""
    n = x0.shape[1]
    cam = CameraModel(fov_deg=360.0, lens="omni", noise_deg=1.0, false_rate=0.3, max_false=2)
    sensor = CameraSensor(cam, identity="associate", association=association, speed_mps=0.2)
    started, cpu = time.perf_counter(), time.process_time()
    traj = simulate(
        x0, graph=ring(n), law=BearingOnlyLaw(0.2, 0.08), v=0.2, dt=0.1, t_final=STEPS * 0.1,
        integrator="sampled", control_dt=0.1, omega_max=1.5, sensor=sensor, record_every=10,
        rng=np.random.default_rng(1), backend=backend,
    )  # fmt: skip
    return time.perf_counter() - started, time.process_time() - cpu, traj.x


def measure(n: int, association: str, trials: int, rounds: int) -> dict:
    arena = 3.0 * np.sqrt(n / 5.0)
    x0 = random_initial_states(np.random.default_rng(n), trials, n, arena=arena, min_separation=0.4)
    _run("camera", x0[:1], association)  # compile (or load the cache)
    ref_s, fast_s, ref_cpu, fast_cpu, loads, worst = [], [], [], [], [], 0.0
    for _ in range(rounds):
        loads.append(load_average()[0])
        t_ref, c_ref, x_ref = _run("numpy", x0, association)
        t_fast, c_fast, x_fast = _run("camera", x0, association)
        ref_s.append(t_ref)
        fast_s.append(t_fast)
        ref_cpu.append(c_ref)
        fast_cpu.append(c_fast)
        worst = max(worst, float(np.abs(x_fast - x_ref).max()))
    work = trials * STEPS
    ref_rate = work / float(np.median(ref_s))
    fast_rate = work / float(np.median(fast_s))
    return {
        "robots": n,
        "association": association,
        "trials": trials,
        "steps": STEPS,
        "rounds": rounds,
        "reference_trial_steps_per_s": ref_rate,
        "compiled_trial_steps_per_s": fast_rate,
        "speedup": fast_rate / ref_rate,
        "reference_trial_steps_per_cpu_s": work / float(np.median(ref_cpu)),
        "compiled_trial_steps_per_cpu_s": work / float(np.median(fast_cpu)),
        "reference_trial_steps_per_s_min_median_max": spread([work / t for t in ref_s]),
        "compiled_trial_steps_per_s_min_median_max": spread([work / t for t in fast_s]),
        "reference_s": ref_s,
        "compiled_s": fast_s,
        "reference_cpu_s": ref_cpu,
        "compiled_cpu_s": fast_cpu,
        "load_1min": loads,
        "max_abs_dx_compiled_vs_reference": worst,
        "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[5, 10])
    ap.add_argument("--association", nargs="+", default=["kalman", "greedy"])
    ap.add_argument("--trials", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default="bench/results/association_speed.json")
    args = ap.parse_args()
    print(load(), flush=True)
    rows = []
    for n in args.robots:
        for association in args.association:
            row = measure(n, association, args.trials, args.rounds)
            rows.append(row)
            print(
                f"N={n:2d} {association:6s} B={row['trials']}: reference "
                f"{row['reference_trial_steps_per_s']:,.0f} trial-steps/s, compiled "
                f"{row['compiled_trial_steps_per_s']:,.0f} ({row['speedup']:.0f}x; min/median/max "
                f"{row['reference_trial_steps_per_s_min_median_max']} and "
                f"{row['compiled_trial_steps_per_s_min_median_max']}; per CPU second "
                f"{row['reference_trial_steps_per_cpu_s']:,.0f} and "
                f"{row['compiled_trial_steps_per_cpu_s']:,.0f}), load "
                f"{min(row['load_1min']):.1f}-{max(row['load_1min']):.1f}, max |dx| "
                f"{row['max_abs_dx_compiled_vs_reference']:.1e} m",
                flush=True,
            )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows}, indent=1))


if __name__ == "__main__":
    main()
