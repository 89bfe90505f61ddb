"""Identities by association in closed loop: the ring with law (21) and an omnidirectional camera.

    python bench/camera_association.py                      # 20 seeds, 600 s (minutes)
    python bench/camera_association.py --seeds 8 --t-final 300 --association greedy
    python bench/camera_association.py --seeds 200 --backend camera       # compiled: seconds
    python bench/camera_association.py --seeds 200 --identity marker --backend camera

Five robots on the ring (each needs robots i - 1 and i + 1 by identity), law (21) with kappa =
0.08, kappa_s = 0.1, d0 balanced for the {5/2} circle (as ``examples/cameras/ring_markers.toml``),
v = omega0 = 0.2, random starts in a 3 m arena (0.4 m apart), dt = control_dt = 0.1 s. Camera:
omni 360 deg, 1280 px, centroid noise 0.5 px, width noise 0.5 px (monocular ranges), 5 cm
markers, bodies of 0.15 m; ``--occlusion``/``--noise-deg`` set the two conditions of the issue.
``identity = "associate"`` with the chosen ``association``; the start-up handshake gives every
robot the true poses at t = 0.

``--identity marker`` runs the same harness with colour-coded markers misread 2% of the time
(``examples/cameras/ring_markers.toml``) instead, ``--identity identified`` with the true
identities (the reference for the last figure below).

Reported: the fraction of *seen* neighbour slots that carried another robot's detection (a
mislabel), over the first and the second half of the run, from the run's own record
(``Trajectory.mislabeled``, both paths record it alike; every image with the default
``--record-every 1``, i.e. every 0.1 s; none for ``identified``), the fraction of slots seen, the
runs with no mislabel in the second half, and the fraction of runs balanced at the end (``|p| <=
0.05``, centre spread <= 0.1 m, held >= 10 s) with its Wilson 95% interval, and how many of them
balanced as the true ring's ``{5/2}`` polygon (every ring pair two fifths of a turn apart about
the centre: a run whose tracks swapped robots can balance on a permuted graph instead).
``--backend camera`` runs the compiled path (many seeds in minutes). Writes
``bench/results/camera_association.json`` (appends a row).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from circform.analysis.identities import mislabel_counts, slot_counts
from circform.analysis.metrics import ConvergenceCriteria, convergence
from circform.angles import wrap
from circform.graphs import ring
from circform.laws import BearingAvoidanceLaw, balanced_d0
from circform.sensing.camera import CameraSensor
from circform.sensing.camera_model import CameraModel
from circform.sim import random_initial_states, simulate
from circform.studies.roa import wilson_interval

N = 5
V = OMEGA0 = 0.2


def true_ring_order(x: np.ndarray, tol: float = 0.3) -> np.ndarray:
    """``(B,)``: whether every ring pair ``(i, i + 1)`` of the final poses ``x (B, N, 3)`` sits
    ``2 (2 pi / N)`` apart in phase about the centroid (within ``tol`` rad), as the true ring's
    ``{5/2}`` polygon places them; a run that balanced on a permuted graph (tracks that swapped
    robots) places some true neighbours ``2 pi / N`` apart instead."""
    rel = x[..., :2] - x[..., :2].mean(axis=1, keepdims=True)
    phase = np.arctan2(rel[..., 1], rel[..., 0])
    gap = np.abs(wrap(np.roll(phase, -1, axis=1) - phase))
    return np.all(np.abs(gap - 2 * 2 * np.pi / N) < tol, axis=1)


def run(
    seeds: int, t_final: float, association: str, occlusion: bool, noise_deg: float,
    identity: str = "associate", backend: str = "numpy", record_every: int = 1,
) -> dict:  # fmt: skip
    graph = ring(N)
    law = BearingAvoidanceLaw(OMEGA0, 0.08, 0.1, balanced_d0(graph, V / OMEGA0, 2))
    cam = CameraModel(
        fov_deg=360.0,
        lens="omni",
        resolution_px=1280,
        body_radius_m=0.15,
        noise_deg=noise_deg,
        occlusion=occlusion,
    )
    if identity != "associate":
        misid = 0.02 if identity == "marker" else 0.0
        sensor = CameraSensor(cam, identity=identity, misid_rate=misid)
    else:
        sensor = CameraSensor(cam, identity="associate", association=association, speed_mps=V)
    x0 = random_initial_states(np.random.default_rng(2026), seeds, N, arena=3.0, min_separation=0.4)
    started = time.perf_counter()
    traj = simulate(
        x0,
        graph=graph,
        law=law,
        v=V,
        dt=0.1,
        t_final=t_final,
        integrator="sampled",
        control_dt=0.1,
        omega_max=1.5,
        sensor=sensor,
        record_every=record_every,
        rng=np.random.default_rng(7),
        backend=backend,
    )
    wall = time.perf_counter() - started
    conv = convergence(
        traj.t, traj.x, v=V, omega0=OMEGA0, criteria=ConvergenceCriteria(0.05, 0.1, 10.0)
    )
    k = int(conv["converged"].sum())
    lo, hi = wilson_interval(k, seeds)
    true_ring = conv["converged"] & true_ring_order(traj.x[:, -1])
    row = {
        "identity": identity,
        "association": association if identity == "associate" else None,
        "backend": backend,
        "occlusion": occlusion,
        "noise_deg": noise_deg,
        "seeds": seeds,
        "t_final": t_final,
        "record_every_s": record_every * 0.1,
        "converged": k,
        "wilson95": [lo, hi],
        "converged_as_true_ring": int(true_ring.sum()),
        "wilson95_true_ring": list(wilson_interval(int(true_ring.sum()), seeds)),
        "wall_s": wall,
    }
    # the records: bit-packed seen slots (two per robot on the ring) and mislabelled ones
    seen_fraction = float(slot_counts(traj.seen).sum() / (traj.seen.shape[1] * seeds * N * 2))
    row = {**row, "seen_fraction": seen_fraction}
    counts = mislabel_counts(traj)
    if counts is None:  # identified: no identity to get wrong
        return row
    c = {key: value.astype(float) for key, value in counts.items()}
    per_seed = c["mislabeled_second"] / np.maximum(c["seen_second"], 1.0)
    return {
        **row,
        "mislabel_first_half": float(c["mislabeled_first"].sum() / max(c["seen_first"].sum(), 1)),
        "mislabel_second_half": float(
            c["mislabeled_second"].sum() / max(c["seen_second"].sum(), 1)
        ),
        "converged_with_no_mislabel": int((conv["converged"] & (per_seed == 0)).sum()),
        "per_seed_mislabel_second_half": [float(f) for f in per_seed],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--t-final", type=float, default=600.0)
    ap.add_argument("--association", default="kalman", choices=["kalman", "greedy"])
    ap.add_argument("--occlusion", type=int, default=1)
    ap.add_argument("--noise-deg", type=float, default=1.0)
    ap.add_argument(
        "--identity", default="associate", choices=["associate", "marker", "identified"]
    )
    ap.add_argument("--backend", default="numpy", choices=["numpy", "camera"])
    ap.add_argument(
        "--record-every", type=int, default=1, help="record (and score) every k-th step"
    )
    ap.add_argument("--out", default="bench/results/camera_association.json")
    args = ap.parse_args()
    row = run(
        args.seeds, args.t_final, args.association, bool(args.occlusion), args.noise_deg,
        args.identity, args.backend, args.record_every,
    )  # fmt: skip
    out = Path(args.out)
    rows = json.loads(out.read_text())["rows"] if out.exists() else []
    rows.append(row)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows}, indent=1))
    lo, hi = row["wilson95"]
    scores = ""
    if "mislabel_first_half" in row:
        scores = (
            f"mislabelled {row['mislabel_first_half']:.1%} (first half) "
            f"{row['mislabel_second_half']:.1%} (second), balanced with no mislabel in the "
            f"second half {row['converged_with_no_mislabel']}, "
        )
    print(
        f"{row['identity']} {row['association'] or ''} [{row['backend']}] occlusion="
        f"{int(row['occlusion'])} noise={row['noise_deg']:g} deg seeds={row['seeds']} T="
        f"{row['t_final']:g} s: {scores}seen {row['seen_fraction']:.0%}, balanced "
        f"{row['converged']}/{row['seeds']} [{lo:.2f}, {hi:.2f}], of them as the true ring's "
        f"{{5/2}} polygon {row['converged_as_true_ring']}, wall {row['wall_s']:.0f} s"
    )


if __name__ == "__main__":
    main()
