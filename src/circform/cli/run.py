"""`circform run CONFIG --out DIR`: simulate one config and write its results."""

from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path
from typing import Any

from circform.budget import check_config
from circform.cli.animate import add_animation_options, animation_kwargs
from circform.cli.main import CLIError
from circform.cli.scene_options import (
    add_scene_arguments,
    check_scene_arguments,
    live_server,
    write_scene_outputs,
)
from circform.config import RunConfig, run_config
from circform.errors import ConfigError
from circform.io import run_output_names, write_run_outputs
from circform.outputs import output_dir


def parse_override(text: str) -> tuple[str, object]:
    """``section.key=value`` with a TOML value (``law.kappa=0.1``, ``graph.kind="ring"``)."""
    if "=" not in text:
        raise CLIError(f"--set: got {text!r}; expected section.key=value")
    key, raw = text.split("=", 1)
    if not key.strip():
        raise CLIError(f"--set: got {text!r}; expected section.key=value (no field name)")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key.strip(), value


def add_config_arguments(p: argparse.ArgumentParser, *, out_required: bool = True) -> None:
    """The arguments every command that runs a config takes: CONFIG, --out DIR, --set F=V."""
    p.add_argument("config", type=Path, help="run config (TOML)")
    p.add_argument("--out", type=Path, required=out_required, metavar="DIR", help="output folder")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a config field, e.g. --set law.kappa=0.1 (repeatable; TOML values)",
    )


def config_from_args(args: argparse.Namespace) -> RunConfig:
    """Load ``args.config`` and apply the ``--set`` overrides (validated)."""
    cfg = RunConfig.from_toml(args.config)
    if args.set:
        cfg = cfg.with_overrides(dict(parse_override(s) for s in args.set))
    return cfg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="simulate a TOML run config and write summary.json, trajectory.npz and figures",
        description=(
            "Simulate the run described by CONFIG (TOML; schema in docs/DESIGN.md) and write "
            "DIR/summary.json, DIR/trajectory.npz and PNG figures (paths.png, metrics.png, "
            "energy.png)."
        ),
    )
    add_config_arguments(p, out_required=False)
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument(
        "--animate",
        type=Path,
        default=None,
        metavar="FILE",
        help="also render the run as a video (.mp4, .webm or .gif; see `circform animate`)",
    )
    add_animation_options(
        p.add_argument_group("video (with --animate; as `circform animate`'s options)"),
        prefix="animate-",
        trial_help="trial of a batch (default: --trial)",
    )
    p.add_argument(
        "--render",
        type=Path,
        default=None,
        metavar="FILE",
        help="with [plant] kind = 'mujoco': also render the MuJoCo scene from an overhead "
        "camera to FILE (.mp4 or .webm); skipped with one line where offscreen rendering "
        "(EGL) is unavailable",
    )
    add_scene_arguments(p)
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    if args.out is None and args.mcap is None and not args.live and args.animate is None:
        raise CLIError("run: --out DIR is required (unless --mcap, --live or --animate is given)")
    cfg = config_from_args(args)
    check_config(cfg.data)  # refuse what cannot finish, before anything is allocated
    check_scene_arguments(args, cfg)
    video_options = _animation_check(args, cfg)
    render = _render_check(args, cfg)
    plots = not args.no_plots
    progress = not args.quiet and sys.stderr.isatty()
    with live_server(args) as live:  # streams each sample while the run goes
        if args.out is not None:
            # the folder is checked before anything is computed, filled all at once after
            with output_dir(args.out, names=run_output_names(plots=plots)) as out:
                traj, stopped = _simulate(cfg, progress, live)
                summary = write_run_outputs(traj, out, plots=plots)
        else:
            traj, stopped = _simulate(cfg, progress, live)
            summary = traj.summary()
        if stopped:  # Ctrl-C or SIGTERM during a live run: keep the run so far, then stop
            if args.mcap is not None:
                write_scene_outputs(args, traj)
            where = f"; the run so far is in {args.out}" if args.out is not None else ""
            print(f"live: {traj.status}{mislabel_field(summary)}{where}")
            raise KeyboardInterrupt
        if live is not None:
            live.finish()  # the last frame goes now, not after the files below
        if args.animate is not None:
            from circform.viz.animation import animate

            video = animate(traj, args.animate, progress=progress, **video_options)
        if render:
            from circform.plants.mujoco_render import render_run

            scene = render_run(traj, args.render, progress=progress)
        print_summary_line(args, summary)
        if args.animate is not None:
            print(f"animation: {video.path} ({video.frames} frames, {video.duration_s:.1f} s)")
        if render:
            print(f"render: {scene.path} ({scene.frames} frames, MuJoCo overhead camera)")
        write_scene_outputs(args, traj, live)
    return 0 if traj.status == "ok" else 1


