"""Compiled path: vectorised trig, the rotating-frame twin, O(N) memory on rings, disk cache."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from numba import njit

from circform import graphs
from circform.angles import wrap
from circform.fast.trig import sincos_array, wrap_angle
from circform.rotating import simulate_rotating_frame


def test_sincos_matches_numpy_to_an_ulp_everywhere():
    rng = np.random.default_rng(0)
    x = np.concatenate(
        [
            rng.uniform(-7, 7, 100_000),
            rng.uniform(-1e5, 1e5, 1000),
            [0.0, -0.0, np.pi, -np.pi, np.pi / 2, 1e-300, 99_999.9, 1e5, -3e7, 1e300],
        ]
    )
    s, c = np.empty_like(x), np.empty_like(x)
    sincos_array(x, s, c)
    bound = 4.5e-16 * np.maximum(1.0, np.abs(x) / 1e3)  # libm beyond 1e5; reduction error below
    assert np.all(np.abs(s - np.sin(x)) <= bound) and np.all(np.abs(c - np.cos(x)) <= bound)
    bad = np.array([np.inf, -np.inf, np.nan])
    s, c = np.empty(3), np.empty(3)
    sincos_array(bad, s, c)
    assert np.isnan(s).all() and np.isnan(c).all()  # non-finite in, NaN out, as NumPy


@njit
def _wrap_all(a):
    out = np.empty_like(a)
    for i in range(a.shape[0]):
        out[i] = wrap_angle(a[i])
    return out


def test_wrap_angle_is_numpys_wrap_bit_for_bit_near_the_circle():
    rng = np.random.default_rng(1)
    a = np.concatenate(
        [rng.uniform(-3 * np.pi, 3 * np.pi, 100_000), [np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 0.0]]
    )
    np.testing.assert_array_equal(_wrap_all(a), wrap(a))
    far = rng.uniform(-1e4, 1e4, 10_000)
    np.testing.assert_allclose(_wrap_all(far), wrap(far), rtol=0, atol=1e-11)
    assert _wrap_all(np.array([-np.pi]))[0] == np.pi


@pytest.mark.parametrize(
    "graph", [graphs.complete(6), graphs.ring(6), graphs.from_edges(6, [[0, 1], [1, 2], [0, 4]])]
)
def test_rotating_frame_fast_equals_reference(graph):
    """Eq. (3) on phases: one step from random phases and a short horizon, B = 1 and B = 4."""
    rng = np.random.default_rng(3)
    for batch, t_final in ((4, 0.1), (1, 3.0)):
        psi0 = rng.uniform(-np.pi, np.pi, (batch, graph.n))
        kw = dict(graph=graph, kappa=0.5, dt=0.1, t_final=t_final)
        fast = simulate_rotating_frame(psi0, backend="numba", **kw)
        ref = simulate_rotating_frame(psi0, backend="numpy", **kw)
        np.testing.assert_array_equal(fast.t, ref.t)
        np.testing.assert_allclose(wrap(fast.psi - ref.psi), 0.0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.u, ref.u, rtol=0, atol=1e-12)


def test_rotating_frame_coincident_phases_contribute_nothing_in_both_paths():
    psi0 = np.array([[0.3, 0.3, 2.0, -2.0]])  # robots 0 and 1 at the same z
    kw = dict(graph=graphs.complete(4), kappa=1.0, dt=0.05, t_final=0.5)
    fast = simulate_rotating_frame(psi0, backend="numba", **kw)
    ref = simulate_rotating_frame(psi0, backend="numpy", **kw)
    np.testing.assert_allclose(fast.u, ref.u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(wrap(fast.psi - ref.psi), 0.0, rtol=0, atol=1e-12)
    assert np.all(fast.psi[0, :, 0] == fast.psi[0, :, 1])  # same input: they stay together
    assert np.all(np.isfinite(fast.u))


def _run_child(code: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_ring_of_100k_robots_never_allocates_n_by_n():
    """Peak RSS of stepping a 10^5 ring stays O(N): an N x N float64 array would be 80 GB, an
    N x N bool 10 GB. The process's high-water mark is reset after the warm-up (Linux
    ``clear_refs``), so the rise measured is this run's own: records (2 samples) plus O(N) work
    arrays, well below 100 MB (~1 kB per robot)."""
    result = _run_child(
        r"""
        import json, re
        import numpy as np
        import circform as cf
        def status(key):  # bytes
            return int(re.search(key + r":\s+(\d+) kB", open("/proc/self/status").read())[1]) * 1024
        def ring_run(n, integrator):
            phase = np.linspace(0, 2 * np.pi, n, endpoint=False)
            r = n / (2 * np.pi)
            x0 = np.stack([r * np.cos(phase), r * np.sin(phase), phase + np.pi / 2], -1)
            return cf.simulate(x0, graph=cf.ring(n), law=cf.BearingAvoidanceLaw(1.0, 0.1, 0.1, 1.0),
                               v=1.0, dt=0.01, t_final=0.03, integrator=integrator, record_every=3)
        for integrator in ("rk4", "sampled"):
            ring_run(1000, integrator)  # compile / load the cache, warm the allocator
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")  # reset the high-water mark: measure this run's peak only
        base = status("VmRSS")
        runs = [ring_run(100_000, integrator) for integrator in ("rk4", "sampled")]
        print(json.dumps({"rise": status("VmHWM") - base, "n_visible": int(runs[0].n_visible.min()),
                          "finite": bool(all(np.isfinite(t.x).all() for t in runs))}))
        """
    )
    assert result["n_visible"] == 2 and result["finite"]
    assert result["rise"] < 100e6, result


def test_second_process_loads_kernels_from_the_disk_cache():
    """Kernels are cached next to their modules: a fresh process compiles nothing."""
    code = """
        import json
        import numpy as np
        import circform as cf
        from circform.fast import loops
        x0 = cf.random_initial_states(np.random.default_rng(0), 3, 5, arena=3.0)
        cf.simulate(x0, graph=cf.complete(5), law=cf.BearingOnlyLaw(0.3, 0.1), v=0.3, dt=0.1,
                    t_final=0.5)
        stats = loops.run_chunks.stats
        print(json.dumps({"hits": sum(stats.cache_hits.values()),
                          "misses": sum(stats.cache_misses.values())}))
        """
    _run_child(code)  # fills the cache if this is the first run on this machine
    second = _run_child(code)
    assert second["hits"] >= 1 and second["misses"] == 0, second


def _forked_run(queue):
    queue.put(_small_run().x)


def _small_run():
    import circform as cf

    x0 = cf.random_initial_states(np.random.default_rng(4), 40, 5, arena=3.0)
    return cf.simulate(x0, graph=cf.complete(5), law=cf.BearingOnlyLaw(0.3, 0.1), v=0.3, dt=0.1,
                       t_final=2.0)  # fmt: skip


def test_forked_worker_runs_serially_with_the_same_numbers():
    """A process-pool worker forked after the parent used the thread pool must not launch
    threads (Numba's pool does not survive fork); it runs the same kernel serially."""
    import multiprocessing

    here = _small_run()  # the parent runs parallel kernels first
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_forked_run, args=(queue,))
    child.start()
    there = queue.get(timeout=120)
    child.join(timeout=60)
    assert child.exitcode == 0
    np.testing.assert_allclose(there, here.x, rtol=0, atol=1e-13)
