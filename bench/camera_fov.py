"""Success against field of view with cameras: laws (17), (21) and the bearing pursuit law.

    python bench/camera_fov.py                 # 200 seeds per point, 60..360 deg (minutes)
    python bench/camera_fov.py --seeds 40 --fov 90,180

Five robots, v = omega0 = 0.2 (1 m circle), random starts in a 3 m arena (0.4 m apart), 600 s,
dt = control_dt = 0.1 s, |omega| <= 1.5 rad/s. Camera: 640 px, centroid noise 0.5 px, whole-
pixel quantisation, 1 deg extra bearing noise, bodies of 0.15 m radius occluding, 5 cm LED
markers detected with P(w) falling below 1 px; pinhole up to 150 deg, equiangular (omni) lens
from 180 deg. Detections are anonymous (the complete graph). Cases:

- ``law17``: eq. (17), kappa = 0.08, camera yawed +90 deg (facing into the circle);
- ``law21``: eq. (21), kappa = 0.08, kappa_s = 0.1, d0 balanced, same camera, monocular ranges
  from the marker's width (0.5 px width noise);
- ``pursuit``: :class:`circform.laws.bearing_pursuit.BearingPursuitLaw`, kappa = 0.5, search turn
  1 rad/s, camera yawed by pi/N = 36 deg;
- ``avoid`` (bearing error wrapped, ``error = "wrap"``) and ``avoid_arc`` (the error on the arc
  from the cut, ``error = "arc"``; docs/CAMERAS.md):
  :class:`circform.laws.pursuit_avoidance.PursuitAvoidanceLaw`, the same pursuit plus
  the repulsive turn (safety distance 0.85 m, kappa_c = 10, monocular ranges with 0.5 px width
  noise); the camera's right edge at pi/(4N) = 9 deg (yaw = fov/2 + 9 deg, so that it sees the
  left, where robots circling counter-clockwise come from; pi/N stays 27 deg inside), for lenses
  of 180 deg and more the axis stays at 99 deg (the blind sector behind-right, around the
  pursuit's cut).

Every case runs on the compiled camera kernel (``backend="camera"``; equal to the reference to
round-off, ``tests/test_camera_fast.py``).

Balanced: ``|p| <= 0.05`` and circle-centre spread <= 0.1 m, held to the end for >= 10 s (the
repo's fig8 criteria). Each point reports the rate with its Wilson 95% interval, the median
convergence time and the fraction of trials in which two bodies touched (distance < 0.3 m) at
some recorded sample (every 0.1 s step by default, ``--record-every``), how many of those touched
first within 10 s of the start, and the fractions of runs with a contact after 10 s and after
60 s (robots start 0.4 m apart, only 0.1 m between bodies). Writes
``bench/results/camera_fov.json`` and, with ``--plot``, ``docs/camera_fov.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from circform.analysis.metrics import ConvergenceCriteria, convergence
from circform.graphs import complete
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw, balanced_d0
from circform.laws.bearing_pursuit import BearingPursuitLaw
from circform.laws.pursuit_avoidance import PursuitAvoidanceLaw
from circform.sensing.camera import CameraSensor
from circform.sensing.camera_model import CameraModel
from circform.sim import random_initial_states, simulate
from circform.studies.roa import wilson_interval

N = 5
V = 0.2
OMEGA0 = 0.2
T_FINAL = 600.0
DT = 0.1
BODY = 0.15
CRITERIA = ConvergenceCriteria(0.05, 0.1, 10.0)
FOVS = tuple(range(60, 361, 30))


def law_and_yaw(case: str):
    if case == "law17":
        return BearingOnlyLaw(OMEGA0, 0.08), 90.0
    if case == "law21":
        return BearingAvoidanceLaw(OMEGA0, 0.08, 0.1, balanced_d0(complete(N), V / OMEGA0)), 90.0
    if case == "pursuit":
        return BearingPursuitLaw(OMEGA0, 0.5, N, omega_search=1.0), 180.0 / N
    raise ValueError(case)


AVOID_LAW = PursuitAvoidanceLaw(OMEGA0, 0.5, N, safety_m=0.85, kappa_c=10.0, omega_search=1.0)
AVOID_ARC_LAW = PursuitAvoidanceLaw(
    OMEGA0, 0.5, N, safety_m=0.85, kappa_c=10.0, omega_search=1.0, error="arc"
)


def avoid_yaw(fov: float) -> float:
    """The ``avoid`` case's mounting: the image's right edge at ``pi/(4N)``, the axis at most
    ``pi/2 + pi/(4N)``."""
    return min(fov / 2, 90.0) + 45.0 / N


def case_setup(case: str, fov: float):
    """``(law, yaw_deg, backend)`` of a case at a field of view."""
    if case == "avoid":
        return AVOID_LAW, avoid_yaw(fov), "camera"
    if case == "avoid_arc":
        return AVOID_ARC_LAW, avoid_yaw(fov), "camera"
    law, yaw = law_and_yaw(case)
    return law, yaw, "camera"


def camera_for(fov: float, yaw: float, noise_deg: float = 1.0) -> CameraModel:
    return CameraModel(
        fov_deg=fov,
        lens="pinhole" if fov <= 150 else "omni",
        yaw_deg=yaw,
        noise_deg=noise_deg,
        body_radius_m=BODY,
    )


def run_point(
    case: str, fov: float, seeds: int, *, noise_deg: float = 1.0, record_every: int = 1
) -> dict:
    law, yaw, backend = case_setup(case, fov)
    rng = np.random.default_rng(2026)
    x0 = random_initial_states(rng, seeds, N, arena=3.0, min_separation=0.4)
    started = time.perf_counter()
    traj = simulate(
        x0,
        graph=complete(N),
        law=law,
        v=V,
        dt=DT,
        t_final=T_FINAL,
        integrator="sampled",
        control_dt=DT,
        omega_max=1.5,
        sensor=CameraSensor(camera_for(fov, yaw, noise_deg), identity="anonymous"),
        record_every=record_every,
        rng=np.random.default_rng(7),
        backend=backend,
    )
    wall = time.perf_counter() - started
    conv = convergence(traj.t, traj.x, v=V, omega0=OMEGA0, criteria=CRITERIA)
    ok = conv["converged"]
    xy = traj.x[..., :2]
    d = np.linalg.norm(xy[:, :, :, None] - xy[:, :, None, :], axis=-1)
    d[..., np.arange(N), np.arange(N)] = np.inf
    close = d.min(axis=(2, 3)) < 2 * BODY  # (B, T): some pair touching at that sample
    touched = close.any(axis=1)
    first_contact = np.where(touched, traj.t[close.argmax(axis=1)], np.inf)
    k = int(ok.sum())
    lo, hi = wilson_interval(k, seeds)
    return {
        "case": case,
        "fov_deg": fov,
        "yaw_deg": yaw,
        "noise_deg": noise_deg,
        "record_every": record_every,
        "backend": backend,
        "seeds": seeds,
        "balanced": k,
        "rate": k / seeds,
        "wilson95": [lo, hi],
        "median_time_s": float(np.median(conv["convergence_time_s"][ok])) if k else None,
        "touched_rate": float(touched.mean()),
        # when the contacts happen: robots start 0.4 m apart (0.1 m between bodies)
        "touched_within_10s": int((first_contact <= 10.0).sum()),
        "touched_after_10s_rate": float(close[:, traj.t > 10.0].any(axis=1).mean()),
        "touched_after_60s_rate": float(close[:, traj.t > 60.0].any(axis=1).mean()),
        "failed_trials": [int(b) for b in np.flatnonzero(~ok)],
        "touched_trials": [int(b) for b in np.flatnonzero(touched)],
        "wall_s": wall,
        "load": os.getloadavg()[0],
    }


LABELS = {
    "law17": "law (17), camera facing in",
    "law21": "law (21), camera facing in",
    "pursuit": "bearing pursuit, camera at pi/N",
    "avoid": 'pursuit + collision avoidance, error "wrap", camera edge at pi/(4N)',
    "avoid_arc": 'pursuit + collision avoidance, error "arc", camera edge at pi/(4N)',
}


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(2, 1, figsize=(7, 6.5), sharex=True)
    for case, label in LABELS.items():
        pts = sorted((r for r in rows if r["case"] == case), key=lambda r: r["fov_deg"])
        if not pts:
            continue
        f = [r["fov_deg"] for r in pts]
        y = np.array([r["rate"] for r in pts])
        lo = np.array([r["wilson95"][0] for r in pts])
        hi = np.array([r["wilson95"][1] for r in pts])
        err = np.clip([y - lo, hi - y], 0.0, None)
        ax.errorbar(f, y, yerr=err, marker="o", capsize=3, label=label)
        bx.plot(f, [r["touched_rate"] for r in pts], marker="o", label=label)
    ax.axhline(0.95, color="grey", lw=0.8, ls="--")
    ax.set_ylabel("balanced within 600 s")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title("Five robots, 1 deg bearing noise, occlusion, 200 seeds (Wilson 95%)")
    bx.set_xlabel("camera field of view (deg)")
    bx.set_ylabel("runs with a contact (< 0.3 m)")
    bx.set_xticks(FOVS)
    bx.set_ylim(-0.02, 1.02)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def markdown(rows: list[dict]) -> str:
    known = tuple(LABELS)
    cases = [c for c in known if any(r["case"] == c for r in rows)]
    fovs = sorted({r["fov_deg"] for r in rows})
    head = [LABELS[c] for c in cases]
    out = ["| FOV (deg) | " + " | ".join(head) + " |", "|---|" + "---|" * len(cases)]
    for f in fovs:
        cells = []
        for c in cases:
            r = next((r for r in rows if r["case"] == c and r["fov_deg"] == f), None)
            if r is None:
                cells.append("")
                continue
            t = f", {r['median_time_s']:.0f} s" if r["median_time_s"] is not None else ""
            lo, hi = r["wilson95"]
            cells.append(f"{r['rate']:.3f} [{lo:.3f}, {hi:.3f}]{t}; {r['touched_rate']:.0%}")
        out.append(f"| {f:g} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--fov", default=",".join(str(f) for f in FOVS))
    ap.add_argument("--cases", default="law17,law21,pursuit,avoid,avoid_arc")
    ap.add_argument("--noise-deg", type=float, default=1.0)
    ap.add_argument(
        "--record-every",
        type=int,
        default=1,
        help="steps between recorded samples (contacts and the criterion are judged on them)",
    )
    ap.add_argument("--out", default="bench/results/camera_fov.json")
    ap.add_argument("--plot", default=None, help="write the figure here (e.g. docs/camera_fov.png)")
    ap.add_argument(
        "--from-json", default=None, help="only redraw table and figure from runs (a,b.json)"
    )
    args = ap.parse_args()
    if args.from_json:
        rows = [
            row
            for name in args.from_json.split(",")
            for row in json.loads(Path(name).read_text())["rows"]
        ]
        print(markdown(rows))
        if args.plot:
            plot(rows, Path(args.plot))
        return
    rows = []
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for case in args.cases.split(","):
        for fov in (float(f) for f in args.fov.split(",")):
            row = run_point(
                case, fov, args.seeds, noise_deg=args.noise_deg, record_every=args.record_every
            )
            rows.append(row)
            lo, hi = row["wilson95"]
            print(
                f"{case:8s} fov={fov:5.0f} rate={row['rate']:.3f} [{lo:.3f},{hi:.3f}] "
                f"median={row['median_time_s']} touched={row['touched_rate']:.3f} "
                f"(first within 10 s {row['touched_within_10s']}, after 10 s "
                f"{row['touched_after_10s_rate']:.3f}, "
                f"after 60 s {row['touched_after_60s_rate']:.3f}) "
                f"wall={row['wall_s']:.1f}s load={os.getloadavg()[0]:.1f}",
                flush=True,
            )
            out.write_text(json.dumps({"rows": rows}, indent=1))
    print(markdown(rows))
    if args.plot:
        plot(rows, Path(args.plot))


if __name__ == "__main__":
    main()
