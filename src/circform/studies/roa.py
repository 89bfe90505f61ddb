"""Regions of attraction by Monte Carlo (Section III-C, the claim after Theorem 3.5).

Each trial starts from seeded random poses (:func:`circform.sim.random_initial_states`), runs the
configured law with :func:`circform.sim.simulate` (batched: ``B`` trials at once,
``backend="auto"``) and its final state is classified:

- ``"polygon"``: converged (:func:`~circform.analysis.metrics.convergence`) to a balanced
  formation; for rings the polygon ``{N/d}`` by :func:`~circform.analysis.metrics.ring_polygon`;
- ``"not_converged"``: not balanced (or not for the dwell time) when the horizon ends;
- ``"collision"``: two robots *that see each other* came closer than ``collision_distance_m``
  (default :data:`COLLISION_DISTANCE_M`) at a recorded sample, or the sensor met coincident
  neighbours. These are point robots: robots that do not see each other may meet without harm,
  and in the ``{N/l}`` polygons with ``gcd(N, l) > 1`` (e.g. the "line" ``{N/N/2}`` of an even ring)
  they do by design, so only neighbour pairs count. ``min_distance_m`` (all pairs) is reported too.

The paper says the largest region belongs to ``d = N/2`` (even ``N``) and ``d = (N +- 1)/2`` (odd
``N``); :class:`RoaResult` tells, with Wilson 95 % intervals, whether the runs agree.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np

from circform.analysis.metrics import convergence, min_pairwise_distance, ring_polygon
from circform.config import RunConfig
from circform.errors import ConfigError, require_positive
from circform.sensing import IdealSensor
from circform.sim import random_initial_states, simulate

COLLISION_DISTANCE_M = 1e-3
"""Two neighbours closer than this (metres) at a recorded sample: the trial is a collision."""

OUTCOMES = ("polygon", "not_converged", "collision")

ROA_BASE = {
    "robots": {"n": 5, "v": 0.2},
    "graph": {"kind": "ring"},
    "law": {"kind": "bearing_only", "omega0": 0.2, "kappa": 0.1},
    "sim": {"integrator": "sampled", "dt": 0.1, "t_final": 600.0, "record_every": 10},
    "init": {"arena": 3.0, "min_separation": 0.4},
    "convergence": {"order_parameter_tol": 0.02, "center_spread_tol_m": 0.02, "dwell_s": 10.0},
}
"""The default study: law (17), ``v = omega0 = 0.2`` (radius 1 m), ``kappa = 0.1``, ring."""


def default_horizon(n: int) -> float:
    """Horizon (s) long enough for the slow centre mode of (17) on a ring of ``n`` (see report)."""
    return 300.0 + 150.0 * n


def trial_seed(entropy: int, coordinates: Sequence[int]) -> int:
    """63-bit seed of one trial: ``SeedSequence(entropy, spawn_key=coordinates)``.

    Depends only on the study seed and the trial's coordinates, never on execution order; fits a
    TOML integer so that ``init.seed = <seed>`` with ``init.batch = 1`` reproduces the trial.
    """
    seq = np.random.SeedSequence(entropy=int(entropy), spawn_key=tuple(int(c) for c in coordinates))
    return int(seq.generate_state(1, np.uint64)[0] >> np.uint64(1))


def initial_states_for_seeds(cfg: RunConfig, seeds: Sequence[int]) -> np.ndarray:
    """``(len(seeds), N, 3)`` initial states, trial ``b`` exactly as ``init.seed = seeds[b]``."""
    init, n = cfg.section("init"), cfg.section("robots")["n"]
    return np.concatenate(
        [
            random_initial_states(
                np.random.default_rng(seed),
                1,
                n,
                arena=init["arena"],
                min_separation=init["min_separation"],
            )
            for seed in seeds
        ]
    )


def neighbor_min_distance(x: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Smallest distance between robots that see each other, over the last two axes ``(N, 3)``."""
    slot = table >= 0
    safe = np.where(slot, table, np.arange(table.shape[0])[:, None])
    diff = x[..., safe, :2] - x[..., :, None, :2]
    dist = np.where(slot, np.linalg.norm(diff, axis=-1), np.inf)
    return dist.min(axis=(-1, -2))


