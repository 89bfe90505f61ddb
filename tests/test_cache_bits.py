"""Same seed, same bits, whatever Numba's disk cache holds and whatever ran before.

A kernel called from another one used to exist twice in a process: its own compiled body and
the copy linked into (and optimised again inside) its caller, under one weak symbol; a call bound
to whichever was loaded first (a fresh compile loads the callee's own body first, a cached caller
brings its copy), and under fast-math the two copies rounded differently (up to 7e-15 in the
positions of a 3000-robot ring). The kernels that other kernels call are now inlined into their
callers (``forceinline``, :data:`circform.fast.trig.INLINED`), so that no call crosses from one
compiled library into another: each entry point's code is fixed when it is compiled and is what
the cache holds.

Four processes must agree to the bit on every compiled path (neighbour table, edge list, tiled
complete graph, SIMD lanes, the parallel driver, the rotating frame; RK4 and sampled; laws 17
and 21; the camera kernels: the noisy 180 deg omni camera with occlusion and law 17, the 90 deg
pinhole with the pursuit law, Kalman association on the ring): one compiling into an empty cache,
one loading that cache, one loading it after calling table, complete-graph, chunk, camera-draw
and serial camera kernels on their own, one running the cases in reverse order.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

CHILD = r"""
import hashlib, json, sys
import numpy as np
import circform
from circform import graphs
from circform.fast import kernels_complete, kernels_sparse, loops
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw
from circform.fast import camera_draws, camera_loop
from circform.laws.bearing_pursuit import BearingPursuitLaw
from circform.rotating import simulate_rotating_frame
from circform.sensing.camera import CameraSensor
from circform.sensing.camera_model import CameraModel

mode = sys.argv[1]
if mode == "preload":  # the kernels' own bodies loaded before any caller's
    n = 4
    z = np.zeros(n)
    py = np.arange(n, dtype=float)
    table = np.array([[1, 3], [2, 0], [3, 1], [0, 2]], dtype=np.int64)
    sums = (np.empty(n), np.empty(n), np.zeros(n, dtype=np.int64))
    kernels_sparse.table_terms(z, py, z, z + 1.0, table, False, 0.0, *sums)
    plan = kernels_complete.TilePlan(n)
    buf, counts = plan.buffers()
    kernels_complete.complete_terms(
        z, py, z, z + 1.0, False, 0.0, plan.size, plan.ti, plan.tj, plan.index, buf, counts,
        *sums,
    )
    kernels_complete.complete_reduce(n, plan.size, plan.index, buf, counts, *sums)
    base = np.arange(1, 33, dtype=np.uint64)  # the camera draws' own bodies
    camera_draws.normal_image(base, np.zeros((3, 3, 32)), np.zeros((3, 3, 32)))
    camera_draws.uniform_image(base, 0, np.zeros((3, 3, 32)))
    camera_draws.bases_lanes(np.uint64(5), 0, np.arange(32), np.zeros(32, dtype=np.uint64))

rng = np.random.default_rng(7)
edges = sorted({(min(i, j), max(i, j)) for i in range(40) for j in rng.choice(40, 3) if i != j})
cases = []
for law in (BearingOnlyLaw(0.2, 0.1), BearingAvoidanceLaw(0.2, 0.1, 0.05, 1.0)):
    for graph, batch in (
        (graphs.ring(40), 1), (graphs.from_edges(40, edges), 1), (graphs.complete(40), 1),
        (graphs.complete(5), 3),
    ):
        for integrator in ("rk4", "sampled"):
            cases.append((law, graph, batch, integrator, 5.0))
