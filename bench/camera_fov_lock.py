"""Why pursuit with avoidance dipped at wide lenses: the edge lock of the wrapped bearing error.

    python bench/camera_fov_lock.py                   # 270 and 300 deg, 200 seeds (a minute)
    python bench/camera_fov_lock.py --fov 270 --plot docs/camera_fov_lock.png

The ``avoid`` case of ``bench/camera_fov.py`` (same starts, noise, camera and criterion) with the
pursuit error wrapped (``error = "wrap"``) and measured on the arc from the cut (``"arc"``). For
every trial the wrapped law fails to balance, the diagnosis from its recorded samples (0.1 s) over
the last 100 s: which robot saw nobody in how many samples (``n_visible == 0``), its mean turn
rate, and the group's order parameter ``|p|`` (1: all headings equal). A robot at the front of a
group that sees the others only behind-right, at its image's counter-clockwise edge
(``yaw + fov/2``, -126 deg at 270 deg, -111 deg at 300 deg), is told by the wrapped error to turn
right (the short way to ``pi/N``) which takes them out of view; the search turn (left) brings the
edge robot back; the robot chatters between the two at the edge and the group moves on in a
straight line, synchronised. With ``"arc"`` the same robot turns left, through the image.

Then the failing starts run again alone (other noise draws, two noise seeds) with each error,
and with ``--plot`` one of them at 0.1 s resolution: the paths, ``|p|(t)`` for both errors, and
the chattering robot's turn rate and number of robots seen over its last 5 s. Compiled camera
kernel (``backend="camera"``, equal to the reference to round-off).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import camera_fov as cf  # noqa: E402

from circform.analysis.metrics import convergence  # noqa: E402
from circform.graphs import complete  # noqa: E402
from circform.sensing.camera import CameraSensor  # noqa: E402
from circform.sim import random_initial_states, simulate  # noqa: E402


def run(x0: np.ndarray, fov: float, error: str, noise_seed: int, record_every: int = 1):
    law = replace(cf.AVOID_LAW, error=error)
    yaw = cf.avoid_yaw(fov)
    traj = simulate(
        x0,
        graph=complete(cf.N),
        law=law,
        v=cf.V,
        dt=cf.DT,
        t_final=cf.T_FINAL,
        integrator="sampled",
        control_dt=cf.DT,
        omega_max=1.5,
        sensor=CameraSensor(cf.camera_for(fov, yaw), identity="anonymous"),
        record_every=record_every,
        rng=np.random.default_rng(noise_seed),
        backend="camera",
    )
    conv = convergence(traj.t, traj.x, v=cf.V, omega0=cf.OMEGA0, criteria=cf.CRITERIA)
    return traj, conv


def diagnose(traj, conv, b: int, window_s: float = 100.0) -> dict:
    """The failing trial ``b``: its synchronised stretch (the last run of samples with
    ``|p| > 0.9``), and who saw nobody how often in its last ``window_s``."""
    p = conv["order_parameter"][b]
    high = p > 0.9
    if not high.any():
        return {"trial": int(b), "synchronised": False}
    end = int(np.flatnonzero(high)[-1])
    low_before = np.flatnonzero(~high[:end])
    start = int(low_before[-1]) + 1 if len(low_before) else 0
    window = (traj.t >= max(traj.t[start], traj.t[end] - window_s)) & (traj.t <= traj.t[end])
    blind = (traj.n_visible[b, window] == 0).mean(axis=0)
    k = int(np.argmax(blind))
    return {
        "trial": int(b),
        "synchronised": True,
        "sync_from_s": float(traj.t[start]),
        "sync_to_s": float(traj.t[end]),
        "robot_seeing_nobody": k,
        "fraction_seeing_nobody": float(blind[k]),
        "others_seeing_nobody": float(np.delete(blind, k).max()),
        "mean_turn_rate": float(traj.omega[b, window, k].mean()),
        "mean_abs_turn_rate": float(np.abs(traj.omega[b, window, k]).mean()),
        "order_parameter_mean": float(p[window].mean()),
    }


def plot(x0_all: np.ndarray, wrap_traj, wrap_conv, b: int, fov: float, path: Path) -> dict:
    """Trial ``b`` of the whole batch (the same noise draws as in the study: the camera's draws
    depend on the trial's index), with ``"wrap"`` (the study's run) and ``"arc"``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    arc_traj, arc_conv = run(x0_all, fov, "arc", 7)
    t = wrap_traj.t
    last = t >= t[-1] - 100
    k = int(np.argmax((wrap_traj.n_visible[b, last] == 0).mean(axis=0)))
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5))
    ax = axes[0, 0]
    for i in range(cf.N):
        ax.plot(wrap_traj.x[b, :, i, 0], wrap_traj.x[b, :, i, 1], lw=0.6)
    ax.plot(*wrap_traj.x[b, -1, :, :2].T, "k.", ms=4)
    ax.set_aspect("equal")
    ax.set_title(f'error "wrap", {fov:g} deg: 600 s of paths (dots: the end)', fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax = axes[0, 1]
    ax.plot(t, wrap_conv["order_parameter"][b], label='"wrap"')
    ax.plot(t, arc_conv["order_parameter"][b], label='"arc"')
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|p| (0 balanced, 1 synchronised)")
    ax.legend(fontsize=8)
    ax.set_title(f"trial {b}: same start, same noise draws", fontsize=9)
    zoom = t >= t[-1] - 5
    ax = axes[1, 0]
    ax.step(t[zoom], wrap_traj.omega[b, zoom, k], where="post")
    ax.set_ylabel(f"robot {k}: turn rate (rad/s)")
    ax.set_xlabel("t (s)")
    ax.set_title(f"robot {k} chatters: search left (+1), pursuit right at the edge", fontsize=9)
    ax = axes[1, 1]
    ax.step(t[zoom], wrap_traj.n_visible[b, zoom, k], where="post")
    ax.set_ylabel(f"robot {k}: robots seen")
    ax.set_xlabel("t (s)")
    edge = cf.avoid_yaw(fov) + fov / 2 - 360
    ax.set_title(f"it sees one robot only at its image edge ({edge:.0f} deg), or none", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return {
        "robot": k,
        "wrap_balanced": bool(wrap_conv["converged"][b]),
        "arc_balanced": bool(arc_conv["converged"][b]),
        "arc_time_s": float(arc_conv["convergence_time_s"][b]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fov", default="270,300")
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--out", default="bench/results/camera_fov_lock.json")
    ap.add_argument("--plot", default=None, help="figure of the first failing start (first fov)")
    args = ap.parse_args()
    x0_all = random_initial_states(
        np.random.default_rng(2026), args.seeds, cf.N, arena=3.0, min_separation=0.4
    )
    report = []
    for fov in (float(f) for f in args.fov.split(",")):
        started = time.perf_counter()
        traj, conv = run(x0_all, fov, "wrap", 7)
        bad = np.flatnonzero(~conv["converged"])
        rows = [diagnose(traj, conv, b) for b in bad]
        failing = [int(b) for b in bad]
        print(f"fov {fov:g}: wrap balanced {args.seeds - len(bad)}/{args.seeds}; failing {failing}")
        for r in rows:
            if not r["synchronised"]:
                print(f"  trial {r['trial']:3d}: never synchronised (|p| <= 0.9 throughout)")
                continue
            print(
                f"  trial {r['trial']:3d}: |p| > 0.9 from {r['sync_from_s']:.0f} to "
                f"{r['sync_to_s']:.0f} s (mean {r['order_parameter_mean']:.3f} over its last "
                f"100 s); there robot {r['robot_seeing_nobody']} sees nobody in "
                f"{r['fraction_seeing_nobody']:.0%} of the samples (the others at most "
                f"{r['others_seeing_nobody']:.0%}), turn rate mean {r['mean_turn_rate']:+.3f}, "
                f"mean |.| {r['mean_abs_turn_rate']:.2f} rad/s"
            )
        again = {}
        if len(bad):
            for error in ("wrap", "arc"):
                for seed in (8, 9):
                    _, c = run(x0_all[bad], fov, error, seed)
                    again[f"{error}_noise{seed}"] = int(c["converged"].sum())
            print(f"  the {len(bad)} failing starts alone (balanced, by error and noise seed):")
            print("  " + ", ".join(f"{k}: {v}/{len(bad)}" for k, v in again.items()))
        entry = {
            "fov_deg": fov,
            "seeds": args.seeds,
            "wrap_balanced": int(args.seeds - len(bad)),
            "failing": rows,
            "failing_alone_balanced": again,
            "wall_s": time.perf_counter() - started,
            "load": os.getloadavg()[0],
        }
        if args.plot and not report and len(bad):
            picture = plot(x0_all, traj, conv, int(bad[0]), fov, Path(args.plot))
            entry["plot"] = {"trial": int(bad[0]), **picture}
            print(f"  figure {args.plot}: {entry['plot']}")
        report.append(entry)
        Path(args.out).write_text(json.dumps({"rows": report}, indent=1))


if __name__ == "__main__":
    main()
