"""The rotating-frame system (2) under the balancing law (3): the model of the theorems.

In the frame rotating at ``omega0`` each robot is a unit vector ``z_i = (cos psi_i, sin psi_i)``
with velocity direction ``v_i = J z_i``; (2) reads ``z_i' = v_i u_i``, i.e. ``psi_i' = u_i``, and
(3) is ``u_i = -kappa sum_j <v_i, q_ij>``, ``q_ij = (z_j - z_i)/|z_j - z_i|``
(:func:`rotating_frame_law`, in phases :func:`rotating_frame_rhs`). This module is the one home
of that system; it integrates ``psi`` by RK4 (phase wrapped
to ``(-pi, pi]`` after each step). ``backend="numpy"`` is the reference; ``"auto"`` (default) and
``"numba"`` use :mod:`circform.fast.rotating`, which agrees with it to 1e-12.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from circform.angles import wrap
from circform.dynamics import rk4_step
from circform.errors import ConfigError, StateError, require_positive
from circform.graphs import Graph
from circform.sensing.base import COINCIDENT_DISTANCE


def rotating_frame_law(z: np.ndarray, kappa: float, graph: Graph) -> np.ndarray:
    """Eq. (3) in the rotating frame: ``u_i = -kappa sum_{j in N_i} <v_i, q_ij>``.

    ``z_i = omega0 (r_i - c_i) = -v_i_perp`` are unit vectors, ``v_i = J z_i`` (rotation by +90
    degrees), ``q_ij = (z_j - z_i)/|z_j - z_i|``. Coincident ``z`` give no term.

    Args:
        z: ``(B, N, 2)`` unit vectors.
        kappa: gain ``> 0``.
        graph: connectivity graph.

    Returns:
        ``u``: ``(B, N)``.
    """
    kappa = require_positive("law.kappa", kappa)
    z = np.asarray(z, dtype=float)
    table = graph.neighbor_table()
    slot = table >= 0
    safe = np.where(slot, table, np.arange(graph.n)[:, None])
    diff = z[:, safe, :] - z[:, :, None, :]
    dist = np.linalg.norm(diff, axis=-1)
    ok = slot[None] & (dist > COINCIDENT_DISTANCE)
    v = np.stack([-z[..., 1], z[..., 0]], axis=-1)
    inner = np.einsum("bnkc,bnc->bnk", diff, v) / np.where(ok, dist, 1.0)
    return -kappa * np.where(ok, inner, 0.0).sum(axis=-1)


@dataclass(frozen=True, eq=False)
class PhaseRun:
    """Phases ``psi (B, T, N)`` and inputs ``u (B, T, N)`` of (2)-(3) at times ``t (T,)``."""

    t: np.ndarray
    psi: np.ndarray
    u: np.ndarray

    @property
    def z(self) -> np.ndarray:
        """``(B, T, N, 2)`` unit vectors ``z_i``."""
        return np.stack([np.cos(self.psi), np.sin(self.psi)], axis=-1)


def rotating_frame_rhs(psi: np.ndarray, kappa: float, graph: Graph) -> np.ndarray:
    """Eqs. (2)-(3) in phases: ``psi_i' = u_i = -kappa sum_j <v_i, q_ij>``, ``z_i = e^(i psi_i)``.

    ``psi`` is ``(..., N)``; returns ``u`` of the same shape. The theory (Jacobians of the ring
    equilibria, the critical points of the complete graph) and :func:`simulate_rotating_frame`
    use this one function; :mod:`circform.fast.rotating` is its compiled twin.
    """
    psi = np.asarray(psi, dtype=float)
    z = np.stack([np.cos(psi), np.sin(psi)], axis=-1).reshape(-1, graph.n, 2)
    return rotating_frame_law(z, kappa, graph).reshape(psi.shape)


def simulate_rotating_frame(
    psi0: Any,
    *,
    graph: Graph,
    kappa: float,
    dt: float,
    t_final: float,
    record_every: int = 1,
    backend: str = "auto",
) -> PhaseRun:
    """Integrate ``psi' = u(psi)`` of (2)-(3) by RK4.

    Args:
        psi0: ``(B, N)`` or ``(N,)`` initial phases (radians); equal phases are allowed
            (coincident ``z`` contribute nothing).
        graph: connectivity graph.
        kappa: gain ``> 0`` of (3).
        dt: RK4 step; t_final: duration (rounded up to whole steps), seconds.
        record_every: keep every ``record_every``-th step (and the last).
        backend: ``"auto"``, ``"numba"`` or ``"numpy"`` (reference).
    """
    psi = np.array(psi0, dtype=np.float64)
    if psi.ndim == 1:
        psi = psi[None]
    if psi.ndim != 2 or psi.shape[1] != graph.n:
        raise StateError(f"psi0: got shape {psi.shape}; expected (B, {graph.n})")
    if not np.all(np.isfinite(psi)):
        raise StateError("psi0: every phase must be finite")
    kappa = require_positive("kappa", kappa)
    dt = require_positive("dt", dt)
    n_steps = max(1, math.ceil(require_positive("t_final", t_final) / dt - 1e-9))
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        raise ConfigError("record_every", record_every, "must be an integer >= 1")
    rec = np.arange(0, n_steps + 1, record_every)
    if rec[-1] != n_steps:
        rec = np.append(rec, n_steps)
    psi = wrap(psi)
    if backend in ("auto", "numba"):
        from circform.fast.rotating import run_rotating

        t, psis, us = run_rotating(psi, graph, kappa, dt, n_steps, rec)
        return PhaseRun(t, psis, us)
    if backend != "numpy":
        raise ConfigError("backend", backend, "allowed: auto, numba, numpy")
    psis = np.empty((psi.shape[0], len(rec), graph.n))
    us = np.empty_like(psis)
    slot = 0
    for k in range(n_steps + 1):
        if k == rec[slot]:
            psis[:, slot] = psi
            us[:, slot] = rotating_frame_rhs(psi, kappa, graph)
            slot += 1
        if k == n_steps:
            break
        psi = wrap(rk4_step(lambda _t, p: rotating_frame_rhs(p, kappa, graph), k * dt, psi, dt))
    return PhaseRun(rec * dt, psis, us)
