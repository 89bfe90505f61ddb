"""Law (17): bearing-only balancing."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from circform.errors import require_positive
from circform.laws.base import (
    BaseLaw,
    balancing_term,
    check_omega0,
    law_from_signature,
)


@dataclass(frozen=True)
class BearingOnlyLaw(BaseLaw):
    """Eq. (17): ``omega_i = omega0 - sgn(omega0) kappa sum_{j in N_i} cos(beta_ij)``.

    Attributes:
        omega0: nominal turn rate (rad/s); circle radius ``v/|omega0|``; sign sets the direction.
        kappa: balancing gain ``kappa > 0`` (rad/s).
    """

    omega0: float
    kappa: float
    needs_range = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "omega0", check_omega0(self.omega0))
        object.__setattr__(self, "kappa", require_positive("law.kappa", self.kappa))

    @classmethod
    def from_config(cls, params: dict[str, Any], ctx: Any) -> BearingOnlyLaw:
        """``[law] kind = "bearing_only"``: ``omega0``, ``kappa``."""
        return law_from_signature(cls, params)

    def _omega(
        self, bearing: np.ndarray, valid: np.ndarray, range: np.ndarray | None = None
    ) -> np.ndarray:
        return self.omega0 + balancing_term(bearing, valid, self.omega0, self.kappa)

    def describe(self) -> dict:
        return {"kind": "bearing_only", "omega0": self.omega0, "kappa": self.kappa}