def _simulate(cfg: RunConfig, progress: bool, live: Any) -> tuple[Any, bool]:
    """``(trajectory, interrupted)``: the run, or with ``--live`` after Ctrl-C (SIGTERM) the
    run up to the last sample streamed (status ``interrupted at t = ...``)."""
    try:
        return run_config(cfg, progress=progress, observer=live), False
    except KeyboardInterrupt:
        so_far = None if live is None else live.run_so_far()
        if so_far is None:
            raise
        return so_far, True


def print_summary_line(args: argparse.Namespace, summary: dict) -> None:
    t_conv = summary["convergence_time_s"]
    print(
        f"{args.config}: converged={summary['converged']} "
        f"t_conv={'-' if t_conv is None else f'{t_conv:.1f} s'} "
        f"|p|={summary['final_order_parameter']:.2e} "
        f"spread={summary['final_center_spread_m']:.3f} m "
        f"min_dist={summary['min_pairwise_distance_m']:.3f} m "
        f"polygon={summary['final_polygon_d']}{mislabel_field(summary)} "
        f"-> {args.out or args.mcap or args.animate or 'live'}"
    )


def mislabel_field(summary: dict) -> str:
    """`` mislabeled=1.7%``: the fraction of the seen neighbour slots that held another robot's
    detection (``summary.json``'s ``mislabeled``), for a camera that can get identities wrong
    (``identity = "marker"`` or ``"associate"``); ``mislabeled=-`` when nothing was seen; empty
    for every sensor that cannot get an identity wrong (nothing to report)."""
    record = summary.get("mislabeled")
    if record is None:
        return ""
    return f" mislabeled={percent(record['fraction'])}"


def percent(fraction: float | None) -> str:
    """``1.7%``, ``0.031%`` (two significant digits below 0.1%), ``0%``, or ``-`` for None: a
    rare error never prints as ``0.0%``."""
    if fraction is None:
        return "-"
    if fraction == 0.0:
        return "0%"
    value = 100.0 * fraction
    return f"{value:.2g}%" if value < 0.1 else f"{value:.1f}%"


def _animation_check(args: argparse.Namespace, cfg: RunConfig) -> dict:
    """``--animate``'s file and options, checked before simulating; the animate keywords."""
    if args.animate is None:
        return {}
    from circform.viz.animation import check_options, check_output

    check_output(args.animate)
    options = animation_kwargs(args, prefix="animate-", trial=args.trial)
    batch = int(cfg.initial_states().shape[0])
    try:
        check_options(options, t_final=float(cfg.section("sim")["t_final"]), batch=batch)
    except ConfigError as exc:  # name the option as the user typed it
        name = {"trail_s": "trail"}.get(exc.field, exc.field)
        if name == "trial" and args.animate_trial is None:
            raise ConfigError("--trial", exc.value, exc.allowed) from None
        raise ConfigError(f"--animate-{name}", exc.value, exc.allowed) from None
    return options


def _render_check(args: argparse.Namespace, cfg: RunConfig) -> bool:
    """Whether to render ``--render``: checked before simulating; False (one line) without EGL."""
    if args.render is None:
        return False
    from circform.viz.encoding import check_output

    if cfg.section("plant")["kind"] != "mujoco":
        raise ConfigError("--render", str(args.render), "needs [plant] kind = 'mujoco'")
    if check_output(args.render).suffix.lower() == ".gif":
        raise ConfigError("--render", str(args.render), "a MuJoCo video is .mp4 or .webm")
    from circform.plants.mujoco_render import offscreen_available

    reason = offscreen_available()
    if reason is not None:
        print(f"circform: --render skipped: {reason}", file=sys.stderr)
        return False
    return True
