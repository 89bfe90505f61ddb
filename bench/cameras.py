"""Throughput of the compiled camera path against today's ideal compiled path, in one run.

    python bench/cameras.py                # B = 10^4 trials of N = 5, 2000 steps (a few minutes)
    python bench/cameras.py --batch 2000   # quicker

Workload (the issue's): B trials of N = 5 robots on the complete graph, law (17) (kappa 0.08,
omega0 = v = 0.2), sampled control at dt = 0.1 s, 2000 steps, |omega| <= 1.5. Cases, each timed
as the median of ``--repeat`` runs after a warm-up run (compilation excluded):

- ``ideal``: the ideal sensor on backend ``numba`` (today's fast path);
- ``camera180``: a 180 deg omni camera facing into the circle, occlusion, pixel quantisation, no
  random draws (the issue's target: >= 25% of ``ideal``);
- ``camera180_noisy``: the same with centroid noise, detection probability and 1 deg noise
  (random numbers drawn by NumPy from the sensor's streams);
- ``pursuit90``: the bearing pursuit law with the 90 deg pinhole of ``fov90.toml``.

Prints one line per case with trials/s (wall) and the ratio to ``ideal``, the same per CPU second
of this process (less sensitive to a shared machine's load), and the load average.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from circform.graphs import complete
from circform.laws import BearingOnlyLaw
from circform.laws.bearing_pursuit import BearingPursuitLaw
from circform.sensing.camera import CameraSensor
from circform.sensing.camera_model import CameraModel
from circform.sim import random_initial_states, simulate

N = 5
STEPS = 2000
DT = 0.1
CLEAN = {"centroid_noise_px": 0.0, "detect_half_px": 0.0}


def cases() -> dict:
    law17 = BearingOnlyLaw(0.2, 0.08)
    omni = {"fov_deg": 180.0, "lens": "omni", "yaw_deg": 90.0}
    return {
        "ideal": (law17, None, "numba"),
        "camera180": (law17, CameraModel(**omni, **CLEAN), "camera"),
        "camera180_noisy": (law17, CameraModel(**omni, noise_deg=1.0), "camera"),
        "pursuit90": (
            BearingPursuitLaw(0.2, 0.5, N, omega_search=1.0),
            CameraModel(fov_deg=90.0, yaw_deg=36.0, noise_deg=1.0),
            "camera",
        ),
    }


def time_case(x0, law, camera, backend) -> tuple[float, float]:
    """``(wall seconds, CPU seconds of this process)`` of one run."""
    started, cpu = time.perf_counter(), time.process_time()
    simulate(
        x0,
        graph=complete(N),
        law=law,
        v=0.2,
        dt=DT,
        t_final=STEPS * DT,
        integrator="sampled",
        control_dt=DT,
        omega_max=1.5,
        sensor=None if camera is None else CameraSensor(camera),
        record_every=STEPS,
        rng=np.random.default_rng(1),
        backend=backend,
    )
    return time.perf_counter() - started, time.process_time() - cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cases", default=",".join(cases()))
    args = ap.parse_args()
    x0 = random_initial_states(np.random.default_rng(0), args.batch, N, arena=3.0)
    table = cases()
    rates, cpu_rates = {}, {}
    for name in args.cases.split(","):
        law, camera, backend = table[name]
        time_case(x0[:64], law, camera, backend)  # compile / load the kernels
        runs = [time_case(x0, law, camera, backend) for _ in range(args.repeat)]
        rates[name] = args.batch / statistics.median(w for w, _ in runs)
        cpu_rates[name] = args.batch / statistics.median(c for _, c in runs)
        ratio = rates[name] / rates["ideal"] if "ideal" in rates else float("nan")
        cpu_ratio = cpu_rates[name] / cpu_rates["ideal"] if "ideal" in rates else float("nan")
        print(
            f"{name:16s} B={args.batch} N={N} steps={STEPS}: {rates[name]:9.0f} trials/s "
            f"({ratio:.0%} of ideal; per CPU second {cpu_rates[name]:.0f}, {cpu_ratio:.0%}) "
            f"wall={[round(w, 2) for w, _ in runs]} load={os.getloadavg()[0]:.1f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
