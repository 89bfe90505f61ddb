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
the O(N log N) coincidence check of the initial state is not stepping). A compiled figure is
``--repeat`` timed runs after ``--warmup`` untimed ones (``bench/timing.py``): the table shows the
median and, beside it, the slowest and fastest run (``min-max``), so a loaded machine shows as a
wide range. The NumPy reference and plain Python run once (seconds to minutes each), on fewer
steps where a full run would take minutes (the cost per step is constant); the table says how
many. Every line carries the 1, 5 and 15 minute load averages (the cores may be shared). The
last lines read::

    W1_pairs_per_s=<x> W2_trials_per_s=<y> speedup_W1=<a> speedup_W2=<b>
    W1_pairs_per_s min/median/max=<..> W2_trials_per_s min/median/max=<..>

with W1 at N = 4000 and W2 at B = 10,000 (sampled), medians, speedups against the NumPy
reference path.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from plain_python import run_plain  # noqa: E402
from timing import load, measure  # noqa: E402

import circform as cf  # noqa: E402
from circform.fast import backend as fast  # noqa: E402
from circform.sim import make_problem, run_numpy  # noqa: E402

OMEGA0, KAPPA, V, DT = 1.0, 0.1, 1.0, 0.01
LAW17 = cf.BearingOnlyLaw(OMEGA0, KAPPA)
LAW21 = cf.BearingAvoidanceLaw(OMEGA0, KAPPA, 0.05, 1.0)


def problem(x0, graph, law, steps, integrator="rk4"):
    return make_problem(
        x0, graph=graph, law=law, v=V, dt=DT, t_final=steps * DT, integrator=integrator,
        control_dt=None, omega_max=np.inf, actuator=None, sensor=None,
        record_every=max(1, steps), rng=None, progress=False, config=None,
    )  # fmt: skip


WARMUP = 1
"""Untimed runs before the timed ones (set from ``--warmup``)."""


def timed(fn, repeat: int):
    """A :class:`timing.Timing` of ``repeat`` runs after ``WARMUP`` untimed ones."""
    return measure(fn, repeat=repeat, warmup=WARMUP)


def once(fn) -> float:
    """Seconds of one run (the slow reference paths run once, without warm-up)."""
    return measure(fn, repeat=1, warmup=0).min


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
        lo, hi = row["fast_range"]
        print(
            f"{row['case']:<30} {row['unit']:<17} {fig('fast'):>10} {f'{lo:.3g}-{hi:.3g}':>17} "
            f"{fig('numpy'):>10} {fig('python'):>10} {ratio('numpy'):>9} {ratio('python'):>9}  "
            f"{row['note']}",
            flush=True,
        )

    @staticmethod
    def header() -> None:
        print(
            f"{'case':<30} {'unit':<17} {'compiled':>10} {'min-max':>17} {'numpy ref':>10} "
            f"{'python':>10} {'vs numpy':>9} {'vs python':>9}  note"
        )
        print("-" * 140)


