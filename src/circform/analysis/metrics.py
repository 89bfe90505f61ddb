"""Metrics of formations (Section III) as pure functions of arrays.

States have shape ``(..., N, 3)`` and headings ``(..., N)``: any leading axes (batch, time) pass
through. Notation of the paper: ``z_i = -v_i_perp = (sin theta_i, -cos theta_i)`` is robot ``i``'s
position on the unit circle of the rotating frame, ``p = (1/N) sum z_i``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from circform.errors import (
    ConfigError,
    ConfigTypeError,
    StateError,
    require_finite,
    require_positive,
)
from circform.graphs import Graph
from circform.laws import potential


def finite_array(name: str, value: np.ndarray) -> np.ndarray:
    """``value`` as a float array, or :class:`~circform.errors.StateError` naming ``name`` and
    the first non-finite entry: a metric of a NaN state would be a silent NaN."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise StateError(f"{name}: expected an array of numbers") from None
    if not np.isfinite(a).all():
        index = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
        raise StateError(f"{name}{list(index)}: got {a[index]}; every entry must be finite")
    return a


def finite_states(name: str, value: np.ndarray, *, min_robots: int = 1) -> np.ndarray:
    """:func:`finite_array` of states ``(..., N, 3)`` with ``N >= min_robots``."""
    a = finite_array(name, value)
    if a.ndim < 2 or a.shape[-1] != 3 or a.shape[-2] < min_robots:
        raise StateError(
            f"{name}: got shape {a.shape}; expected states (..., N, 3) with N >= {min_robots}"
        )
    return a


def finite_headings(name: str, value: np.ndarray) -> np.ndarray:
    """:func:`finite_array` of headings ``(..., N)`` with ``N >= 1``."""
    a = finite_array(name, value)
    if a.ndim < 1 or a.shape[-1] == 0:
        raise StateError(f"{name}: got shape {a.shape}; expected headings (..., N) with N >= 1")
    return a


def _check_graph(graph: Graph, x: np.ndarray) -> None:
    if not isinstance(graph, Graph):
        raise ConfigTypeError("graph", type(graph).__name__, "expected a circform.graphs.Graph")
    if graph.n != x.shape[-2]:
        raise StateError(f"x: got {x.shape[-2]} robots; the graph has {graph.n}")


def order_parameter(theta: np.ndarray) -> np.ndarray:
    """``|p| = |(1/N) sum_i exp(i theta_i)|``: 0 balanced (splay), 1 synchronised."""
    theta = finite_headings("theta", theta)
    return np.abs(np.exp(1j * theta).mean(axis=-1))


def lyapunov_w(theta: np.ndarray) -> np.ndarray:
    """Eq. (5): ``w(z) = N/2 |p|^2``, minimised (0) by balanced formations."""
    theta = finite_headings("theta", theta)
    return 0.5 * theta.shape[-1] * order_parameter(theta) ** 2


def ring_s(theta: np.ndarray, graph: Graph) -> np.ndarray:
    """``s(z) = 1/2 z^T (L kron I2) z = sum_{edges ij} (1 - cos(theta_i - theta_j))``.

    The function of the proof of Theorem 3.5, maximised by balanced formations of the ring.
    """
    theta = finite_headings("theta", theta)
    e = graph.undirected_edges()
    return (1.0 - np.cos(theta[..., e[:, 0]] - theta[..., e[:, 1]])).sum(axis=-1)


def circle_centers(x: np.ndarray, v: float, omega0: float) -> np.ndarray:
    """``c_i = r_i + (v/omega0) v_i_perp`` (Fig. 1): circle centres, ``(..., N, 2)``."""
    x = finite_states("x", x)
    omega0 = require_finite("omega0", omega0)
    if omega0 == 0:
        raise ConfigError("omega0", omega0, "must be non-zero: the circle radius is v/|omega0|")
    radius = require_finite("v", v) / omega0
    theta = x[..., 2]
    return np.stack(
        [x[..., 0] - radius * np.sin(theta), x[..., 1] + radius * np.cos(theta)], axis=-1
    )


def center_spread(x: np.ndarray, v: float, omega0: float) -> np.ndarray:
    """Largest distance (m) of a circle centre from the mean centre; 0 when all centres coincide."""
    c = circle_centers(x, v, omega0)
    return np.linalg.norm(c - c.mean(axis=-2, keepdims=True), axis=-1).max(axis=-1)