cases.append((BearingOnlyLaw(0.2, 0.1), graphs.complete(600), 1, "rk4", 1.0))  # parallel driver
cases.append((BearingAvoidanceLaw(0.2, 0.1, 0.05, 1.0), graphs.complete(600), 1, "sampled", 1.0))
omni = {"fov_deg": 180.0, "lens": "omni", "yaw_deg": 90.0, "noise_deg": 1.0}
cameras = [  # law, sensor, graph: the issue's noisy camera with occlusion, pursuit, association
    (BearingOnlyLaw(0.2, 0.08), lambda: CameraSensor(CameraModel(**omni)), graphs.complete(5)),
    (BearingPursuitLaw(0.2, 0.5, 5, omega_search=1.0),
     lambda: CameraSensor(CameraModel(fov_deg=90.0, yaw_deg=36.0, noise_deg=1.0)),
     graphs.complete(5)),
    (BearingOnlyLaw(0.2, 0.08),
     lambda: CameraSensor(CameraModel(**omni), identity="associate", speed_mps=0.2),
     graphs.ring(5)),
]


def camera_run(law, sensor, graph):
    x0 = circform.random_initial_states(np.random.default_rng(4), 40, 5, arena=3.0)
    tr = circform.simulate(x0, law=law, graph=graph, v=0.2, dt=0.1, t_final=20.0,
                           integrator="sampled", control_dt=0.1, omega_max=1.5, sensor=sensor(),
                           rng=np.random.default_rng(2), backend="camera")
    return tr


if mode == "preload":  # the serial camera kernel's own body (a forked worker's path) first
    allowed = camera_loop.threads_allowed
    camera_loop.threads_allowed = lambda: False
    camera_run(*cameras[0])
    camera_loop.threads_allowed = allowed
if mode == "reversed":
    cases.reverse()
    cameras.reverse()


def digest(*arrays):
    return hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)).hexdigest()


digests = {}
for law, graph, batch, integrator, t_final in cases:
    n = graph.n
    x0 = circform.random_initial_states(np.random.default_rng(3), batch, n, arena=3.0 * n**0.5)
    tr = circform.simulate(x0, law=law, graph=graph, v=0.2, dt=0.1, t_final=t_final,
                           integrator=integrator, backend="numba")
    key = f"{type(law).__name__} {graph.kind} {n}x{batch} {integrator}"
    digests[key] = digest(tr.x, tr.omega)
for graph in (graphs.ring(40), graphs.complete(40)):
    psi0 = np.random.default_rng(5).uniform(-np.pi, np.pi, (2, graph.n))
    run = simulate_rotating_frame(psi0, graph=graph, kappa=0.3, dt=0.05, t_final=5.0,
                                  backend="numba")
    digests[f"rotating {graph.kind} {graph.n}"] = digest(run.psi, run.u)
for law, sensor, graph in cameras:
    tr = camera_run(law, sensor, graph)
    digests[f"camera {type(law).__name__} {graph.kind} {sensor().identity}"] = digest(
        tr.x, tr.omega, tr.n_visible, tr.seen
    )
stats = loops.run_chunks.stats
print(json.dumps({"digests": digests, "hits": sum(stats.cache_hits.values()),
                  "misses": sum(stats.cache_misses.values())}))
"""


def _run(mode: str, cache_dir) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir)}
    env.pop("NUMBA_DISABLE_JIT", None)
    done = subprocess.run(
        [sys.executable, "-c", CHILD, mode],
        env=env,
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_same_seed_same_bits_with_a_cold_a_warm_and_a_preloaded_cache(tmp_path):
    cache = tmp_path / "numba-cache"
    cold = _run("plain", cache)
    assert cold["misses"] > 0 and cold["hits"] == 0, cold  # compiled fresh
    assert any(cache.rglob("*.nbi")), "the cold process wrote no cache"
    warm = _run("plain", cache)
    assert warm["hits"] > 0 and warm["misses"] == 0, warm  # loaded from the disk cache
    preloaded = _run("preload", cache)
    backwards = _run("reversed", cache)
    assert len(cold["digests"]) == 23
    apart = [
        f"{key}: {mode} differs from cold"
        for mode, run in (("warm", warm), ("preloaded", preloaded), ("reversed", backwards))
        for key, digest in cold["digests"].items()
        if run["digests"][key] != digest
    ]
    assert not apart, apart
