"""`circform report RUN_OR_SWEEP_DIR`: one self-contained HTML page of a run or a sweep."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report",
        help="write one self-contained HTML page of a run folder or a sweep folder",
        description=(
            "Write SOURCE/report.html (or --out): for a run folder (trajectory.npz) the summary "
            "table, the figures, the animation and the config; for a sweep folder (sweep.json) "
            "the outcome frequencies with Wilson intervals, the outcome figures and the spec. "
            "Figures and video are embedded as data URIs: the page is one file."
        ),
    )
    p.add_argument("source", type=Path, help="run folder or sweep folder")
    p.add_argument("--out", type=Path, default=None, help="page to write (SOURCE/report.html)")
    p.add_argument("--no-animation", action="store_true", help="run pages: leave the video out")
    p.add_argument(
        "--video", default="mp4", choices=["mp4", "webm", "gif"], help="video format (mp4)"
    )
    p.add_argument("--size", default="854x480", help="video size, WIDTHxHEIGHT (854x480)")
    p.add_argument("--fps", type=float, default=20.0, help="video frames per second (20)")
    p.add_argument("--speed", type=float, default=10.0, help="simulated s per video s (10)")
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from circform.viz.report import write_report

    path = write_report(
        args.source,
        args.out,
        animation=not args.no_animation,
        video=f".{args.video}",
        size=args.size,
        fps=args.fps,
        speed=args.speed,
    )
    size = path.stat().st_size
    print(f"{path} ({size / 1e6:.1f} MB)" if size >= 1e6 else f"{path} ({size / 1e3:.0f} kB)")
    return 0
