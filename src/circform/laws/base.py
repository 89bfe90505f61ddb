"""The law protocol and the terms the paper's laws share.

Each law is a small frozen dataclass. ``law(meas)`` maps :class:`~circform.sensing.Measurements`
to ``omega`` of shape ``(B, N)``; ``law.omega(bearing, valid, range)`` is the same pure function on
arrays with any leading axes, ``(..., K) -> (...)``, which the ROS controller calls for one robot.

Sign convention (see README, "The bearing convention"): ``beta_ij`` is the direction from robot
``i`` to robot ``j`` in ``i``'s body frame, and the balancing term carries ``sgn(omega0)`` so that
clockwise circling balances too.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from circform.errors import ConfigError, require_finite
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
