"""Strict, readable JSON for every file circform writes (``summary.json``, tables, studies).

- Standard JSON only: ``NaN``, ``Infinity`` and ``-Infinity`` (which Python's ``json`` writes by
  default and most other readers reject) become ``null``. Where a summary field can be ``null`` its
  meaning is documented with the field (docs/FILES.md): *not defined for this run* (no convergence
  time for a run that did not converge, no finite distance, ...).
- Floats rounded to :data:`SIGNIFICANT_DIGITS` significant digits and printed in their shortest
  form, so a time of ``613 * 0.1`` s is written ``61.3``, not ``61.300000000000004``. Twelve digits
  keep every figure circform computes far below its own error (1e-12 relative at most).
- NumPy scalars and arrays are written as the numbers and lists they hold.
"""

from __future__ import annotations

import json
import math
from typing import Any

SIGNIFICANT_DIGITS = 12


def round_float(value: float, digits: int = SIGNIFICANT_DIGITS) -> float | None:
    """``value`` rounded to ``digits`` significant digits; None when it is not finite."""
    value = float(value)
    if not math.isfinite(value):
        return None
    if value == 0.0:
        return 0.0
    return float(f"{value:.{digits}g}")


def json_ready(data: Any, digits: int = SIGNIFICANT_DIGITS) -> Any:
    """``data`` with floats rounded and non-finite numbers as None, NumPy types as Python ones."""
    if isinstance(data, bool) or data is None or isinstance(data, str):
        return data
    if isinstance(data, int):
        return data
    if isinstance(data, float):
        return round_float(data, digits)
    if isinstance(data, dict):
        return {str(k): json_ready(v, digits) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [json_ready(v, digits) for v in data]
    try:
        import numpy as np
    except ImportError:  # pragma: no cover - numpy is a dependency
        np = None
    if np is not None:
        if isinstance(data, np.bool_):
            return bool(data)
        if isinstance(data, np.integer):
            return int(data)
        if isinstance(data, np.floating):
            return round_float(float(data), digits)
        if isinstance(data, np.ndarray):
            return json_ready(data.tolist(), digits)
    return str(data)


def dumps_strict(data: Any, *, indent: int | None = 2) -> str:
    """Strict JSON text of ``data`` (see the module docstring)."""
    return json.dumps(json_ready(data), indent=indent, allow_nan=False)


def format_number(value: Any, spec: str = ".4g") -> str:
    """A number for a printed line: ``spec`` for floats, ``-`` for None/NaN, ``inf`` kept."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float) and math.isnan(value):
        return "-"
    if isinstance(value, int):
        return str(value)
    try:
        return format(float(value), spec)
    except (TypeError, ValueError):
        return str(value)
