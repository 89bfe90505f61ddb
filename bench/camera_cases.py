"""The compiled camera path's later cases against the reference loop, in one run; span costs.

    python bench/camera_cases.py                 # each case compiled vs reference (minutes)
    python bench/camera_cases.py --spans         # the cost weights of a CLI run's spans

Cases (N = 5, sampled control at dt = 0.1 s, ``--steps`` steps, |omega| <= 1.5):

- ``avoid270_arc``: ``examples/cameras/fov270_avoid.toml`` (pursuit with avoidance, the bearing
  error on the arc from the cut, 270 deg omni camera, occlusion, centroid, width and 1 deg
  noise, monocular ranges);
- ``pursuit270_arc``: the bearing pursuit law with ``error = "arc"`` on the same camera;
- ``markers_ring17``: law (17) on the ring with colour-coded marker IDs (2% misreads), false
  detections (0.5 per image, at most 2) and the noisy 180 deg omni camera;
- ``markers_ring21``: law (21) likewise (monocular ranges).

Each runs ``--warmup`` untimed runs, then ``--repeat`` rounds in which every case runs once on
each backend in turn: ``camera`` on ``--batch`` trials, the reference (``numpy``) on
``--ref-batch`` (it is slow). One line per case and backend: trials/s min / median / max over the
rounds (wall clock), per CPU second of this process, and the compiled/reference ratio of the
medians, with the load before and after (``bench/timing.py``).

``--spans``: the CPU cost of a camera pair in ideal-kernel pair evaluations (the unit of
``circform.fast.backend.STOP_SPAN_PAIRS``, which ``circform.fast.camera_loop.CAMERA_PAIR_COST``
and its occlusion and association weights convert into), for the noiseless and noisy 180 deg
camera with and without occlusion and with Kalman association; then a CLI run (inside
``circform.stop.handling``, in spans) against a library call (one kernel call) of B = 10^4
trials: spans, CPU ms per span, and what the spans cost.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import load, load_average, spread  # noqa: E402

from circform import stop  # noqa: E402
from circform.fast import camera_loop  # noqa: E402
from circform.graphs import complete, ring  # noqa: E402
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw, balanced_d0  # noqa: E402
from circform.laws.bearing_pursuit import BearingPursuitLaw  # noqa: E402
from circform.laws.pursuit_avoidance import PursuitAvoidanceLaw  # noqa: E402
from circform.sensing.camera import CameraSensor  # noqa: E402
from circform.sensing.camera_model import CameraModel  # noqa: E402
from circform.sim import random_initial_states, simulate  # noqa: E402

N = 5
DT = 0.1
OMNI180 = {"fov_deg": 180.0, "lens": "omni", "yaw_deg": 90.0}
FALSE = {"false_rate": 0.5, "max_false": 2}
# examples/cameras/fov270_avoid.toml's camera
OMNI270 = CameraModel(
    fov_deg=270.0, lens="omni", yaw_deg=99.0, resolution_px=640, body_radius_m=0.15,
    marker_diameter_m=0.05, centroid_noise_px=0.5, width_noise_px=0.5, noise_deg=1.0,
)  # fmt: skip


def cases() -> dict:
    """``name: (law, sensor factory, graph)``."""
    markers = CameraModel(**OMNI180, noise_deg=1.0, **FALSE)
    return {
        "avoid270_arc": (
            PursuitAvoidanceLaw(
                0.2, 0.5, N, safety_m=0.85, kappa_c=10.0, omega_search=1.0, error="arc"
            ),
            lambda: CameraSensor(OMNI270),
            complete(N),
        ),
        "pursuit270_arc": (
            BearingPursuitLaw(0.2, 0.5, N, omega_search=1.0, error="arc"),
            lambda: CameraSensor(OMNI270),
            complete(N),
        ),
        "markers_ring17": (
            BearingOnlyLaw(0.2, 0.08),
            lambda: CameraSensor(markers, identity="marker", misid_rate=0.02),
            ring(N),
        ),
        "markers_ring21": (
            BearingAvoidanceLaw(0.2, 0.08, 0.1, balanced_d0(ring(N), 1.0)),
            lambda: CameraSensor(markers, identity="marker", misid_rate=0.02),
            ring(N),
        ),
    }


def time_run(x0, law, sensor, graph, backend, steps) -> tuple[float, float]:
    """``(wall seconds, CPU seconds of this process)`` of one run."""
    started, cpu = time.perf_counter(), time.process_time()
    simulate(
        x0, graph=graph, law=law, v=0.2, dt=DT, t_final=steps * DT, integrator="sampled",
        control_dt=DT, omega_max=1.5, sensor=sensor, record_every=steps,
        rng=np.random.default_rng(1), backend=backend,
    )  # fmt: skip
    return time.perf_counter() - started, time.process_time() - cpu


def compare(args) -> None:
    x0 = random_initial_states(np.random.default_rng(0), args.batch, N, arena=3.0)
    batches = {"camera": args.batch, "numpy": args.ref_batch}
    table = {name: c for name, c in cases().items() if name in args.cases.split(",")}
    print(f"B={args.batch} (reference {args.ref_batch}) N={N} steps={args.steps}; {load()}")
    for law, sensor, graph in table.values():
        for _ in range(args.warmup):
            time_run(x0[:64], law, sensor(), graph, "camera", 20)  # compile / load the kernels
    walls = {(name, be): [] for name in table for be in batches}
    cpus = {(name, be): [] for name in table for be in batches}
    loads = {key: [] for key in walls}
    for _ in range(args.repeat):
        for name, (law, sensor, graph) in table.items():
            for be, batch in batches.items():
                loads[name, be].append(load_average()[0])
                wall, cpu = time_run(x0[:batch], law, sensor(), graph, be, args.steps)
                walls[name, be].append(wall)
                cpus[name, be].append(cpu)
                loads[name, be].append(load_average()[0])
    for name in table:
        rates = {}
        for be, batch in batches.items():
            wall = [batch / w for w in walls[name, be]]
            cpu = batch / statistics.median(cpus[name, be])
            rates[be] = (statistics.median(wall), cpu)
            print(
                f"{name:15s} {be:6s} trials/s min/median/max {spread(wall, '.0f')}; per CPU "
                f"second {cpu:.0f}; load {loads[name, be][0]:.2f}->{loads[name, be][-1]:.2f}",
                flush=True,
            )
        wall_ratio = rates["camera"][0] / rates["numpy"][0]
        cpu_ratio = rates["camera"][1] / rates["numpy"][1]
        print(f"{name:15s} compiled/reference: {wall_ratio:.0f}x wall, {cpu_ratio:.0f}x CPU")
    print(f"done; {load()}", flush=True)


def spans(args) -> None:
    steps, batch = 300, 2048
    x0 = random_initial_states(np.random.default_rng(0), args.batch, N, arena=3.0)
    law = BearingOnlyLaw(0.2, 0.08)
    print(f"pair costs: B={batch} N={N} steps={steps}; {load()}", flush=True)
    time_run(x0[:32], law, None, complete(N), "numba", 20)
    ideal = statistics.median(
        time_run(x0[:batch], law, None, complete(N), "numba", steps)[1] for _ in range(3)
    )
    per_pair = ideal / (batch * steps * N * (N - 1))
    print(f"ideal: {per_pair * 1e9:.2f} CPU ns per pair")
    variants = {
        "noiseless, no occlusion": (dict(occlusion=False, centroid_noise_px=0.0,
                                         detect_half_px=0.0), "anonymous", complete(N)),
        "noiseless, occlusion": (dict(centroid_noise_px=0.0, detect_half_px=0.0), "anonymous",
                                 complete(N)),
        "noisy, no occlusion": (dict(occlusion=False, noise_deg=1.0), "anonymous", complete(N)),
        "noisy, occlusion": (dict(noise_deg=1.0), "anonymous", complete(N)),
        "noisy, occlusion, Kalman association (ring)": (dict(noise_deg=1.0), "associate", ring(N)),
    }  # fmt: skip
    for name, (cam, identity, graph) in variants.items():

        def sensor(cam=cam, identity=identity):
            kw = {"speed_mps": 0.2} if identity == "associate" else {}
            return CameraSensor(CameraModel(**OMNI180, **cam), identity=identity, **kw)

        time_run(x0[:32], law, sensor(), graph, "camera", 20)
        cpu = statistics.median(
            time_run(x0[:batch], law, sensor(), graph, "camera", steps)[1] for _ in range(3)
        )
        units = cpu / (batch * steps * N * (N - 1)) / per_pair
        print(f"{name:44s} {units:6.2f} ideal pairs per camera pair")
    sensor = CameraSensor(CameraModel(**OMNI180, noise_deg=1.0))
    count: list[int] = []
    span = camera_loop._camera_span

    def counted(*a):
        count.append(1)
        span(*a)

    print(f"CLI spans: B={args.batch} N={N} steps={args.steps}; {load()}", flush=True)
    for label in ("library call", "CLI run", "library call", "CLI run"):
        count.clear()
        camera_loop._camera_span = counted
        try:
            if label == "CLI run":
                with stop.handling():
                    wall, cpu = time_run(x0, law, sensor, complete(N), "camera", args.steps)
            else:
                wall, cpu = time_run(x0, law, sensor, complete(N), "camera", args.steps)
        finally:
            camera_loop._camera_span = span
        print(
            f"{label:12s} {len(count):4d} kernel calls, wall {wall:.2f} s, CPU {cpu:.2f} s, "
            f"{1e3 * cpu / len(count):.1f} CPU ms per call; {load()}",
            flush=True,
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=10_000)
    ap.add_argument("--ref-batch", type=int, default=500)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--cases", default=",".join(cases()))
    ap.add_argument("--spans", action="store_true", help="the span cost weights instead")
    args = ap.parse_args()
    if args.spans:
        spans(args)
    else:
        compare(args)


if __name__ == "__main__":
    main()
