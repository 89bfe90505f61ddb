"""Sweep specs: a base run config, axes over dotted config fields, trials per point, a seed.

A sweep TOML::

    base = "../runs/ring.toml"        # a run config file (relative to this file) ...
    # [base] ...                      # ... or the run config inline, as a table

    [sweep]
    name = "ring_roa_small"
    seed = 1                          # sweep seed: every trial seed derives from it
    trials = 20                       # trials per point
    chunk = 10                        # trials per task (one batched simulate call)
    collision_distance_m = 0.001      # see circform.studies.roa

    [sweep.grid]                      # cartesian product, in this order
    "robots.n" = [3, 4, 5]
    "law.kappa" = [0.05, 0.1]
    # "robots.n,sim.t_final" = [[3, 750.0], [4, 900.0]]   # fields that move together

    [sweep.random]                    # optional: `samples` random draws (times every grid point)
    samples = 4
    "law.omega0" = { uniform = [0.1, 0.3] }
    "graph.kind" = { choice = ["ring", "complete"] }

A point's *coordinates* are its grid indices (one per grid axis, in order) and its random sample
index; a trial's coordinates are the point's plus the trial index. The trial seed is
``SeedSequence(entropy=seed, spawn_key=coordinates)`` (:func:`circform.studies.roa.trial_seed`),
never the execution order, so any executor gives the same table.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from circform.config import RunConfig
from circform.config_files import read_toml_file
from circform.errors import ConfigError, as_int, require_finite, require_positive
from circform.studies.roa import COLLISION_DISTANCE_M

SWEEP_KEYS = ("name", "seed", "trials", "chunk", "collision_distance_m", "grid", "random")
MAX_SWEEP_TRIALS = 10_000_000
"""The most trials one sweep folder may hold (its chunks, seeds and table live in memory)."""
RANDOM_SPAWN_KEY = 2**32 - 1
"""``spawn_key`` of the generator that draws the random axes (distinct from every trial's)."""


def _int(field_name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(field_name, value, f"expected an integer >= {minimum}")
    return value


@dataclass(frozen=True)
class Point:
    """One point of the sweep: its index, coordinates and config overrides."""

    index: int
    coordinates: tuple[int, ...]
    overrides: dict[str, Any]


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep (see the module docstring)."""

    base: dict[str, Any]
    name: str = "sweep"
    seed: int = 0
    trials: int = 1
    chunk: int = 50
    collision_distance_m: float = COLLISION_DISTANCE_M
    grid: dict[str, list[Any]] = field(default_factory=dict)
    random: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _int("sweep.seed", self.seed, 0)
        _int("sweep.trials", self.trials, 1)
        _int("sweep.chunk", self.chunk, 1)
        if not isinstance(self.name, str) or not re.fullmatch(
            r"[A-Za-z0-9][A-Za-z0-9._-]*", self.name
        ):
            raise ConfigError(
                "sweep.name", self.name, "expected a name of letters, digits, '.', '_', '-'"
            )
        require_positive("sweep.collision_distance_m", self.collision_distance_m)
        for section in ("grid", "random"):
            if not isinstance(getattr(self, section), dict):
                raise ConfigError(f"sweep.{section}", getattr(self, section), "expected a table")
        RunConfig.from_dict(self.base)  # the base must be a valid run config
        for key, values in self.grid.items():
            if not isinstance(values, list) or not values:
                raise ConfigError(f"sweep.grid.{key}", values, "expected a non-empty list")
            fields = key.split(",")
            for name in fields:
                self._check_field(f"sweep.grid.{key}", name.strip())
            if len(fields) > 1:
                for value in values:
                    if not isinstance(value, list) or len(value) != len(fields):
                        raise ConfigError(
                            f"sweep.grid.{key}", value, f"expected lists of {len(fields)} values"
                        )
        for key, rule in self.random.items():
            if key == "samples":
                _int("sweep.random.samples", rule, 1)
                continue
            self._check_field(f"sweep.random.{key}", key)
            ok = isinstance(rule, dict) and len(rule) == 1
            kind, args = next(iter(rule.items())) if ok else (None, None)
            if kind in ("uniform", "integers") and isinstance(args, list) and len(args) == 2:
                _check_bounds(f"sweep.random.{key}", kind, args)
                continue
            if kind == "choice" and isinstance(args, list) and args:
                continue
            raise ConfigError(
                f"sweep.random.{key}",
                rule,
                "expected {uniform = [lo, hi]}, {integers = [lo, hi]} or {choice = [...]}",
            )
        grid_fields = {name.strip() for key in self.grid for name in key.split(",")}
        for key in self.random:
            if key in grid_fields:
                raise ConfigError(
                    f"sweep.random.{key}", self.random[key], "is a grid axis too; sweep it once"
                )
        if self.random and "samples" not in self.random:
            raise ConfigError("sweep.random.samples", None, "a random axis needs `samples`")
        total = self.trials * self.random.get("samples", 1)
        for values in self.grid.values():
            total *= len(values)
        if total > MAX_SWEEP_TRIALS:  # counted before any point or seed is made
            raise ConfigError(
                "sweep.trials",
                self.trials,
                f"the sweep has {total:,} trials (points x trials); at most "
                f"{MAX_SWEEP_TRIALS:,} per sweep: split it into several sweeps",
            )
        for key, values in self.grid.items():  # after the size: a huge axis is not scanned
            seen: dict[str, int] = {}
            for value in values:
                text = json.dumps(value, sort_keys=True)
                if text in seen:
                    raise ConfigError(
                        f"sweep.grid.{key}", value, "appears twice (its trials would run twice)"
                    )
                seen[text] = 1

    @staticmethod
    def _check_field(where: str, key: str) -> None:
        if key.count(".") != 1:
            raise ConfigError(where, key, "expected a dotted 'section.key' config field")

    # -- points --------------------------------------------------------------------------

    @property
    def axes(self) -> list[str]:
        """Swept fields: grid axes (a joint axis gives each of its fields), then random axes."""
        grid = [name.strip() for key in self.grid for name in key.split(",")]
        return grid + [k for k in self.random if k != "samples"]

    def _grid_values(self, key: str, index: int) -> dict[str, Any]:
        fields = [name.strip() for name in key.split(",")]
        value = self.grid[key][index]
        return dict(zip(fields, value, strict=True)) if len(fields) > 1 else {key: value}

    def points(self) -> list[Point]:
        """Every point in canonical order (grid in row-major order, then random samples)."""
        samples = self._random_samples()
        grid_axes = list(self.grid)
        index_ranges = [range(len(self.grid[k])) for k in grid_axes]
        out = []
        for combo in itertools.product(*index_ranges):
            base: dict[str, Any] = {}
            for key, i in zip(grid_axes, combo, strict=True):
                base.update(self._grid_values(key, i))
            for s, sample in enumerate(samples):
                coords = (*combo, s) if self.random else tuple(combo)
                out.append(Point(len(out), coords, {**base, **sample}))
        return out

    def _random_samples(self) -> list[dict[str, Any]]:
        if not self.random:
            return [{}]
        rng = np.random.default_rng(
            np.random.SeedSequence(entropy=self.seed, spawn_key=(RANDOM_SPAWN_KEY,))
        )
        out = []
        for _ in range(self.random["samples"]):
            sample: dict[str, Any] = {}
            for key, rule in self.random.items():
                if key == "samples":
                    continue
                kind, args = next(iter(rule.items()))
                if kind == "uniform":
                    sample[key] = float(rng.uniform(args[0], args[1]))
                elif kind == "integers":
                    sample[key] = int(rng.integers(args[0], args[1], endpoint=True))
                else:
                    sample[key] = args[int(rng.integers(len(args)))]
            out.append(sample)
        return out

    def point_config(self, point: Point, *, strict: bool = True) -> RunConfig | None:
        """The run config of a point (``init.batch = 1``). ``strict=False``: None if invalid."""
        try:
            base = RunConfig.from_dict(self.base)
            return base.with_overrides({**point.overrides, "init.batch": 1})
        except ConfigError:
            if strict:
                raise
            return None

    @property
    def total_trials(self) -> int:
        return len(self.points()) * self.trials

    def chunks(self) -> list[tuple[int, int, int]]:
        """Tasks ``(point, first_trial, stop_trial)`` in canonical order."""
        return [
            (p.index, start, min(self.trials, start + self.chunk))
            for p in self.points()
            for start in range(0, self.trials, self.chunk)
        ]

    def to_dict(self) -> dict[str, Any]:
        return {
            "base": self.base,
            "sweep": {
                "name": self.name,
                "seed": self.seed,
                "trials": self.trials,
                "chunk": self.chunk,
                "collision_distance_m": self.collision_distance_m,
                "grid": self.grid,
                "random": self.random,
            },
        }

    def fingerprint(self) -> str:
        """Hash of the whole spec: a results folder belongs to exactly one sweep."""
        text = json.dumps(self.to_dict(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _check_bounds(field: str, kind: str, args: list) -> None:
    """``[lo, hi]`` of a random axis: finite numbers (integers for ``integers``), ``lo <= hi``."""
    if kind == "integers":
        lo, hi = (as_int(field, value) for value in args)
    else:
        lo, hi = (require_finite(field, value) for value in args)
    if lo > hi:
        raise ConfigError(field, args, f"{kind} = [lo, hi] needs lo <= hi")


def sweep_from_dict(raw: dict[str, Any], *, base_dir: Path | None = None) -> SweepSpec:
    """Validate a sweep given as nested dicts (as TOML parses it)."""
    for key in raw:
        if key not in ("base", "sweep"):
            raise ConfigError(key, raw[key], "a sweep file has `base` and [sweep] only")
    if "base" not in raw:
        raise ConfigError("base", None, "name a run config file or give a [base] table")
    base = raw["base"]
    if isinstance(base, str):
        path = Path(base)
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        base = RunConfig.from_toml(path).to_dict()
    elif isinstance(base, dict):
        base = RunConfig.from_dict(base, base_dir=base_dir).to_dict()
    else:
        raise ConfigError("base", base, "expected a file name or a table")
    sweep = raw.get("sweep", {})
    if not isinstance(sweep, dict):
        raise ConfigError("sweep", sweep, "expected a table")
    for key in sweep:
        if key not in SWEEP_KEYS:
            raise ConfigError(f"sweep.{key}", sweep[key], f"allowed keys: {', '.join(SWEEP_KEYS)}")
    return SweepSpec(base=base, **sweep)


def load_sweep(path: str | Path) -> SweepSpec:
    """Load and validate a sweep TOML file."""
    raw = read_toml_file(path, field="sweep")
    return sweep_from_dict(raw, base_dir=Path(path).parent)
