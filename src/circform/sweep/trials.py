"""One task of a sweep: a chunk of trials of one point, run as one batched simulation.

:func:`run_chunk` is what every executor calls (in a worker process or on a Dask worker). It
never raises for a trial: a trial that raises becomes a *failed* row holding the error text. When
the batched call raises, the chunk's trials are run one at a time so that only the trials that
really fail are marked failed.
"""

from __future__ import annotations

import math
from typing import Any

from circform.studies.roa import outcome_label as roa_label
from circform.studies.roa import run_trials, trial_seed
from circform.sweep.spec import Point, SweepSpec

CONFIG_COLUMNS: dict[str, str] = {
    "robots.n": "int",
    "robots.v": "float",
    "graph.kind": "str",
    "law.kind": "str",
    "law.omega0": "float",
    "law.kappa": "float",
    "sim.integrator": "str",
    "sim.dt": "float",
    "sim.t_final": "float",
}
"""Config fields every row carries (swept fields are added), with their column types."""

RESULT_COLUMNS: dict[str, str] = {
    "outcome": "str",
    "polygon_d": "int",
    "converged": "bool",
    "convergence_time_s": "float",
    "min_distance_m": "float",
    "min_neighbor_distance_m": "float",
    "final_order_parameter": "float",
    "final_center_spread_m": "float",
    "error": "str",
}
"""What each trial produced; ``outcome`` is ``polygon``, ``not_converged``, ``collision`` or
``failed`` (then ``error`` holds the exception)."""

KEY_COLUMNS: dict[str, str] = {"point": "int", "trial": "int", "seed": "int"}


def _column_type(values: list[Any]) -> str:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return "bool"
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return "int"
    if present and all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return "float"
    return "str"


def column_types(spec: SweepSpec) -> dict[str, str]:
    """Every column of the sweep's table and its type (``int``, ``float``, ``bool``, ``str``)."""
    types = dict(KEY_COLUMNS)
    types.update(CONFIG_COLUMNS)
    points = spec.points()
    for axis in spec.axes:
        if axis not in CONFIG_COLUMNS:
            types[axis] = _column_type([p.overrides.get(axis) for p in points])
    types.update(RESULT_COLUMNS)
    return types


def _lookup(data: dict[str, Any], dotted: str) -> Any:
    section, key = dotted.split(".")
    return data.get(section, {}).get(key)


def _coerce(value: Any, kind: str) -> Any:
    """``value`` as a column of ``kind`` holds it, or None when it cannot (a failed row)."""
    if value is None:
        return None
    try:
        if kind == "int":
            if isinstance(value, int):
                return int(value)
            return int(value) if float(value).is_integer() else None
        if kind == "float":
            number = float(value)
            return None if math.isnan(number) else number
        if kind == "bool":
            return bool(value)
    except (TypeError, ValueError):
        return None
    return str(value)


def config_fields(spec: SweepSpec, point: Point) -> dict[str, Any]:
    """Config columns of a point: from its validated config, else from base + overrides."""
    cfg = spec.point_config(point, strict=False)
    data = cfg.to_dict() if cfg is not None else spec.base
    fields = {name: _lookup(data, name) for name in CONFIG_COLUMNS}
    for axis in spec.axes:
        fields[axis] = point.overrides[axis] if cfg is None else _lookup(data, axis)
    return fields


def _failed(error: BaseException) -> dict[str, Any]:
    text = f"{type(error).__name__}: {error}"
    return {name: None for name in RESULT_COLUMNS} | {"outcome": "failed", "error": text}


def chunk_seeds(spec: SweepSpec) -> dict[tuple[int, int, int], list[int]]:
    """The seed of every trial of every chunk ``(point, start, stop)`` of the sweep."""
    points = spec.points()
    return {
        (p, start, stop): [
            trial_seed(spec.seed, (*points[p].coordinates, k)) for k in range(start, stop)
        ]
        for p, start, stop in spec.chunks()
    }


def run_chunk(spec_dict: dict[str, Any], point_index: int, start: int, stop: int) -> list[dict]:
    """Rows of trials ``start..stop-1`` of point ``point_index`` (see the module docstring)."""
    from circform.sweep.spec import sweep_from_dict

    spec = sweep_from_dict(spec_dict)
    point = spec.points()[point_index]
    types = column_types(spec)
    seeds = [trial_seed(spec.seed, (*point.coordinates, k)) for k in range(start, stop)]
    results: list[dict[str, Any]]
    try:
        cfg = spec.point_config(point)
    except Exception as exc:  # an invalid point: every trial of it fails with the reason
        results = [_failed(exc) for _ in seeds]
    else:
        try:
            results = run_trials(cfg, seeds, collision_distance_m=spec.collision_distance_m)
        except Exception:
            results = []
            for seed in seeds:
                try:
                    results += run_trials(
                        cfg, [seed], collision_distance_m=spec.collision_distance_m
                    )
                except Exception as exc:
                    results.append(_failed(exc))
    fields = config_fields(spec, point)
    rows = []
    for k, (seed, result) in enumerate(zip(seeds, results, strict=True)):
        row = {"point": point.index, "trial": start + k, "seed": seed, **fields}
        row.update({name: result.get(name) for name in RESULT_COLUMNS})
        rows.append({name: _coerce(row.get(name), kind) for name, kind in types.items()})
    return rows


def outcome_label(row: dict[str, Any]) -> str:
    """``{n/d}`` for a converged ring polygon, else ``polygon``, ``not_converged``, ...."""
    n = row["robots.n"]
    return roa_label(row, n if n is None or n == n else None)
