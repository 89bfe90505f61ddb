"""The law protocol and the terms the paper's laws share.

Each law is a small frozen dataclass. ``law(meas)`` maps :class:`~circform.sensing.Measurements`
to ``omega`` of shape ``(B, N)``; ``law.omega(bearing, valid, range)`` is the same pure function on
arrays with any leading axes, ``(..., K) -> (...)``, which the ROS controller calls for one robot.
The shipped laws subclass :class:`BaseLaw`, which writes both once: ``omega`` checks the arrays
(:func:`check_measurements`) and ``law(meas)`` does not (the simulator's sensors are trusted);
both call the law's own unchecked ``_omega(bearing, valid, range)``, so they give the same bits.

Sign convention (see README, "The bearing convention"): ``beta_ij`` is the direction from robot
``i`` to robot ``j`` in ``i``'s body frame, and the balancing term carries ``sgn(omega0)`` so that
clockwise circling balances too.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar, Protocol

import numpy as np

from circform.errors import (
    ConfigError,
    ConfigTypeError,
    StateError,
    require_finite,
    short_repr,
)
from circform.laws.registry import LAWS
from circform.registry import build_from_signature
from circform.sensing.base import Measurements


class Law(Protocol):
    """What the simulator, the ROS controller and the physics bridge call."""

    needs_range: bool
    omega0: float

    def __call__(self, meas: Measurements) -> np.ndarray: ...

    def omega(
        self, bearing: np.ndarray, valid: np.ndarray, range: np.ndarray | None = None
    ) -> np.ndarray: ...

    def describe(self) -> dict: ...


class BaseLaw(ABC):
    """The shell every shipped law shares: a checked ``omega`` and an unchecked ``law(meas)``.

    A subclass (a frozen dataclass) sets ``needs_range`` and writes ``_omega(bearing, valid,
    range)`` on arrays ``(..., K) -> (...)``. ``range_slots_checked = False`` lets a valid slot
    carry no usable range (a camera detection whose monocular range is missing: ``inf``, NaN or
    ``<= 0``), which the law's ``_omega`` must then handle itself; the array's type and shape are
    still checked.
    """

    needs_range: ClassVar[bool] = False
    range_slots_checked: ClassVar[bool] = True

    def omega(
        self, bearing: np.ndarray, valid: np.ndarray, range: np.ndarray | None = None
    ) -> np.ndarray:
        """Turn rate (rad/s) ``(...)`` from ``(..., K)`` bearings, validity and ranges.

        The arrays are checked (:func:`check_measurements`): a wrong type, shape or a non-finite
        measurement in a valid slot is a circform error naming the array, never a NaN rate."""
        bearing, valid, range = check_measurements(
            bearing,
            valid,
            range,
            needs_range=self.needs_range,
            check_range_slots=self.range_slots_checked,
        )
        return self._omega(bearing, valid, range)

    def __call__(self, meas: Measurements) -> np.ndarray:
        """``(B, N)`` turn rates from the simulator's measurements (unchecked core)."""
        return self._omega(meas.bearing, meas.valid, meas.range)

    @abstractmethod
    def _omega(
        self, bearing: np.ndarray, valid: np.ndarray, range: np.ndarray | None = None
    ) -> np.ndarray:
        """The law on trusted arrays ``(..., K) -> (...)``; ``range`` unused without ranges."""


def _real_array(field: str, value: Any) -> np.ndarray:
    """``value`` as a float array if it holds real numbers, else :class:`ConfigTypeError`."""
    try:
        arr = np.asarray(value)
    except ValueError:  # a ragged list
        raise ConfigTypeError(
            field, short_repr(value), "expected an array of real numbers"
        ) from None
    if arr.dtype.kind not in "iuf" or arr.ndim == 0:
        raise ConfigTypeError(
            field,
            short_repr(value),
            f"expected an array (..., K) of real numbers, not {arr.dtype} of shape {arr.shape}",
        )
    return arr.astype(float, copy=False)