def w1(table, n, law, repeat, ref_steps, py_steps, steps=None, label="W1"):
    """W1 at ``n``: returns ``(rates (min, median, max), speedup vs NumPy, s/step median)``."""
    rng = np.random.default_rng(n)
    x0 = swarm(n, rng)
    steps = steps or max(2, min(200, int(4e8 // (n * n))))
    graph = cf.complete(n)
    terms = 4 * n * (n - 1)
    p_fast = problem(x0, graph, law, steps)
    timing = timed(lambda: fast.run(p_fast), repeat)
    rates = timing.rate(terms * steps)
    t_fast = timing.median / steps
    t_ref = None
    if ref_steps:
        p_ref = problem(x0, graph, law, ref_steps)
        t_ref = once(lambda: run_numpy(p_ref)) / ref_steps
    t_py = None
    if py_steps:
        pose = x0[0].tolist()
        t_py = once(
            lambda: run_plain(pose, omega0=OMEGA0, kappa=KAPPA, v=V, dt=DT, n_steps=py_steps,
                              integrator="rk4"),
        ) / py_steps  # fmt: skip
    table.add(
        case=f"{label} N={n} {'(21)' if law is LAW21 else '(17)'}", unit="pair terms/s",
        fast=rates[1], fast_range=(rates[0], rates[2]), numpy=terms / t_ref if t_ref else None,
        python=terms / t_py if t_py else None,
        note=f"{steps}/{ref_steps or '-'}/{py_steps or '-'} steps, {t_fast * 1e3:.3g} ms/step, "
        f"{len(timing.samples)} runs, {load()}",
    )  # fmt: skip
    return rates, (t_ref / t_fast) if t_ref else None, t_fast


def w2(table, batch, law, integrator, repeat, ref_steps, py_trials, steps=2000):
    """W2 at ``batch``: returns ``(rates (min, median, max), speedup vs NumPy)``."""
    rng = np.random.default_rng(batch)
    x0 = swarm(5, rng, batch)
    graph = cf.complete(5)
    p_fast = problem(x0, graph, law, steps, integrator)
    timing = timed(lambda: fast.run(p_fast), repeat)
    rates = timing.rate(batch)
    t_ref = None
    if ref_steps:
        p_ref = problem(x0, graph, law, ref_steps, integrator)
        t_ref = once(lambda: run_numpy(p_ref)) * (steps / ref_steps)
    t_py = None
    if py_trials:
        t_py = once(
            lambda: [
                run_plain(x0[b].tolist(), omega0=OMEGA0, kappa=KAPPA, v=V, dt=DT,
                          n_steps=steps, integrator=integrator)
                for b in range(min(py_trials, batch))
            ],
        ) * batch / min(py_trials, batch)  # fmt: skip
    table.add(
        case=f"W2 B={batch} {integrator} {'(21)' if law is LAW21 else '(17)'}", unit="trials/s",
        fast=rates[1], fast_range=(rates[0], rates[2]), numpy=batch / t_ref if t_ref else None,
        python=batch / t_py if t_py else None,
        note=f"ref on {ref_steps or '-'} of {steps} steps, {len(timing.samples)} runs, {load()}",
    )  # fmt: skip
    return rates, (t_ref / timing.median) if t_ref else None


def ring_case(table, n, integrator, repeat, steps, ref_steps):
    """The ring at ``n``: returns the median seconds per step."""
    x0 = ring_states(n, np.random.default_rng(1))
    graph = cf.ring(n)
    p = problem(x0, graph, LAW17, steps, integrator)
    timing = timed(lambda: fast.run(p), repeat)
    rates = timing.rate(n * steps)
    t_ref = None
    if ref_steps:
        q = problem(x0, graph, LAW17, ref_steps, integrator)
        t_ref = once(lambda: run_numpy(q)) / ref_steps
    table.add(
        case=f"ring N={n} {integrator} (17)", unit="robot-steps/s", fast=rates[1],
        fast_range=(rates[0], rates[2]), numpy=n / t_ref if t_ref else None, python=None,
        note=f"{steps}/{ref_steps or '-'} steps, {len(timing.samples)} runs, {load()}",
    )  # fmt: skip
    return timing.median / steps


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
    ap.add_argument("--repeat", type=int, default=7, help="timed runs per compiled case")
    ap.add_argument("--warmup", type=int, default=1, help="untimed runs before them")
    ap.add_argument("--plot", default=str(HERE.parent / "docs" / "scaling.png"),
                    help="where the full run writes the scaling plot ('' for none)")  # fmt: skip
    args = ap.parse_args(argv)
    global WARMUP
    WARMUP = args.warmup
    import numba

    print(f"circform {cf.__version__}, numba {numba.__version__}, numpy {np.__version__}, "
          f"{numba.get_num_threads()} threads, {os.cpu_count()} cores, {load()}")  # fmt: skip
    start = time.perf_counter()
    fast.run(problem(swarm(5, np.random.default_rng(0), 2), cf.complete(5), LAW17, 2))  # compile
    repeat = args.repeat  # the compiled runs are short; the reference runs once
    print(f"compiled: median of {repeat} timed runs after {args.warmup} warm-up (min-max beside "
          "it); NumPy reference and plain Python: one run each")  # fmt: skip
    table = Table()
    table.header()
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
        f"W1_pairs_per_s={w1_rate[1]:.4g} W2_trials_per_s={w2_rate[1]:.4g} "
        f"speedup_W1={w1_speed:.3g} speedup_W2={w2_speed:.3g}"
    )
    print(
        f"W1_pairs_per_s min/median/max={'/'.join(f'{r:.3g}' for r in w1_rate)} "
        f"W2_trials_per_s min/median/max={'/'.join(f'{r:.3g}' for r in w2_rate)} ({load()})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
