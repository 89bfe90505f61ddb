"""The reference loop in plain NumPy: sensor -> law -> actuator -> plant, recorded.

Every model of a :class:`~circform.sim.problem.Problem` runs here, with any plant. Two
integrators:

- ``"rk4"``: the continuous-time closed loop ``x' = F(x, sat(law(sense(x))))`` by classical RK4
  with step ``dt``; the law is evaluated at every stage. This is the system of the theorems; it
  needs the kinematic unicycle (whose vector field is eq. 15).
- ``"sampled"``: sampled-data control as a robot runs it. Every ``control_dt`` seconds the robot
  measures, computes ``omega`` and holds it (zero-order hold); the plant steps under the held
  command for each ``dt`` (the kinematic unicycle drives the exact arc,
  :func:`circform.dynamics.arc_step`). The sensor is handed the plant's odometry, averaged over
  the steps since the last control update.
"""

from __future__ import annotations

import time

import numpy as np

from circform import stop
from circform.angles import wrap
from circform.dynamics import rk4_step, unicycle_rhs
from circform.plants import CONTACT_DTYPE, no_contacts
from circform.progress import Progress
from circform.sim.observe import Observer, sample
from circform.sim.problem import Problem
from circform.trajectory import Trajectory


def run_numpy(p: Problem, *, observer: Observer | None = None) -> Trajectory:
    """Run ``p`` on the reference path; returns the :class:`~circform.trajectory.Trajectory`.

    ``observer``: called with each recorded :class:`~circform.sim.observe.Sample` as it is
    recorded (:mod:`circform.sim.observe`); it only reads.
    """
    started = time.perf_counter()
    x = p.x0.copy()
    batch, n = x.shape[0], x.shape[1]
    p.sensor.reset(x, p.graph, p.rng, with_range=p.law.needs_range)
    sampled = p.integrator == "sampled"
    if sampled:
        p.plant.reset(x, rng=_plant_stream(p.rng))
    record = p.record_steps()
    t_out = record * p.dt
    xs = np.empty((batch, len(record), n, 3))
    omegas = np.empty((batch, len(record), n))
    speeds = np.empty((batch, len(record), n))
    visible = np.zeros((batch, len(record), n), dtype=np.int32)
    coincident = np.zeros(batch, dtype=np.int64)
    seen = visibility_record(p.sensor, p.graph, (batch, len(record), n))
    mislabeled = identity_record(p.sensor, seen)
    contacts: list[np.ndarray] = []
    status = "ok"
    slot = 0
    omega = np.zeros((batch, n))
    speed = np.full((batch, n), p.v)
    odometry: np.ndarray | None = None
    odometry_sum: np.ndarray | None = None
    odometry_steps = 0
    progress = Progress(p.n_steps, enabled=p.progress, label="simulate")

    def command(t: float, state: np.ndarray, u_prev: np.ndarray | None):
        meas = p.sensor.measure(t, state, u_prev)
        if meas.coincident is not None:
            np.add(coincident, meas.coincident, out=coincident)
        v_act, om = p.actuator.apply(p.v, p.law(meas))
        return v_act, om, meas

    def rhs(t: float, state: np.ndarray) -> np.ndarray:
        v_act, om, _ = command(t, state, None)
        return unicycle_rhs(state, om, v_act)

    for k in range(p.n_steps + 1):
        stop.check()  # a CLI run asked to stop raises here, even if the signal's exception was lost
        t = k * p.dt
        if sampled and k % p.control_every == 0:
            if odometry_steps > 1 and not p.plant.stateless_kinematic:
                odometry = odometry_sum / odometry_steps  # (a kinematic one's is the command)
            speed, omega, meas = command(t, x, odometry)
            odometry_sum, odometry_steps = None, 0
        elif not sampled and k == record[slot]:
            speed, omega, meas = command(t, x, None)
        if k == record[slot]:
            xs[:, slot] = x
            omegas[:, slot] = omega
            speeds[:, slot] = speed
            visible[:, slot] = meas.n_visible
            if seen is not None:
                seen[:, slot] = np.packbits(meas.valid, axis=-1)  # what each robot saw
            if mislabeled is not None:  # ... and which of it was another robot's detection
                mislabeled[:, slot] = np.packbits(meas.mislabeled, axis=-1)
            if observer is not None:
                observer(
                    sample(slot, t_out[slot], xs[:, slot], omegas[:, slot], visible[:, slot],
                           None if seen is None else seen[:, slot],
                           None if mislabeled is None else mislabeled[:, slot])
                )  # fmt: skip
            slot += 1
        if k == p.n_steps:
            break
        if sampled:
            step = p.plant.step(np.stack([speed, omega], axis=-1), p.dt)
            x = step.x
            odometry = step.odometry
            if not p.plant.stateless_kinematic:
                odometry_sum = odometry if odometry_sum is None else odometry_sum + odometry
            odometry_steps += 1
            if step.contacts is not None and len(step.contacts):
                contacts.append(_stamp(step.contacts, t + p.dt))
        else:
            x = rk4_step(rhs, t, x, p.dt)
            x[..., 2] = wrap(x[..., 2])
        if not np.all(np.isfinite(x)):
            status = f"stopped: non-finite state at t = {t + p.dt:.6g} s"
            break
        progress.update(k + 1)
    progress.close()
    if slot < len(record):
        xs, omegas, speeds = xs[:, :slot], omegas[:, :slot], speeds[:, :slot]
        visible, t_out = visible[:, :slot], t_out[:slot]
        seen = None if seen is None else seen[:, :slot]
        mislabeled = None if mislabeled is None else mislabeled[:, :slot]
    return Trajectory(
        t=t_out,
        x=xs,
        omega=omegas,
        n_visible=visible,
        coincident_events=coincident,
        config=p.config,
        status=status,
        wall_time_s=time.perf_counter() - started,
        speed=speeds,
        contacts=np.concatenate(contacts) if contacts else no_contacts(),
        seen=seen,
        mislabeled=mislabeled,
    )


