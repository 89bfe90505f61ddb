"""Anonymous bearing pursuit: a balancing law for cameras with a narrow field of view.

The law of the paper's future work (Section VI): every robot steers on the bearing of one
robot it sees, the *first one counter-clockwise from a cut direction* (for ``omega0 > 0``; the
mirror image for ``omega0 < 0``), and turns so that this robot sits at ``pi/N``::

    omega_i = omega0 + kappa wrap(beta_i* - pi/N)         if robot i sees anyone,
    omega_i = omega_search                                otherwise,
    beta_i* = the seen bearing beta that minimises (beta - cut) mod 2 pi

On the counter-clockwise balanced circle, the regular polygon ``{N/1}`` of radius ``v/omega0``,
robot ``i + 1`` (the next one ahead) is seen at bearing ``pi/N`` and every other robot at
``k pi/N``, ``k = 2..N-1``: with the cut behind-right (``-90 deg``) the first one counter-clockwise
from it is robot ``i + 1``, the command is ``omega0`` and the polygon is an equilibrium. It needs no
identities (the camera's anonymous detections suffice), no ranges, and only a camera that sees
the direction ``pi/N`` (36 deg for five robots): a 60 deg pinhole yawed by ``pi/N`` does.

Which robot is pursued changes with the state; near the polygon it is always ``i + 1`` (as long as
the field of view holds ``pi/N`` and the cut is away from ``(0, pi)``), so the local dynamics are
those of cyclic pursuit on the directed ring, linearised in
:mod:`circform.analysis.pursuit_theory`: stable for ``kappa`` above a threshold (``N = 5``,
``v = omega0 = 0.2``: between 0.05 and 0.1), fastest near ``kappa = 0.5``.

**The error's branch cut** (``error``). ``"wrap"`` (the default) wraps ``beta* - pi/N`` to ``(-pi,
pi]``: the short way round, whatever the camera sees. ``"arc"`` measures it on the arc on which
the target is chosen, counter-clockwise from the cut: ``e = ((beta* - cut) mod 2 pi) + cut -
pi/N`` (mirrored for ``omega0 < 0``), in ``[cut - pi/N, cut - pi/N + 2 pi)``. The two agree for
``beta*`` from the cut to ``pi/N + pi``, so near the polygon (pursued robot at ``pi/N``) they are
the same law with the same linearisation. They differ for a robot seen between ``pi/N - pi`` and
the cut (behind-right, -144 to -90 deg for N = 5): "wrap" turns right, towards it, "arc" left, the
long way round. With a limited lens whose blind sector holds the cut, "arc" always turns the
pursued robot through the image towards ``pi/N``, never out through the image edge it is seen at;
"wrap" turns a robot seen at the image's counter-clockwise edge beyond ``pi/N + pi`` out of view,
and the search turn brings it back: the robot chatters at that edge, which can hold a whole group
in a straight-moving, synchronised lock (docs/CAMERAS.md, "Why the wide lenses dipped").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from circform.angles import wrap
from circform.errors import ConfigError, require_finite, require_positive
from circform.laws.base import BaseLaw
from circform.registry import take_params

ERRORS = ("wrap", "arc")


@dataclass(frozen=True)
class BearingPursuitLaw(BaseLaw):
    """Anonymous bearing pursuit (module docstring).

    Attributes:
        omega0: nominal turn rate, rad/s (radius ``v/|omega0|``; the sign sets the direction).
        kappa: pursuit gain, rad/s per rad of bearing error.
        n: number of robots (the pursued robot's bearing at the polygon is ``pi/n``).
        cut_deg: direction (body frame, degrees) from which the first robot counter-clockwise is
            pursued; mirrored for ``omega0 < 0``.
        omega_search: turn rate while nobody is seen, rad/s (None: ``omega0``).
        error: ``"wrap"`` or ``"arc"``: where the bearing error has its branch cut (module
            docstring).
    """

    omega0: float
    kappa: float
    n: int
    cut_deg: float = -90.0
    omega_search: float | None = None
    error: str = "wrap"
    needs_range = False

    def __post_init__(self) -> None:
        omega0 = require_finite("law.omega0", self.omega0)
        if omega0 == 0:
            raise ConfigError("law.omega0", self.omega0, "must be non-zero: radius v/|omega0|")
        object.__setattr__(self, "omega0", omega0)
        object.__setattr__(self, "kappa", require_positive("law.kappa", self.kappa))
        n = self.n
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 2:
            raise ConfigError("law.n", n, "an integer number of robots >= 2")
        object.__setattr__(self, "n", int(n))
        object.__setattr__(self, "cut_deg", require_finite("law.cut_deg", self.cut_deg))
        if self.omega_search is not None:
            search = require_finite("law.omega_search", self.omega_search)
            object.__setattr__(self, "omega_search", search)
        if self.error not in ERRORS:
            raise ConfigError("law.error", self.error, f"allowed: {', '.join(ERRORS)}")

    @classmethod
    def from_config(cls, params: dict[str, Any], ctx: Any) -> BearingPursuitLaw:
        """``[law] kind = "bearing_pursuit"``: ``omega0``, ``kappa``, ``cut_deg``,
        ``omega_search``, ``error``; ``n`` is the run's ``robots.n`` (given explicitly only
        without a run config, e.g. by a ROS controller, or equal to it)."""
        p = take_params(
            params,
            "law",
            "bearing_pursuit",
            ("omega0", "kappa", "cut_deg", "omega_search", "error", "n"),
            required=("omega0", "kappa"),
        )
        n_run = getattr(ctx, "n", None)
        if "n" in p and n_run is not None and p["n"] != n_run:
            raise ConfigError("law.n", p["n"], f"is robots.n = {n_run} (leave it out)")
        if "n" not in p:
            if n_run is None:
                raise ConfigError("law.n", None, "required without a run config")
            p["n"] = n_run
        return cls(**p)

    @property
    def target_bearing(self) -> float:
        """Bearing of the pursued robot at the balanced polygon, ``sgn(omega0) pi/n``."""
        return math.copysign(math.pi / self.n, self.omega0)

    def pursued(self, bearing: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pursued bearing ``(...)`` and whether there is one, from ``(..., K)`` slots."""
        s = math.copysign(1.0, self.omega0)
        key = np.mod(s * np.asarray(bearing) - math.radians(self.cut_deg), 2 * math.pi)
        key = np.where(valid, key, np.inf)
        k = np.argmin(key, axis=-1)[..., None]
        return np.take_along_axis(bearing, k, -1)[..., 0], np.any(valid, axis=-1)

    def _omega(
        self, bearing: np.ndarray, valid: np.ndarray, range: np.ndarray | None = None
    ) -> np.ndarray:
        """Pursuit turn rate from ``(..., K)`` bearings and validity (slot order irrelevant)."""
        bearing = np.asarray(bearing, dtype=float)
        valid = np.asarray(valid, dtype=bool)
        if bearing.shape[-1] == 0:
            return np.full(bearing.shape[:-1], self.search_rate)
        target, seen = self.pursued(bearing, valid)
        steer = self.omega0 + self.kappa * self.bearing_error(target)
        return np.where(seen, steer, self.search_rate)

    def bearing_error(self, target: np.ndarray) -> np.ndarray:
        """The pursued bearing's error from ``sgn(omega0) pi/N``, with the branch cut that
        ``error`` names (module docstring)."""
        if self.error == "wrap":
            return wrap(target - self.target_bearing)
        s = math.copysign(1.0, self.omega0)
        cut = math.radians(self.cut_deg)
        arc = np.mod(s * np.asarray(target) - cut, 2 * math.pi) + cut
        return s * arc - self.target_bearing

    @property
    def search_rate(self) -> float:
        return self.omega0 if self.omega_search is None else self.omega_search

    def describe(self) -> dict:
        return {
            "kind": "bearing_pursuit",
            "omega0": self.omega0,
            "kappa": self.kappa,
            "n": self.n,
            "cut_deg": self.cut_deg,
            "omega_search": self.omega_search,
            "error": self.error,
        }