def check_measurements(
    bearing: Any,
    valid: Any,
    range: Any = None,
    *,
    needs_range: bool = False,
    check_range_slots: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The arrays of a direct ``law.omega(bearing, valid, range)`` call, checked.

    ``bearing`` is ``(..., K)`` real (radians), ``valid`` a boolean array of the same shape,
    ``range`` (when the law needs it) real of the same shape; every *valid* slot holds a finite
    bearing and a finite range > 0 (what an invalid slot holds is ignored). A wrong type or shape
    is a :class:`ConfigTypeError` / :class:`ConfigError`, a NaN or infinite measurement in a
    valid slot a :class:`StateError` naming the array, the value and its index, never a NaN turn
    rate. ``check_range_slots=False`` checks only the range array's type and shape (for a law
    that treats a valid slot without a usable range itself). The simulator calls the laws'
    unchecked core (its sensors are trusted)."""
    bearing = _real_array("bearing", bearing)
    if valid is None or np.asarray(valid).dtype != bool:
        kind = None if valid is None else np.asarray(valid).dtype
        raise ConfigTypeError("valid", short_repr(valid), f"expected a boolean array, not {kind}")
    valid = np.asarray(valid)
    if valid.shape != bearing.shape:
        raise ConfigError("valid", f"shape {valid.shape}", f"must be bearing's {bearing.shape}")
    _finite_where("bearing", bearing, valid)
    if not needs_range:
        return bearing, valid, None
    if range is None:
        raise ConfigError("range", None, "this law needs ranges (metres) of the valid slots")
    range = _real_array("range", range)
    if range.shape != bearing.shape:
        raise ConfigError("range", f"shape {range.shape}", f"must be bearing's {bearing.shape}")
    if not check_range_slots:
        return bearing, valid, range
    _finite_where("range", range, valid)
    bad = valid & ~(range > 0)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise StateError(
            f"range: got {float(range[index])!r} at index {list(index)}; a valid slot's range "
            "must be > 0 metres"
        )
    return bearing, valid, range


def _finite_where(field: str, arr: np.ndarray, valid: np.ndarray) -> None:
    bad = valid & ~np.isfinite(arr)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise StateError(
            f"{field}: got {float(arr[index])!r} at index {list(index)}; a valid slot must hold "
            "a finite measurement (mark a missing one invalid)"
        )


def law_from_signature(cls: Any, params: dict[str, Any]) -> Any:
    """A law built from its ``[law]`` section by its constructor's keyword arguments."""
    return build_from_signature(cls, params, section="law", kind=LAWS.name_of(cls))


def check_omega0(omega0: float) -> float:
    value = require_finite("law.omega0", omega0)
    if value == 0.0:
        raise ConfigError("law.omega0", omega0, "must be non-zero: the circle radius is v/|omega0|")
    return value


def balancing_term(bearing: np.ndarray, valid: np.ndarray, omega0: float, kappa: float):
    """``-sgn(omega0) kappa sum_j cos(beta_ij)`` over valid slots: ``u_i`` of eq. (17)."""
    cos_sum = np.where(valid, np.cos(bearing), 0.0).sum(axis=-1)
    return -np.sign(omega0) * kappa * cos_sum


def potential(rho: np.ndarray, d0: float) -> np.ndarray:
    """Pair potential ``f_ij = d0/|r_ij| + log|r_ij|`` (Section IV); minimum at ``rho = d0``."""
    rho = np.asarray(rho, dtype=float)
    return d0 / rho + np.log(rho)


def potential_gradient_norm(rho: np.ndarray, d0: float) -> np.ndarray:
    """``mu_ij = 1/|r_ij| - d0/|r_ij|^2`` (eq. 19), signed: negative repels, positive attracts."""
    rho = np.asarray(rho, dtype=float)
    return 1.0 / rho - d0 / rho**2
