"""Benchmarks of the compiled path against the NumPy reference path and plain Python, one run.

    python bench/run.py            # full table (several minutes), plus docs/scaling.png
    python bench/run.py --quick    # under a minute; last line is the summary below

Workloads (law (17) unless said, v = 1 m/s, omega0 = 1 rad/s, kappa = 0.1, dt = 0.01 s, float64):

- W1: one swarm of N robots on the complete graph, RK4 (4 law evaluations per step). Figure:
  ordered-pair bearing terms per second, ``4 N (N - 1) steps / time``.
- W2: B independent trials of N = 5 robots on the complete graph, 2000 steps each. Figure:
  trials per second. Both integrators; the summary line uses the sampled one (ZOH + exact arc,
  the robots' own control scheme) and the table shows RK4 beside it.
- ring: a ring of N = 1,000,000 robots, robot-steps per second, both integrators.
- avoidance: W1 at N = 4000 and W2 at B = 10,000 with law (21), ratio to law (17).

Each figure times the stepping of an already validated problem (``circform.sim.make_problem``:
the O(N log N) coincidence check of the initial state is not stepping), median of ``--repeat``
runs. The reference and plain-Python figures use fewer steps where a full run would take minutes
(the cost per step is constant); the table says how many. Every timing line carries the load
average of the machine (its cores may be shared). The last line reads::

    W1_pairs_per_s=<x> W2_trials_per_s=<y> speedup_W1=<a> speedup_W2=<b>

with W1 at N = 4000 and W2 at B = 10,000 (sampled), speedups against the NumPy reference path.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from plain_python import run_plain  # noqa: E402

import circform as cf  # noqa: E402
from circform.fast import backend as fast  # noqa: E402
from circform.sim import make_problem, run_numpy  # noqa: E402

OMEGA0, KAPPA, V, DT = 1.0, 0.1, 1.0, 0.01
LAW17 = cf.BearingOnlyLaw(OMEGA0, KAPPA)
LAW21 = cf.BearingAvoidanceLaw(OMEGA0, KAPPA, 0.05, 1.0)


def load() -> str:
    return f"load {os.getloadavg()[0]:.2f}"


def problem(x0, graph, law, steps, integrator="rk4"):
    return make_problem(
        x0, graph=graph, law=law, v=V, dt=DT, t_final=steps * DT, integrator=integrator,
        control_dt=None, omega_max=np.inf, actuator=None, sensor=None,
        record_every=max(1, steps), rng=None, progress=False, config=None,
    )  # fmt: skip


def median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def swarm(n: int, rng: np.random.Generator, batch: int = 1) -> np.ndarray:
    """Random poses at density ~1 robot per square metre (no coincident pair)."""
    return cf.random_initial_states(rng, batch, n, arena=max(3.0, float(np.sqrt(n))))


def ring_states(n: int, rng: np.random.Generator) -> np.ndarray:
    phase = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    radius = n / (2.0 * np.pi)  # neighbours 1 m apart
    heading = phase + np.pi / 2 + 0.3 * rng.standard_normal(n)
    return np.stack([radius * np.cos(phase), radius * np.sin(phase), heading], axis=-1)[None]


class Table:
    def __init__(self) -> None:
        self.rows: list[dict] = []

    def add(self, **row) -> None:
        self.rows.append(row)
        fig = lambda key: "-" if row.get(key) is None else f"{row[key]:.3g}"  # noqa: E731
        ratio = lambda key: (  # noqa: E731
            "-" if row.get(key) is None else f"{row['fast'] / row[key]:.1f}x"
        )
        print(
            f"{row['case']:<30} {row['unit']:<17} {fig('fast'):>10} {fig('numpy'):>10} "
            f"{fig('python'):>10} {ratio('numpy'):>9} {ratio('python'):>9}  {row['note']}",
            flush=True,
        )

    @staticmethod
    def header() -> None:
        print(
            f"{'case':<30} {'unit':<17} {'compiled':>10} {'numpy ref':>10} {'python':>10} "
            f"{'vs numpy':>9} {'vs python':>9}  note"
        )
        print("-" * 120)


def w1(table, n, law, repeat, ref_steps, py_steps, steps=None, label="W1"):
    rng = np.random.default_rng(n)
    x0 = swarm(n, rng)
    steps = steps or max(2, min(200, int(4e8 // (n * n))))
    graph = cf.complete(n)
    terms = 4 * n * (n - 1)
    p_fast = problem(x0, graph, law, steps)
    t_fast = median_time(lambda: fast.run(p_fast), repeat) / steps
    t_ref = None
    if ref_steps:
        p_ref = problem(x0, graph, law, ref_steps)
        t_ref = median_time(lambda: run_numpy(p_ref), 1) / ref_steps
    t_py = None
    if py_steps:
        pose = x0[0].tolist()
        t_py = median_time(
            lambda: run_plain(pose, omega0=OMEGA0, kappa=KAPPA, v=V, dt=DT, n_steps=py_steps,
                              integrator="rk4"), 1,
        ) / py_steps  # fmt: skip
    table.add(
        case=f"{label} N={n} {'(21)' if law is LAW21 else '(17)'}", unit="pair terms/s",
        fast=terms / t_fast, numpy=terms / t_ref if t_ref else None,
        python=terms / t_py if t_py else None,
        note=f"{steps}/{ref_steps or '-'}/{py_steps or '-'} steps, {t_fast * 1e3:.3g} ms/step, "
        f"{load()}",
    )  # fmt: skip
    return terms / t_fast, (t_ref / t_fast) if t_ref else None, t_fast


def w2(table, batch, law, integrator, repeat, ref_steps, py_trials, steps=2000):
    rng = np.random.default_rng(batch)
    x0 = swarm(5, rng, batch)
    graph = cf.complete(5)
    p_fast = problem(x0, graph, law, steps, integrator)
    t_fast = median_time(lambda: fast.run(p_fast), repeat)
    t_ref = None
    if ref_steps:
        p_ref = problem(x0, graph, law, ref_steps, integrator)
        t_ref = median_time(lambda: run_numpy(p_ref), 1) * (steps / ref_steps)
    t_py = None
    if py_trials:
        t_py = median_time(
            lambda: [
                run_plain(x0[b].tolist(), omega0=OMEGA0, kappa=KAPPA, v=V, dt=DT,
                          n_steps=steps, integrator=integrator)
                for b in range(min(py_trials, batch))
            ], 1,
        ) * batch / min(py_trials, batch)  # fmt: skip
    table.add(
        case=f"W2 B={batch} {integrator} {'(21)' if law is LAW21 else '(17)'}", unit="trials/s",
        fast=batch / t_fast, numpy=batch / t_ref if t_ref else None,
        python=batch / t_py if t_py else None,
        note=f"ref on {ref_steps or '-'} of {steps} steps, {load()}",
    )  # fmt: skip
    return batch / t_fast, (t_ref / t_fast) if t_ref else None


def ring_case(table, n, integrator, repeat, steps, ref_steps):
    x0 = ring_states(n, np.random.default_rng(1))
    graph = cf.ring(n)
    p = problem(x0, graph, LAW17, steps, integrator)
    t_fast = median_time(lambda: fast.run(p), repeat) / steps
    t_ref = None
    if ref_steps:
        q = problem(x0, graph, LAW17, ref_steps, integrator)
        t_ref = median_time(lambda: run_numpy(q), 1) / ref_steps
    table.add(
        case=f"ring N={n} {integrator} (17)", unit="robot-steps/s", fast=n / t_fast,
        numpy=n / t_ref if t_ref else None, python=None,
        note=f"{steps}/{ref_steps or '-'} steps, {load()}",
    )  # fmt: skip
    return t_fast


def peak_memory_mb(kind: str, n: int, steps: int) -> tuple[float, float]:
    """Peak RSS (MB) of a fresh process while it steps ``n`` robots, and the peak's rise over
    the RSS just before (after imports and a warm-up run that loads or compiles the kernels).

    The kernel's own peak is isolated by resetting the kernel's high-water mark
    (``/proc/self/clear_refs``) after the warm-up and reading ``VmHWM`` after the run.
    """
    code = f"""
