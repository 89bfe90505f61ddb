"""Memory of unseen robots carried by odometry, for pursuit with avoidance: does it cut contacts?

    python bench/camera_fov_memory.py                  # 60, 90, 120 deg, 200 seeds (minutes)
    python bench/camera_fov_memory.py --fov 90 --seeds 40 --memory-s 3

An experiment, not a shipped option. The ``avoid_arc`` case of ``bench/camera_fov.py`` (same
starts, noise, camera, mounting and criterion) with a memory between camera and law:

- every robot remembers the robots it saw within ``2 d_s`` (1.7 m), as points in its own body
  frame (from the bearing and the monocular range);
- between images it moves them by its own odometry (the applied ``v``, ``omega`` over the control
  period, the exact arc), as if the remembered robot stood still (its heading is unknown: a
  camera gives no heading, and two noisy monocular fixes do not give a usable velocity);
- a remembered point is dropped after ``memory_s`` seconds, or as soon as it lies inside the field
  of view (had the robot been there it would be seen: it is either among the new detections or
  gone); the new detections are remembered in its place;
- the law pursues only what the camera sees now, and adds the repulsive turn of every seen and
  every remembered robot (the remembered ones at their dead-reckoned bearing and distance).

At the balanced polygon nothing leaves the field of view, so the memory stays empty there and
the equilibrium and linearisation are the law's. The contacts counted as in ``camera_fov.py``
(two bodies closer than 0.3 m at a 1 s sample); with ``--diagnose`` also, for every pair's first
contact in a trial, whether either robot saw the other at that moment, had seen it within the 5 s
before (memory could have known), or had not (no memory helps).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import camera_fov as cf  # noqa: E402

from circform.analysis.metrics import convergence  # noqa: E402
from circform.graphs import complete  # noqa: E402
from circform.laws.pursuit_avoidance import PursuitAvoidanceLaw  # noqa: E402
from circform.sensing.base import Measurements  # noqa: E402
from circform.sensing.camera import CameraSensor  # noqa: E402
from circform.sensing.camera_view import camera_view  # noqa: E402
from circform.sim import random_initial_states, simulate  # noqa: E402
from circform.studies.roa import wilson_interval  # noqa: E402

REMEMBERED = -2
"""Slot label (``Measurements.neighbors``) of a remembered robot."""


class MemoryCamera:
    """An anonymous camera sensor plus a memory of the robots it saw (module docstring)."""

    records_visibility = False

    def __init__(self, inner: CameraSensor, memory_s: float, store_m: float) -> None:
        self.inner = inner
        self.memory_s = memory_s
        self.store_m = store_m
        self.stateless = False

    def reset(self, x0, graph, rng=None, *, with_range: bool) -> None:
        self.inner.reset(x0, graph, rng, with_range=True)
        b, n = x0.shape[0], x0.shape[1]
        self.cap = 2 * (n - 1)
        self.pos = np.zeros((b, n, self.cap, 2))
        self.age = np.full((b, n, self.cap), np.inf)
        self.t_prev = None

    def measure(self, t: float, x: np.ndarray, u_applied: np.ndarray | None = None):
        now = self.inner.measure(t, x, u_applied)
        cam = self.inner.camera
        if self.t_prev is not None and u_applied is not None:
            dt = t - self.t_prev
            v, om = u_applied[..., 0], u_applied[..., 1]
            turn = om * dt
            small = np.abs(turn) < 1e-9
            safe = np.where(small, 1.0, om)
            fwd = np.where(small, v * dt, v / safe * np.sin(turn))
            lat = np.where(small, 0.5 * v * dt * turn, v / safe * (1.0 - np.cos(turn)))
            px = self.pos[..., 0] - fwd[..., None]
            py = self.pos[..., 1] - lat[..., None]
            c, s = np.cos(turn)[..., None], np.sin(turn)[..., None]
            self.pos = np.stack([c * px + s * py, -s * px + c * py], axis=-1)
            self.age = self.age + dt
        self.t_prev = t
        kept_pos = self.pos
        bearing_m = np.arctan2(kept_pos[..., 1], kept_pos[..., 0])
        if cam.full_circle:
            in_view = np.ones(self.age.shape, dtype=bool)
        else:
            in_view = np.abs(np.angle(np.exp(1j * (bearing_m - cam.yaw)))) <= 0.5 * cam.fov
        keep = (self.age <= self.memory_s) & ~in_view
        # the new detections join the memory (age 0), the kept points stay; youngest first
        close = now.valid & (now.range < self.store_m)
        rho_now = np.where(close, now.range, 0.0)
        new_pos = np.stack([rho_now * np.cos(now.bearing), rho_now * np.sin(now.bearing)], -1)
        pos = np.concatenate([new_pos, kept_pos], axis=-2)
        age = np.concatenate([np.where(close, 0.0, np.inf), np.where(keep, self.age, np.inf)], -1)
        order = np.argsort(age, axis=-1, kind="stable")[..., : self.cap]
        self.age = np.take_along_axis(age, order, -1)
        self.pos = np.take_along_axis(pos, order[..., None], -2)
        # out: what the camera sees now, then the remembered robots out of view
        n = x.shape[1]
        table = np.concatenate(
            [now.neighbors, np.full((n, self.cap), REMEMBERED, dtype=np.int64)], axis=-1
        )
        return Measurements(
            np.concatenate([now.bearing, np.where(keep, bearing_m, 0.0)], -1),
            np.concatenate([now.valid, keep], -1),
            np.concatenate([now.range, np.where(keep, np.hypot(*kept_pos.T).T, np.inf)], -1),
            table,
            now.coincident,
        )

    def describe(self) -> dict:
        return {**self.inner.describe(), "memory_s": self.memory_s}


@dataclass(frozen=True)
class MemoryAvoidanceLaw(PursuitAvoidanceLaw):
    """Pursues what the camera sees now; repels from seen and remembered robots."""

    def __call__(self, meas: Measurements) -> np.ndarray:
        remembered = np.broadcast_to(meas.neighbors == REMEMBERED, meas.valid.shape)
        seen_now = meas.valid & ~remembered
        base = self.pursuit.omega(meas.bearing, seen_now)
        return base + self.avoidance(meas.bearing, meas.valid, meas.range)


def contact_kinds(x: np.ndarray, cam, window_steps: int = 50) -> dict:
    """Every pair's first contact per trial (1 s samples of 0.1 s records ``x``): seen by either
    robot then, seen within the ``window_steps`` records before, or not."""
    kinds = {"seen_then": 0, "seen_before_lost": 0, "not_seen_5s": 0}
    for b in range(x.shape[0]):
        xy = x[b, ::10, :, :2]
        d = np.linalg.norm(xy[:, :, None] - xy[:, None], axis=-1)
        d[:, np.arange(cf.N), np.arange(cf.N)] = np.inf
        first: dict = {}
        for k, i, j in np.argwhere(d < 2 * cf.BODY):
            if i < j and (i, j) not in first:
                first[(i, j)] = k
        for (i, j), k in first.items():
            hi = int(k) * 10
            vis = camera_view(x[b, max(0, hi - window_steps) : hi + 1], cam).visible
            if vis[-1, i, j] or vis[-1, j, i]:
                kinds["seen_then"] += 1
            elif vis[:-1, i, j].any() or vis[:-1, j, i].any():
                kinds["seen_before_lost"] += 1
            else:
                kinds["not_seen_5s"] += 1
    return kinds


def run_point(fov: float, seeds: int, memory_s: float, diagnose: bool) -> dict:
    base = cf.AVOID_ARC_LAW
    law = MemoryAvoidanceLaw(
        base.omega0, base.kappa, base.n, safety_m=base.safety_m, kappa_c=base.kappa_c,
        omega_search=base.omega_search, error=base.error,
    )  # fmt: skip
    yaw = cf.avoid_yaw(fov)
    cam = cf.camera_for(fov, yaw)
    sensor = CameraSensor(cam, identity="anonymous")
    if memory_s > 0:
        sensor = MemoryCamera(sensor, memory_s, 2 * base.safety_m)
    x0 = random_initial_states(
        np.random.default_rng(2026), seeds, cf.N, arena=3.0, min_separation=0.4
    )
    started = time.perf_counter()
    traj = simulate(
        x0, graph=complete(cf.N), law=law, v=cf.V, dt=cf.DT, t_final=cf.T_FINAL,
        integrator="sampled", control_dt=cf.DT, omega_max=1.5, sensor=sensor,
        record_every=1 if diagnose else 10, rng=np.random.default_rng(7), backend="numpy",
    )  # fmt: skip
    wall = time.perf_counter() - started
    every = 10 if diagnose else 1
    t, x = traj.t[::every], traj.x[:, ::every]
    conv = convergence(t, x, v=cf.V, omega0=cf.OMEGA0, criteria=cf.CRITERIA)
    ok = conv["converged"]
    xy = x[..., :2]
    d = np.linalg.norm(xy[:, :, :, None] - xy[:, :, None, :], axis=-1)
    d[..., np.arange(cf.N), np.arange(cf.N)] = np.inf
    close = d.min(axis=(2, 3)) < 2 * cf.BODY  # (B, T)
    touched = close.any(axis=-1)
    first_s = t[np.argmax(close, axis=-1)][touched]
    k, c = int(ok.sum()), int(touched.sum())
    row = {
        "fov_deg": fov,
        "memory_s": memory_s,
        "seeds": seeds,
        "balanced": k,
        "rate": k / seeds,
        "wilson95": list(wilson_interval(k, seeds)),
        "median_time_s": float(np.median(conv["convergence_time_s"][ok])) if k else None,
        "touched": c,
        "touched_rate": c / seeds,
        "touched_wilson95": list(wilson_interval(c, seeds)),
        "touched_trials": [int(b) for b in np.flatnonzero(touched)],
        "first_contact_s": [float(f) for f in first_s],
        "first_contact_within_10s": int((first_s <= 10.0).sum()),
        "wall_s": wall,
        "load": os.getloadavg()[0],
    }
    if diagnose:
        row["contact_kinds"] = contact_kinds(traj.x, cam)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fov", default="60,90,120")
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--memory-s", default="0,3", help="memory lengths (0: no memory)")
    ap.add_argument("--diagnose", action="store_true", help="classify the contacts (0.1 s records)")
    ap.add_argument("--out", default="bench/results/camera_fov_memory.json")
    args = ap.parse_args()
    rows = []
    for fov in (float(f) for f in args.fov.split(",")):
        for memory in (float(m) for m in args.memory_s.split(",")):
            row = run_point(fov, args.seeds, memory, args.diagnose)
            rows.append(row)
            lo, hi = row["wilson95"]
            clo, chi = row["touched_wilson95"]
            print(
                f"fov={fov:5.0f} memory={memory:4.1f}s balanced={row['rate']:.3f} "
                f"[{lo:.3f},{hi:.3f}] median={row['median_time_s']} contacts="
                f"{row['touched_rate']:.3f} [{clo:.3f},{chi:.3f}] (first within 10 s: "
                f"{row['first_contact_within_10s']}) "
                f"{row.get('contact_kinds', '')} wall={row['wall_s']:.0f}s load={row['load']:.1f}",
                flush=True,
            )
            Path(args.out).write_text(json.dumps({"rows": rows}, indent=1))


if __name__ == "__main__":
    main()