def records_visibility(sensor: object) -> bool:
    """Whether a run records which neighbour slots each robot saw (``Trajectory.seen``): for
    every sensor but the ideal one, whose every graph neighbour is seen (a sensor class may say
    otherwise with a ``records_visibility`` attribute). A compiled backend that runs such a
    sensor must record the same."""
    from circform.sensing import IdealSensor

    return bool(getattr(sensor, "records_visibility", not isinstance(sensor, IdealSensor)))


def visibility_record(sensor: object, graph: object, shape: tuple[int, int, int]):
    """``(B, T, N, ceil(K/8))`` uint8 zeros for the bit-packed visibility masks, or None."""
    if not records_visibility(sensor):
        return None
    slots = graph.neighbor_table().shape[1]
    return np.zeros((*shape, -(-slots // 8)), dtype=np.uint8)


def records_identities(sensor: object) -> bool:
    """Whether a run records which seen slots held another robot's detection
    (``Trajectory.mislabeled``): for sensors that say they can get an identity wrong (a
    ``records_identities`` attribute, e.g. a camera with marker IDs or association). A compiled
    backend that runs such a sensor must record the same."""
    return bool(getattr(sensor, "records_identities", False))


def identity_record(sensor: object, seen: np.ndarray | None) -> np.ndarray | None:
    """Zeros shaped as the visibility record ``seen`` for ``Trajectory.mislabeled``, or None."""
    if seen is None or not records_identities(sensor):
        return None
    return np.zeros_like(seen)


def _plant_stream(rng: np.random.Generator) -> np.random.Generator:
    """The plant's own child of the run's generator, spawned after the sensor's (so a plant that
    draws random numbers leaves the sensor's draws unchanged)."""
    try:
        return rng.spawn(1)[0]
    except (TypeError, ValueError):  # a generator without a SeedSequence cannot spawn
        return rng


def _stamp(rows: np.ndarray, t: float) -> np.ndarray:
    """Plant contact rows with the time ``t`` their step ended."""
    out = np.empty(len(rows), dtype=CONTACT_DTYPE)
    out["t"] = t
    for name in ("trial", "i", "j", "impulse"):
        out[name] = rows[name]
    return out
