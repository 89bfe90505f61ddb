"""The Foxglove options of `circform run`: ``--mcap FILE`` and ``--live`` (see circform.scene)."""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from circform.cli.main import CLIError


def add_scene_arguments(p: argparse.ArgumentParser) -> None:
    """``--mcap``, ``--live`` and their options."""
    g = p.add_argument_group("Foxglove (needs circform[foxglove])")
    g.add_argument(
        "--mcap",
        type=Path,
        metavar="FILE",
        help="write the run's scene (/scene, /tf, /metrics) to an MCAP file for Foxglove",
    )
    g.add_argument(
        "--trial", type=int, default=0, metavar="K", help="trial of a batch to show (default 0)"
    )
    g.add_argument(
        "--scene-every",
        type=int,
        default=1,
        metavar="K",
        help="--mcap: every K-th recorded sample (and the last) goes into the file (default 1)",
    )
    g.add_argument(
        "--live",
        action="store_true",
        help="stream the scene to Foxglove over WebSocket (ws://HOST:PORT) while the run goes",
    )
    g.add_argument("--host", default="127.0.0.1", help="--live: address (default 127.0.0.1)")
    g.add_argument("--port", type=int, default=8765, help="--live: port (default 8765; 0: any)")
    g.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="--live: simulated seconds per wall second (default 1; inf: as fast as possible)",
    )
    g.add_argument(
        "--max-rate",
        type=float,
        default=30.0,
        metavar="HZ",
        help="--live: at most this many frames per wall second (default 30)",
    )
    g.add_argument(
        "--wait",
        type=float,
        default=0.0,
        metavar="S",
        help="--live: wait up to S seconds for Foxglove to subscribe before streaming",
    )
    g.add_argument(
        "--linger",
        type=float,
        default=1.0,
        metavar="S",
        help="--live: after the last frame, serve until clients leave, at most S s (default 1)",
    )


def check_scene_arguments(args: argparse.Namespace, cfg: Any) -> None:
    """Reject bad Foxglove options before the run of ``cfg`` (exit 2 with one line)."""
    scene_wanted = args.mcap is not None or args.live
    if scene_wanted:
        from circform.scene.encode import sdk

        sdk()  # MissingExtraError names circform[foxglove]
    batch = int(cfg.initial_states().shape[0]) if scene_wanted else 1
    if not 0 <= args.trial < max(batch, 1):
        raise CLIError(f"--trial: got {args.trial}; allowed: 0..{batch - 1} (init.batch = {batch})")
    if args.scene_every < 1:
        raise CLIError(f"--scene-every: got {args.scene_every}; allowed: an integer >= 1")
    if args.mcap is not None and args.mcap.is_dir():
        raise CLIError(f"--mcap: got {str(args.mcap)!r}; expected a file path, not a folder")
    if args.live:
        from circform.scene.live import check_port, check_speed

        check_port(args.port)
        check_speed(args.speed)
        if not (args.max_rate > 0 and math.isfinite(args.max_rate)):
            raise CLIError(f"--max-rate: got {args.max_rate}; must be a finite number > 0")
        for name in ("wait", "linger"):
            value = getattr(args, name)
            if not (value >= 0 and math.isfinite(value)):
                raise CLIError(f"--{name}: got {value}; must be a finite number of seconds >= 0")


@contextlib.contextmanager
def live_server(args: argparse.Namespace) -> Iterator[Any]:
    """The ``--live`` view, started before the run so Foxglove can connect meanwhile (or None):
    a :class:`~circform.scene.live.LiveObserver` to hand the simulator, which streams each
    sample as it is computed. ``--wait`` holds the run until a client subscribes.

    SIGTERM and SIGHUP interrupt like Ctrl-C while it runs (the CLI's stop handling,
    :mod:`circform.stop`); the server stops on the way out.
    """
    if not args.live:
        yield None
        return
    from circform.scene.live import LiveObserver, LiveServer

    with LiveServer(host=args.host, port=args.port) as server:
        print(f"live: {server.url} (in Foxglove: Open connection, Foxglove WebSocket)")
        sys.stdout.flush()
        if args.wait > 0 and not server.wait_for_subscriber(args.wait):
            print(f"live: no client subscribed within {args.wait:g} s; streaming anyway")
            sys.stdout.flush()
        yield LiveObserver(server, trial=args.trial, speed=args.speed, max_rate_hz=args.max_rate)


def write_scene_outputs(args: argparse.Namespace, traj: Any, live: Any = None) -> None:
    """After the run: the MCAP file, and the end of the live stream (its last frame, linger)."""
    if args.mcap is not None:
        from circform.scene.mcap import write_mcap

        write_mcap(traj, args.mcap, trial=args.trial, every=args.scene_every)
        print(f"scene: trial {args.trial} -> {args.mcap}")
    if live is not None:
        stats = live.finish()
        left = live.server.linger(args.linger)
        print(
            f"live: sent {stats.sent} of {stats.frames} frames in {stats.wall_s:.1f} s"
            + ("" if left else f"; a client was still subscribed after --linger {args.linger:g} s")
        )