import json, re, sys
sys.path.insert(0, {str(HERE)!r})
from run import *
def status(key):
    text = open("/proc/self/status").read()
    return int(re.search(key + r":\\s+(\\d+) kB", text).group(1)) / 1024
graph = cf.complete if {kind!r} == "complete" else cf.ring
make = (lambda n: swarm(n, np.random.default_rng(0))) if {kind!r} == "complete" else (
    lambda n: ring_states(n, np.random.default_rng(0)))
fast.run(problem(make(600), graph(600), LAW17, 2))
p = problem(make({n}), graph({n}), LAW17, {steps})
with open("/proc/self/clear_refs", "w") as fh:
    fh.write("5")
before = status("VmRSS")
fast.run(p)
print(json.dumps([status("VmHWM"), status("VmHWM") - before]))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return tuple(json.loads(out.stdout.strip().splitlines()[-1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the headline cases only, < 1 minute")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per case (median)")
    ap.add_argument("--plot", default=str(HERE.parent / "docs" / "scaling.png"),
                    help="where the full run writes the scaling plot ('' for none)")  # fmt: skip
    args = ap.parse_args(argv)
    import numba

    print(f"circform {cf.__version__}, numba {numba.__version__}, numpy {np.__version__}, "
          f"{numba.get_num_threads()} threads, {os.cpu_count()} cores, {load()}")  # fmt: skip
    start = time.perf_counter()
    fast.run(problem(swarm(5, np.random.default_rng(0), 2), cf.complete(5), LAW17, 2))  # compile
    table = Table()
    table.header()
    repeat = args.repeat  # the compiled runs are short; the reference runs once
    if args.quick:
        w1_rate, w1_speed, _ = w1(table, 4000, LAW17, repeat, ref_steps=1, py_steps=0, steps=10)
        w2_rate, w2_speed = w2(table, 10_000, LAW17, "sampled", repeat, ref_steps=50, py_trials=0)
    else:
        scaling = {"complete": [], "ring": []}
        for n in (10, 100, 1000, 4000):
            py = {10: 200, 100: 4, 1000: 1}.get(n, 0)
            ref = {10: 200, 100: 50, 1000: 5, 4000: 1}[n]
            rate, speed, t_step = w1(table, n, LAW17, repeat, ref, py)
            scaling["complete"].append((n, t_step))
            if n == 4000:
                w1_rate, w1_speed = rate, speed
        w1(table, 4000, LAW21, repeat, ref_steps=1, py_steps=0)
        for n in (30, 300, 2000, 10_000):
            scaling["complete"].append((n, w1(table, n, LAW17, repeat, 0, 0, label="scale")[2]))
        scaling["complete"].sort()
        for integ in ("sampled", "rk4"):
            for batch in (1, 100, 10_000):
                ref = {1: 2000, 100: 500, 10_000: 50}[batch]
                rate, speed = w2(table, batch, LAW17, integ, repeat, ref, 1 if batch == 1 else 3)
                if batch == 10_000 and integ == "sampled":
                    w2_rate, w2_speed = rate, speed
            w2(table, 10_000, LAW21, integ, repeat, ref_steps=0, py_trials=0)
        for integ in ("sampled", "rk4"):
            ring_case(table, 1_000_000, integ, repeat, steps=20, ref_steps=2)
        for n in (100, 1000, 10_000, 100_000, 1_000_000):
            steps = max(20, int(2e7 // n))
            scaling["ring"].append((n, ring_case(table, n, "rk4", repeat, steps, 0)))
        for kind, n in (("complete", 10_000), ("ring", 1_000_000)):
            peak, rise = peak_memory_mb(kind, n, 3)
            print(
                f"peak memory, {kind} N={n}, 3 rk4 steps: {peak:.0f} MB peak RSS of the process "
                f"while stepping, {rise:.1f} MB above its RSS before the run ({load()})"
            )
        if args.plot:
            from scaling_plot import plot_scaling

            print(f"scaling plot: {plot_scaling(scaling, args.plot)}")
    print(f"total {time.perf_counter() - start:.1f} s, {load()}")
    print(
        f"W1_pairs_per_s={w1_rate:.4g} W2_trials_per_s={w2_rate:.4g} "
        f"speedup_W1={w1_speed:.3g} speedup_W2={w2_speed:.3g}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