def classify_trajectory(
    traj: Any, cfg: RunConfig, *, collision_distance_m: float = COLLISION_DISTANCE_M
) -> list[dict[str, Any]]:
    """One outcome record per trial of a batched run of ``cfg`` (see the module docstring)."""
    graph = cfg.make_graph()
    omega0 = cfg.make_law().omega0
    conv = convergence(traj.t, traj.x, v=cfg.v, omega0=omega0, criteria=cfg.criteria())
    near = neighbor_min_distance(traj.x, graph.neighbor_table()).min(axis=-1)
    all_pairs = min_pairwise_distance(traj.x).min(axis=-1)
    final = traj.x[:, -1]
    ringlike = graph.is_cycle
    out = []
    for b in range(traj.batch):
        d = ring_polygon(final[b, :, 2])[0] if ringlike else None
        collided = near[b] < collision_distance_m or traj.coincident_events[b] > 0
        converged = bool(conv["converged"][b])
        if collided:
            outcome = "collision"
        elif converged:
            outcome = "polygon"
        else:
            outcome = "not_converged"
        t_conv = float(conv["convergence_time_s"][b])
        out.append(
            {
                "outcome": outcome,
                "polygon_d": d,
                "converged": converged,
                "convergence_time_s": None if math.isnan(t_conv) else t_conv,
                "min_distance_m": float(all_pairs[b]),
                "min_neighbor_distance_m": float(near[b]),
                "final_order_parameter": float(conv["order_parameter"][b, -1]),
                "final_center_spread_m": float(conv["center_spread_m"][b, -1]),
            }
        )
    return out


def run_trials(
    cfg: RunConfig,
    seeds: Sequence[int],
    *,
    collision_distance_m: float = COLLISION_DISTANCE_M,
) -> list[dict[str, Any]]:
    """Run ``len(seeds)`` trials of ``cfg`` and classify them.

    With the ideal (deterministic) sensor the trials run as one batched :func:`simulate` call.
    A stochastic sensor draws from the run's generator, which a batch would share; then each
    trial runs alone with the generator ``circform run`` gives ``init.seed = seed``, so that a
    trial's result never depends on which trials share its chunk.
    """
    if not isinstance(cfg.make_sensor(), IdealSensor):
        out = []
        for seed in seeds:
            one = cfg.with_overrides({"init.seed": int(seed), "init.batch": 1})
            out += _simulate_and_classify(one, [seed], collision_distance_m)
        return out
    return _simulate_and_classify(cfg, seeds, collision_distance_m)


def _simulate_and_classify(
    cfg: RunConfig, seeds: Sequence[int], collision_distance_m: float
) -> list[dict[str, Any]]:
    x0 = initial_states_for_seeds(cfg, seeds)
    kwargs = cfg.simulate_kwargs()
    kwargs["config"] = None
    traj = simulate(x0, **kwargs)
    if traj.status != "ok":
        raise RuntimeError(f"simulation {traj.status}")
    return classify_trajectory(traj, cfg, collision_distance_m=collision_distance_m)