def potential_energy(x: np.ndarray, graph: Graph, d0: float) -> np.ndarray:
    """Eq. (18) summed over robots: ``f = sum_i sum_{j in N_i} f_ij(|r_ij|)``.

    ``f_ij = d0/r + log r``; each undirected pair counts twice, as in the paper's ``sum_i f_i``.
    """
    x = finite_states("x", x)
    d0 = require_positive("d0", d0)
    _check_graph(graph, x)
    table = graph.neighbor_table()
    slot = table >= 0
    safe = np.where(slot, table, np.arange(graph.n)[:, None])
    xy = x[..., :2]
    diff = xy[..., safe, :] - xy[..., :, None, :]
    rho = np.linalg.norm(diff, axis=-1)
    if np.any(slot & (rho == 0)):  # f = d0/rho is infinite: refuse rather than return inf/NaN
        index = [int(k) for k in np.argwhere(slot & (rho == 0))[0]]
        raise StateError(
            f"x: robots {index[-2]} and {int(table[index[-2], index[-1]])} are at the same point "
            f"(at index {index[:-1]}); the potential d0/|r| is infinite there"
        )
    f = np.where(slot, potential(np.where(slot, rho, 1.0), d0), 0.0)
    return f.sum(axis=(-1, -2))


def min_pairwise_distance(x: np.ndarray) -> np.ndarray:
    """Smallest distance (m) between any two robots, over the last two axes ``(N, 3)``."""
    x = finite_states("x", x, min_robots=2)
    xy = x[..., :2]
    n = xy.shape[-2]
    iu, ju = np.triu_indices(n, k=1)
    return np.linalg.norm(xy[..., iu, :] - xy[..., ju, :], axis=-1).min(axis=-1)


def ring_polygon(theta: np.ndarray, *, tol: float = 1e-2) -> tuple[int | None, float | None]:
    """The polygon ``{N/d}`` of a balanced ring, from the headings of one state ``(N,)``.

    On a common circle the relative heading of consecutive robots equals their relative phase
    ``phi_i = theta_{i+1} - theta_i (mod 2 pi)``. The formation is the polygon ``{N/d}`` when every
    ``phi_i`` equals ``phi0 = 2 pi d / N`` within ``tol`` radians.

    Returns:
        ``(d, phi0)`` with ``d`` in ``1..N-1`` and ``phi0`` in ``[0, 2 pi)``, or ``(None, None)``.
    """
    theta = finite_headings("theta", theta)
    tol = require_positive("tol", tol)
    n = theta.shape[-1]
    phi = np.mod(np.roll(theta, -1) - theta, 2 * np.pi)
    mean = np.angle(np.exp(1j * phi).mean())
    if np.max(np.abs(np.angle(np.exp(1j * (phi - mean))))) > tol:
        return None, None
    phi0 = float(np.mod(mean, 2 * np.pi))
    d_real = phi0 * n / (2 * np.pi)
    d = int(np.round(d_real)) % n
    if abs(d_real - np.round(d_real)) * 2 * np.pi / n > tol or d == 0:
        return None, None
    return d, phi0


@dataclass(frozen=True)
class ConvergenceCriteria:
    """When a formation counts as balanced, and for how long it must stay so.

    A sample is balanced when ``|p| <= order_parameter_tol`` and the centre spread is at most
    ``center_spread_tol_m``. A run has converged when every sample from some time ``t*`` to the
    end is balanced and ``t_end - t* >= dwell_s``; the convergence time is that ``t*``.
    """

    order_parameter_tol: float = 0.02
    center_spread_tol_m: float = 0.02
    dwell_s: float = 5.0

    def __post_init__(self) -> None:
        require_positive("convergence.order_parameter_tol", self.order_parameter_tol)
        require_positive("convergence.center_spread_tol_m", self.center_spread_tol_m)
        require_positive("convergence.dwell_s", self.dwell_s, allow_zero=True)


def convergence(
    t: np.ndarray,
    x: np.ndarray,
    *,
    v: float,
    omega0: float,
    criteria: ConvergenceCriteria | None = None,
) -> dict[str, np.ndarray]:
    """Convergence of each trial of a recorded run.

    Args:
        t: ``(T,)`` sample times.
        x: ``(B, T, N, 3)`` states.
        v, omega0: speed and nominal turn rate (define the circle centres).
        criteria: tolerances and dwell (defaults of :class:`ConvergenceCriteria`).

    Returns:
        dict of ``(B,)`` arrays: ``converged`` (bool), ``convergence_time_s`` (NaN when not
        converged), and ``(B, T)`` arrays ``order_parameter`` and ``center_spread_m``.
    """
    criteria = criteria or ConvergenceCriteria()
    t = finite_array("t", t)
    x = finite_array("x", x)
    p = order_parameter(x[..., 2])
    spread = center_spread(x, v, omega0)
    ok = (p <= criteria.order_parameter_tol) & (spread <= criteria.center_spread_tol_m)
    # index of the first sample of the final run of balanced samples
    bad_after = np.flip(np.cumsum(np.flip(~ok, axis=-1), axis=-1), axis=-1)
    tail = bad_after == 0
    first = np.where(tail.any(axis=-1), np.argmax(tail, axis=-1), len(t) - 1)
    t_star = t[first]
    converged = tail.any(axis=-1) & (t[-1] - t_star >= criteria.dwell_s)
    return {
        "converged": converged,
        "convergence_time_s": np.where(converged, t_star, np.nan),
        "order_parameter": p,
        "center_spread_m": spread,
    }
