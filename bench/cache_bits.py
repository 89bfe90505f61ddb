"""What making the compiled paths' bits independent of the Numba cache costs: this tree against
another revision (e.g. ``main``), in one run, under the same load.

Each case runs in a fresh process per tree, alternating the trees round by round so that both
see the same load; each tree has its own Numba cache, empty at the start and shared by its
cases, so a case's first call in the first round compiles what the cases before it have not
(its time minus the median run is printed as ``compile``: the first case's is the cold compile
of the serial loop). Cases
(law (17), RK4, 100 steps of 0.1 s unless said):

- ``ring``: one ring of ``--ring`` robots (the serial neighbour-table loop);
- ``sparse``: ``--ring`` robots, each joined to 3 random others (undirected edge list: the table
  loop with gathers);
- ``complete``: one complete graph of ``--complete`` robots (tiled pair sums, serial loop);
- ``complete-parallel``: ``--complete-parallel`` robots (the parallel driver's tiles);
- ``lanes``: ``--batch`` trials of 5 robots on the complete graph side by side in SIMD lanes;
- ``ring-sampled``: the ring case with the sampled (exact arc) integrator.

Run: ``nice -n 10 python bench/cache_bits.py --rev main``. Prints per case each tree's
min / median / max seconds, the ratio of the medians (this tree / REV: above 1 is slower), the
cold compile time and the load.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import load  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
import circform
from circform import graphs
from circform.laws import BearingOnlyLaw
from timing import measure

case, n, batch, repeat = sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
if case.startswith("ring"):
    graph = graphs.ring(n)
elif case == "sparse":
    rng = np.random.default_rng(7)
    edges = {(min(i, j), max(i, j)) for i in range(n) for j in rng.choice(n, 3) if i != j}
    graph = graphs.from_edges(n, sorted(edges))
else:
    graph = graphs.complete(n)
x0 = circform.random_initial_states(np.random.default_rng(1), batch, n, arena=3.0 * n**0.5)
law = BearingOnlyLaw(0.2, 0.1)
integrator = "sampled" if case.endswith("sampled") else "rk4"


def run():
    return circform.simulate(x0, law=law, graph=graph, v=0.2, dt=0.1, t_final=10.0,
                             integrator=integrator, backend="numba")


start = time.perf_counter()
run()
first = time.perf_counter() - start
t = measure(run, repeat=repeat, warmup=0)
print(json.dumps({"samples": t.samples, "first": first, "file": circform.__file__}))
"""


def export(rev: str, into: Path, repo: Path = ROOT) -> Path:
    """``src/`` of ``rev`` (git archive of ``repo``) under ``into``."""
    into.mkdir(parents=True, exist_ok=True)
    archive = into / "src.tar"
    with archive.open("wb") as out:
        subprocess.run(["git", "-C", str(repo), "archive", rev, "src"], stdout=out, check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(into, filter="data")
    return into / "src"


def time_case(src: Path, cache: Path, case: str, n: int, batch: int, repeat: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src), "NUMBA_CACHE_DIR": str(cache)}
    done = subprocess.run(
        [sys.executable, "-c", CHILD, str(Path(__file__).resolve().parent), case, str(n),
         str(batch), str(repeat)],
        env=env, capture_output=True, text=True, check=True, timeout=1800,
    )  # fmt: skip
    result = json.loads(done.stdout.strip().splitlines()[-1])
    if not result["file"].startswith(str(src)):
        raise RuntimeError(f"the child imported {result['file']}, not the tree under {src}")
    return result


def median(xs: list[float]) -> float:
    xs = sorted(xs)
    mid = len(xs) // 2
    return xs[mid] if len(xs) % 2 else 0.5 * (xs[mid - 1] + xs[mid])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", required=True, help="the revision to compare with")
    ap.add_argument("--src", type=Path, default=ROOT / "src", help="this tree's src/ folder")
    ap.add_argument("--repo", type=Path, default=ROOT, help="the git checkout REV is taken from")
    ap.add_argument("--ring", type=int, default=3000)
    ap.add_argument("--complete", type=int, default=400)
    ap.add_argument("--complete-parallel", type=int, default=1024)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=2, help="alternations of the two trees")
    ap.add_argument("--cases", default="ring,sparse,complete,complete-parallel,lanes,ring-sampled")
    args = ap.parse_args(argv)
    sizes = {
        "ring": (args.ring, 1),
        "sparse": (args.ring, 1),
        "complete": (args.complete, 1),
        "complete-parallel": (args.complete_parallel, 1),
        "lanes": (5, args.batch),
        "ring-sampled": (args.ring, 1),
    }
    cases = args.cases.split(",")
    unknown = sorted(set(cases) - set(sizes))
    if unknown:
        ap.error(f"--cases: got {unknown}; allowed: {', '.join(sizes)}")
    with tempfile.TemporaryDirectory(prefix="circform-cache-bits-") as tmp:
        tmp = Path(tmp)
        trees = {"this": args.src.resolve(), args.rev: export(args.rev, tmp / "old", args.repo)}
        print(f"start: {load()}", flush=True)
        for case in cases:
            n, batch = sizes[case]
            samples: dict[str, list[float]] = {name: [] for name in trees}
            compile_s: dict[str, float] = {}
            for _ in range(args.rounds):
                for name, src in trees.items():
                    cache = tmp / f"cache-{name == 'this'}"
                    result = time_case(src, cache, case, n, batch, args.repeat)
                    samples[name] += result["samples"]
                    compile_s.setdefault(name, result["first"] - median(result["samples"]))
            line = [f"{case} (N={n}, B={batch}):"]
            for name, xs in samples.items():
                line.append(
                    f"{name} {min(xs):.4f}/{median(xs):.4f}/{max(xs):.4f} s"
                    f" (compile {compile_s[name]:.1f} s)"
                )
            ratio = median(samples["this"]) / median(samples[args.rev])
            print(" ".join(line) + f"; ratio this/{args.rev} {ratio:.2f}; {load()}", flush=True)


if __name__ == "__main__":
    main()
