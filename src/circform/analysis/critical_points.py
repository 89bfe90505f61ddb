"""Critical points of the complete graph (Section III-B, proof of Theorem 3.3).

Under law (3) on the complete graph, ``w(z) = N/2 |p|^2`` (eq. 5) never increases (eq. 6) and the
trajectories converge to ``{<p, v_i> = 0 for all i}``. Besides the balanced set ``p = 0`` that
set holds the *antipodal* configurations: ``m`` robots at one point of the unit circle and the
other ``N - m`` at the opposite point, ``1 <= m < N/2`` (``p != 0``, ``v_i`` perpendicular to
``p``). The paper shows them unstable by perturbing them: the run leaves and ``w`` falls. This
module builds them, checks they are equilibria of (3), perturbs them and integrates (2)-(3);
:func:`circform.studies.critical_points.perturb_critical_point_unicycles` does the same with
unicycles (15) under the bearing law (17) through :func:`circform.sim.simulate`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from circform.analysis.metrics import lyapunov_w
from circform.errors import ConfigError, require_positive
from circform.graphs import complete
from circform.rotating import rotating_frame_rhs, simulate_rotating_frame


def antipodal_configuration(n: int, m: int) -> np.ndarray:
    """Rotating-frame angles ``(n,)``: robots ``0..m-1`` at ``pi``, the other ``n - m`` at ``0``."""
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 3:
        raise ConfigError("n", n, "need an integer number of robots >= 3")
    if isinstance(m, bool) or not isinstance(m, int | np.integer) or not 1 <= m < n / 2:
        raise ConfigError("m", m, f"antipodal critical points have 1 <= m < n/2 = {n / 2}")
    theta = np.zeros(n)
    theta[:m] = np.pi
    return theta


def antipodal_critical_points(n: int) -> list[tuple[int, np.ndarray]]:
    """Every antipodal configuration ``(m, theta)`` of ``n`` robots, ``1 <= m < n/2``."""
    return [(m, antipodal_configuration(n, m)) for m in range(1, (n + 1) // 2)]


def critical_w(n: int, m: int) -> float:
    """``w = N/2 |p|^2 = (N - 2m)^2 / (2N)`` at the antipodal point (closed form)."""
    return (n - 2 * m) ** 2 / (2 * n)


@dataclass(frozen=True)
class PerturbationRun:
    """A perturbed antipodal point integrated under (2)-(3).

    Attributes:
        n, m: robots and size of the minority cluster.
        t: ``(T,)`` times (s).
        theta: ``(T, n)`` rotating-frame angles.
        w: ``(T,)`` Lyapunov function (5).
        w_critical: ``w`` at the unperturbed point.
        distance: ``(T,)`` largest angular distance (rad) of a robot from its critical position.
        rhs_at_critical: ``max |u_i|`` at the unperturbed point (0: an equilibrium).
    """

    n: int
    m: int
    t: np.ndarray
    theta: np.ndarray
    w: np.ndarray
    w_critical: float
    distance: np.ndarray
    rhs_at_critical: float

    @property
    def w_monotone(self) -> bool:
        """``w`` never rose by more than round-off (eq. 6)."""
        return bool(np.all(np.diff(self.w) <= 1e-9 * max(1.0, self.w_critical)))

    @property
    def left(self) -> bool:
        """The run left the critical point: ``w`` fell below half its critical value and some
        robot moved more than ``pi/4`` from where it started."""
        return bool(self.w[-1] < 0.5 * self.w_critical and self.distance[-1] > np.pi / 4)


def perturb_critical_point(
    n: int,
    m: int,
    *,
    kappa: float = 1.0,
    epsilon: float = 1e-3,
    t_final: float = 30.0,
    dt: float = 0.01,
    seed: int = 0,
) -> PerturbationRun:
    """Perturb the antipodal point ``(n, m)`` by ``epsilon`` rad and integrate (2)-(3) by RK4.

    Args:
        n, m: robots and minority size (``1 <= m < n/2``).
        kappa: gain of (3).
        epsilon: the perturbation: every angle gets ``uniform(-epsilon, epsilon)``.
        t_final, dt: horizon and step (s).
        seed: seed of the perturbation.
    """
    theta_c = antipodal_configuration(n, m)
    kappa = require_positive("kappa", kappa)
    epsilon = require_positive("epsilon", epsilon)
    graph = complete(n)
    rhs_c = float(np.max(np.abs(rotating_frame_rhs(theta_c, kappa, graph))))
    rng = np.random.default_rng(seed)
    theta = theta_c + rng.uniform(-epsilon, epsilon, size=n)
    run = simulate_rotating_frame(theta, graph=graph, kappa=kappa, dt=dt, t_final=t_final)
    t, history = run.t, run.psi[0]
    moved = np.abs(np.angle(np.exp(1j * (history - theta_c)))).max(axis=-1)
    # lyapunov_w takes headings; a common rotation of all angles leaves |p| unchanged
    return PerturbationRun(n, m, t, history, lyapunov_w(history), critical_w(n, m), moved, rhs_c)


def antipodal_unicycle_states(
    n: int, m: int, *, v: float, omega0: float, epsilon: float, seed: int = 0
) -> np.ndarray:
    """``(n, 3)`` poses of the perturbed antipodal point on the circle of radius ``v/omega0``.

    ``z_i = -v_i_perp`` sits at angle ``theta_i - pi/2`` (``omega0 > 0``); every robot circles
    the origin; each angle gets ``uniform(-epsilon, epsilon)`` so that no two robots coincide.
    """
    rng = np.random.default_rng(seed)
    phase = antipodal_configuration(n, m) + rng.uniform(-epsilon, epsilon, size=n)
    radius = v / omega0
    return np.stack([radius * np.cos(phase), radius * np.sin(phase), phase + np.pi / 2], axis=-1)