def _as_int(value: Any) -> int | None:
    """An integer field of a record or a table row (pandas gives floats and NaN for missing)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    return int(value)


def outcome_label(record: dict[str, Any], n: int) -> str:
    """``"{n/d}"`` for a converged ring polygon, else the outcome name."""
    d = _as_int(record.get("polygon_d"))
    if record["outcome"] == "polygon" and d is not None:
        return f"{{{_as_int(n)}/{d}}}"
    return str(record["outcome"])


def wilson_interval(successes: int, trials: int, *, z: float = 1.959963984540054):
    """Wilson score interval of a binomial proportion (95 % by default); ``(lo, hi)``."""
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def paper_largest(n: int) -> list[int]:
    """The paper's largest-region polygons: ``d = n/2`` (even) or ``(n +- 1)/2`` (odd)."""
    return [n // 2] if n % 2 == 0 else [(n - 1) // 2, (n + 1) // 2]


@dataclass(frozen=True)
class RoaRow:
    """Outcome counts of one ``N``."""

    n: int
    trials: int
    counts: dict[str, int]
    phase_only: dict[str, int]
    """Not-converged trials whose headings already form ``{n/d}`` (centres still apart)."""
    graph: str = "ring"

    @property
    def frequencies(self) -> dict[str, float]:
        return {k: c / self.trials for k, c in self.counts.items()}

    @property
    def intervals(self) -> dict[str, tuple[float, float]]:
        return {k: wilson_interval(c, self.trials) for k, c in self.counts.items()}

    @property
    def largest(self) -> str | None:
        """The polygon with the most trials (``None`` when no trial converged)."""
        polys = {k: c for k, c in self.counts.items() if k.startswith("{")}
        return max(sorted(polys), key=lambda k: polys[k]) if polys else None

    def polygon_count(self, d: int) -> int:
        return self.counts.get(f"{{{self.n}/{d}}}", 0)

    def confirms_paper(self) -> bool:
        """The paper's polygons (together: ``{n/d} + {n/(n-d)}`` are mirror images) hold more
        trials than any other polygon pair, and the difference is outside both intervals."""
        best = paper_largest(self.n)
        pairs: dict[int, int] = {}
        for d in range(1, self.n):
            key = min(d, self.n - d)
            pairs[key] = pairs.get(key, 0) + self.polygon_count(d)
        ours = pairs.get(min(best[0], self.n - best[0]), 0)
        others = [c for k, c in pairs.items() if k != min(best[0], self.n - best[0])]
        if not others or max(others) == 0:
            return ours > 0
        lo_ours = wilson_interval(ours, self.trials)[0]
        hi_other = wilson_interval(max(others), self.trials)[1]
        return ours > max(others) and lo_ours > hi_other

    def as_dict(self) -> dict[str, Any]:
        return {
            "n": self.n,
            "trials": self.trials,
            "counts": dict(sorted(self.counts.items())),
            "frequencies": dict(sorted(self.frequencies.items())),
            "wilson95": {k: list(v) for k, v in sorted(self.intervals.items())},
            "not_converged_phase_polygons": dict(sorted(self.phase_only.items())),
            "largest": self.largest,
            "paper_largest": (
                [f"{{{self.n}/{d}}}" for d in paper_largest(self.n)]
                if self.graph == "ring"
                else None
            ),
            "confirms_paper": self.confirms_paper() if self.graph == "ring" else None,
        }


def tally(n: int, records: Iterable[dict[str, Any]], *, graph: str = "ring") -> RoaRow:
    """Count outcome labels of the records of one ``N``."""
    counts: dict[str, int] = {}
    phase_only: dict[str, int] = {}
    total = 0
    for record in records:
        label = outcome_label(record, n)
        counts[label] = counts.get(label, 0) + 1
        d = _as_int(record.get("polygon_d"))
        if record["outcome"] == "not_converged" and d is not None:
            key = f"{{{n}/{d}}}"
            phase_only[key] = phase_only.get(key, 0) + 1
        total += 1
    return RoaRow(n, total, counts, phase_only, graph)


def roa_config(
    n: int, *, graph: str = "ring", t_final: float | None = None, base: dict | None = None
) -> RunConfig:
    """The study's run config for ``n`` robots (``base`` defaults to :data:`ROA_BASE`)."""
    cfg = RunConfig.from_dict(base or ROA_BASE)
    return cfg.with_overrides(
        {
            "robots.n": n,
            "graph.kind": graph,
            "sim.t_final": float(t_final if t_final is not None else default_horizon(n)),
        }
    )


def roa_chunk(
    n: int,
    start: int,
    stop: int,
    *,
    seed: int,
    graph: str,
    t_final: float | None,
    base: dict | None,
    collision_distance_m: float,
) -> list[dict[str, Any]]:
    """Trials ``start..stop-1`` of ``n`` robots (a module-level task for process executors)."""
    cfg = roa_config(n, graph=graph, t_final=t_final, base=base)
    seeds = [trial_seed(seed, (n, k)) for k in range(start, stop)]
    return run_trials(cfg, seeds, collision_distance_m=collision_distance_m)


def roa_study(
    n_values: Iterable[int],
    trials: int,
    *,
    graph: str = "ring",
    seed: int = 0,
    t_final: float | None = None,
    batch_size: int = 250,
    base: dict | None = None,
    collision_distance_m: float = COLLISION_DISTANCE_M,
    executor: Callable[..., Iterable[tuple[tuple, list[dict[str, Any]]]]] | None = None,
    on_chunk: Callable[[int], None] | None = None,
) -> list[RoaRow]:
    """Monte Carlo regions of attraction: ``trials`` seeded runs for every ``n``.

    Trial ``k`` of ``n`` starts from ``trial_seed(seed, (n, k))``, so results depend neither on
    ``batch_size`` nor on the executor (``executor(fn, tasks)`` yields ``(task, result)`` as in
    :mod:`circform.sweep.executors`; default: this process). ``on_chunk(trials_done)`` is
    called after each batch (progress).
    """
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ConfigError("trials", trials, "expected an integer >= 1")
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ConfigError("batch_size", batch_size, "expected an integer >= 1")
    collision_distance_m = require_positive("collision_distance_m", collision_distance_m)
    n_values = [int(n) for n in n_values]
    for n in n_values:  # validate every n before the first long run
        roa_config(n, graph=graph, t_final=t_final, base=base)
    task_fn = partial(
        roa_chunk,
        seed=seed,
        graph=graph,
        t_final=t_final,
        base=base,
        collision_distance_m=collision_distance_m,
    )
    tasks = [
        (n, start, min(trials, start + batch_size))
        for n in n_values
        for start in range(0, trials, batch_size)
    ]
    results: dict[tuple, list[dict[str, Any]]] = {}
    done = 0
    runner = executor or (lambda fn, ts: ((t, fn(*t)) for t in ts))
    for task, records in runner(task_fn, tasks):
        results[tuple(task)] = records
        done += task[2] - task[1]
        if on_chunk is not None:
            on_chunk(done)
    rows = []
    for n in n_values:
        records = [r for task in tasks if task[0] == n for r in results[task]]
        rows.append(tally(n, records, graph=graph))
    return rows
