"""`circform animate RUN_DIR_OR_NPZ --out run.mp4`: render a saved run as a video or GIF."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from circform.cli.main import CLIError


def add_animation_options(p: Any, *, prefix: str = "", trial_help: str | None = None) -> None:
    """Frame rate, speed-up, size, time window, trail and trial options (shared with ``run``,
    where they are ``--animate-fps``, ... : ``prefix="animate-"``; its ``--animate-trial``
    defaults to ``run --trial``)."""
    p.add_argument(
        f"--{prefix}fps", metavar="FPS", type=float, default=30.0, help="frames per second (30)"
    )
    p.add_argument(
        f"--{prefix}speed",
        metavar="X",
        type=float,
        default=10.0,
        help="simulated seconds per second of video (default 10: a 200 s run lasts 20 s)",
    )
    p.add_argument(
        f"--{prefix}size",
        metavar="WxH",
        default="1280x720",
        help="WIDTHxHEIGHT or 720p (default 1280x720)",
    )
    p.add_argument(
        f"--{prefix}start", metavar="S", type=float, default=None, help="first simulated second"
    )
    p.add_argument(
        f"--{prefix}end", metavar="S", type=float, default=None, help="last simulated second"
    )
    p.add_argument(
        f"--{prefix}trail",
        metavar="S",
        type=float,
        default=20.0,
        help="trail length, simulated s (20)",
    )
    p.add_argument(
        f"--{prefix}trial",
        metavar="K",
        type=int,
        default=None if trial_help else 0,
        help=trial_help or "trial of a batch (default 0)",
    )


def animation_kwargs(args: argparse.Namespace, *, prefix: str = "", trial: int = 0) -> dict:
    """The :func:`circform.viz.animation.animate` keywords of the options (``trial``: the
    default of an unset ``--{prefix}trial``)."""
    get = lambda name: getattr(args, prefix.replace("-", "_") + name)  # noqa: E731
    return {
        "trial": trial if get("trial") is None else get("trial"),
        "fps": get("fps"),
        "speed": get("speed"),
        "size": get("size"),
        "start": get("start"),
        "end": get("end"),
        "trail_s": get("trail"),
    }


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "animate",
        help="render a saved run (a run folder or trajectory.npz) as MP4, WebM or GIF",
        description=(
            "Render trial TRIAL of a saved run as a video: robots with their IDs and headings, "
            "fading trails, graph edges (the visibility graph where sensing was limited), the "
            "circle centres and the design circle, the simulated time, |p| and centre spread. "
            "MP4/WebM through imageio-ffmpeg (circform[video]), GIF through Pillow."
        ),
    )
    p.add_argument("source", type=Path, help="run folder (with trajectory.npz) or a .npz file")
    p.add_argument("--out", type=Path, required=True, help="output file: .mp4, .webm or .gif")
    add_animation_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=handle)


def load_source(source: Path):
    """The Trajectory of a run folder or of a ``.npz`` file."""
    from circform.trajectory import Trajectory

    path = source / "trajectory.npz" if source.is_dir() else source
    if not path.is_file():
        where = f"{source} has no trajectory.npz" if source.is_dir() else f"{source} not found"
        raise CLIError(f"source: {where}; expected a run folder or a trajectory .npz")
    return Trajectory.load(path)


def handle(args: argparse.Namespace) -> int:
    from circform.viz.animation import animate, check_output

    check_output(args.out)
    traj = load_source(args.source)
    result = animate(
        traj, args.out, progress=not args.quiet and sys.stderr.isatty(), **animation_kwargs(args)
    )
    print(
        f"{result.path}: {result.frames} frames at {result.fps:g} fps ({result.duration_s:.2f} s), "
        f"t = {result.sim_start_s:g}..{result.sim_end_s:g} s, rendered in "
        f"{result.wall_time_s:.1f} s"
    )
    return 0
