"""The antipodal critical points of the complete graph, run as unicycles (a study).

The theory (the configurations, ``w`` at them, the rotating-frame perturbation) is
:mod:`circform.analysis.critical_points`; this runs the same perturbation through the simulator.
"""

from __future__ import annotations

import numpy as np

from circform.analysis.critical_points import (
    PerturbationRun,
    antipodal_configuration,
    antipodal_unicycle_states,
    critical_w,
)
from circform.analysis.metrics import lyapunov_w
from circform.graphs import complete
from circform.laws import BearingOnlyLaw
from circform.sim import simulate


def perturb_critical_point_unicycles(
    n: int,
    m: int,
    *,
    v: float = 0.2,
    omega0: float = 0.2,
    kappa: float = 0.1,
    epsilon: float = 1e-3,
    t_final: float = 200.0,
    dt: float = 0.05,
    seed: int = 0,
) -> PerturbationRun:
    """The antipodal point of unicycles under law (17) on the complete graph, perturbed, run by
    :func:`circform.sim.simulate` (RK4). ``theta`` holds the headings."""
    x0 = antipodal_unicycle_states(n, m, v=v, omega0=omega0, epsilon=epsilon, seed=seed)
    law = BearingOnlyLaw(omega0=omega0, kappa=kappa)
    traj = simulate(x0, graph=complete(n), law=law, v=v, dt=dt, t_final=t_final)
    headings = traj.x[0, :, :, 2]
    rotating = headings - omega0 * traj.t[:, None]  # the critical point rotates at omega0
    start = antipodal_configuration(n, m) + np.pi / 2
    moved = np.abs(np.angle(np.exp(1j * (rotating - start)))).max(axis=-1)
    return PerturbationRun(
        n, m, traj.t, headings, lyapunov_w(headings), critical_w(n, m), moved, 0.0
    )
