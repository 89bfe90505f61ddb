"""`circform ros launch CONFIG`: run a config on the ROS 2 stack (extra ``circform[ros]``)."""

from __future__ import annotations

import argparse
import sys

from circform.cli.run import add_config_arguments, config_from_args, mislabel_field
from circform.errors import ConfigError


def register(sub: argparse._SubParsersAction) -> None:
    ros = sub.add_parser("ros", help="ROS 2 runtime: controllers, tracker, fleet simulator")
    ros_sub = ros.add_subparsers(dest="ros_command", metavar="COMMAND", required=True)
    p = ros_sub.add_parser(
        "launch",
        help="run a TOML config through ROS 2 nodes; record MCAP; write summary.json",
        description=(
            "Start the fleet simulator (publishing /clock), the tracker and one controller per "
            "robot from CONFIG, record every topic to DIR/recording.mcap, stop on Ctrl-C, on "
            "convergence or at sim.t_final, and write DIR/summary.json (the keys of "
            "`circform run` plus 'ros': message rates, command latency) and DIR/trajectory.npz. "
            "The ROS environment (RMW, domain, discovery) is set for the children. A simulated "
            "run takes a free ROS domain of its own (or --domain-id, refused when in use); "
            "--real uses --domain-id, else ROS_DOMAIN_ID. Exit status 0: a complete run that "
            "no safety stop degraded; 1: stopped early, a node died or robots stood still; "
            "2: bad input."
        ),
    )
    add_config_arguments(p)
    p.add_argument(
        "--real",
        action="store_true",
        help="real robots: start only the controllers (and the tracker), wall time",
    )
    p.add_argument(
        "--no-tracker",
        action="store_true",
        help="with --real: an external tracker publishes /<robot>/tracked",
    )
    p.add_argument(
        "--domain-id",
        default=None,
        help="ROS_DOMAIN_ID (0..232); default: a free domain (simulation), ROS_DOMAIN_ID (--real)",
    )
    p.add_argument(
        "--discovery",
        default=None,
        help="ROS_AUTOMATIC_DISCOVERY_RANGE (default LOCALHOST; SUBNET for robots)",
    )
    p.add_argument(
        "--real-time-factor",
        default=0.0,
        help="cap simulated time at this multiple of wall time (0: no cap)",
    )
    p.add_argument(
        "--position-noise",
        default=0.0,
        metavar="M",
        help="tracker position noise, standard deviation in metres",
    )
    p.add_argument(
        "--heading-noise",
        default=0.0,
        metavar="RAD",
        help="tracker heading noise, standard deviation in radians",
    )
    p.add_argument(
        "--stale-timeout",
        default=0.5,
        metavar="S",
        help="controllers stop when their measurements are older (default 0.5 s)",
    )
    p.add_argument(
        "--cmd-timeout",
        default=0.5,
        metavar="S",
        help="the fleet sim stops a robot whose cmd_vel is older (default 0.5 s)",
    )
    p.add_argument(
        "--lockstep-timeout",
        default=0.5,
        metavar="S",
        help="wall seconds the fleet sim waits for commands at a control step",
    )
    p.add_argument(
        "--measurement-timeout",
        default=5.0,
        metavar="S",
        help="wall seconds the fleet sim waits for the tracker's or camera's measurements of a "
        "step before it takes that node for hung (default 5)",
    )
    p.add_argument(
        "--no-stop-on-convergence",
        action="store_true",
        help="run to sim.t_final even when the formation has converged",
    )
    p.add_argument(
        "--wall-timeout",
        default=600.0,
        metavar="S",
        help="stop after this many wall seconds (default 600)",
    )
    p.set_defaults(func=handle)
    r = ros_sub.add_parser(
        "recover",
        help="make an unfinished recording.mcap (launcher killed) readable",
        description=(
            "Rewrite MCAP as a finished file (summary, footer) holding every message up to its "
            "last complete chunk: what a launcher killed by SIGKILL leaves is rejected by "
            "seeking readers (Foxglove, mcap's make_reader). A finished file is left alone."
        ),
    )
    r.add_argument("mcap", metavar="MCAP", help="the recording (e.g. OUT/recording.mcap)")
    r.add_argument("--out", default=None, help="write the recovered file here instead")
    r.set_defaults(func=handle_recover)


def handle(args: argparse.Namespace) -> int:
    from circform.dynamics import ACTUATORS
    from circform.ros.launch import LaunchOptions, launch
    from circform.sensing import SENSORS

    cfg = config_from_args(args)
    models = (cfg.section("sensing")["kind"], cfg.section("actuation")["kind"])
    if cfg.section("plant")["kind"] != "kinematic":  # the fleet simulator runs its actuator too
        models = (models[0], ACTUATORS.default)
    modelled = (SENSORS.default, "camera")  # the camera node runs a [sensing] camera
    if models[0] not in modelled or models[1] != ACTUATORS.default:
        print(
            f"circform ros launch: note: sensing '{models[0]}' and actuation '{models[1]}' of the "
            "config are not modelled by the ROS nodes (tracker noise: --position-noise, "
            "--heading-noise; the fleet simulator is a unicycle with omega_max)",
            file=sys.stderr,
        )
    numbers = option_numbers(args)
    opts = LaunchOptions(
        real=args.real,
        tracker=not args.no_tracker,
        discovery=args.discovery or ("SUBNET" if args.real else None),
        stop_on_convergence=not args.no_stop_on_convergence,
        **numbers,
    )
    opts.check()

    def report(s: dict) -> int:  # printed once the outputs are written, before the teardown
        ros = s["ros"]
        t_conv = s["convergence_time_s"]
        lat = ros["command_latency_ms"]["mean"]
        print(
            f"{args.config}: stopped={ros['stopped_because']} converged={s['converged']} "
            f"t_conv={'-' if t_conv is None else f'{t_conv:.1f} s'} "
            f"|p|={s['final_order_parameter']:.2e} spread={s['final_center_spread_m']:.3f} m "
            f"sim={ros['sim_time_s']:.1f} s wall={ros['wall_time_s']:.1f} s "
            f"latency={'-' if lat is None else f'{lat:.2f} ms'}{mislabel_field(s)} "
            f"verdict={ros['verdict']} "
            f"-> {args.out}",
            flush=True,
        )
        for line in problems(ros):
            print(f"circform ros launch: {line}", file=sys.stderr, flush=True)
        return status(s)

    def status(s: dict) -> int:  # also the exit status of a forced (hung) ROS teardown
        return 0 if s["ros"]["verdict"] == "ok" else 1

    return status(launch(cfg, args.out, opts, on_written=report))


NUMBER_OPTIONS = {
    "real_time_factor": "must be a finite number >= 0 (0: no cap)",
    "position_noise": "must be a finite number >= 0 (metres)",
    "heading_noise": "must be a finite number >= 0 (radians)",
    "stale_timeout": "must be a finite number > 0 (seconds)",
    "cmd_timeout": "must be a finite number > 0 (seconds)",
    "lockstep_timeout": "must be a finite number > 0 (seconds)",
    "measurement_timeout": "must be a finite number > 0 (seconds)",
    "wall_timeout": "must be a finite number > 0 (seconds)",
}
"""The number options of ``ros launch`` and what each allows. argparse's own ``type=`` would
print its usage over several lines for a bad value; these are converted here, one line each."""


def option_numbers(args: argparse.Namespace) -> dict:
    """The numeric options of ``ros launch`` as numbers, or ConfigError naming option and value.

    Ranges are checked by :meth:`LaunchOptions.check`; ``--domain-id`` is an integer in 0..232.
    """
    from circform.ros.domain import MAX_DOMAIN_ID, check_domain_id

    out: dict = {}
    for name, allowed in NUMBER_OPTIONS.items():
        value = getattr(args, name)
        try:
            out[name] = float(value)
        except ValueError:
            raise ConfigError(f"--{name.replace('_', '-')}", value, allowed) from None
    domain = args.domain_id
    if domain is not None:
        allowed = f"expected an integer in 0..{MAX_DOMAIN_ID}"
        try:
            domain = int(domain, 10) if isinstance(domain, str) else domain
        except ValueError:
            raise ConfigError("--domain-id", args.domain_id, allowed) from None
        domain = check_domain_id(domain, "--domain-id")
    out["domain_id"] = domain
    return out


def problems(ros: dict) -> list[str]:
    """One line per thing that went wrong in a ROS run (dead nodes, robots that stood still)."""
    lines = [
        f"node {name} {dead['how']} during the run; the outputs hold what was recorded "
        f"up to t = {ros['sim_time_s']:.1f} s"
        for name, dead in ros["dead_nodes"].items()
    ]
    if ros.get("camera_records_refused"):
        refused = ros["camera_records_refused"]
        lines.append(
            f"{len(refused)} camera record(s) of what the robots saw were refused (counted as "
            f"nothing seen); the first: {refused[0]}"
        )
    if ros.get("measured_misses"):
        lines.append(
            f"the measurements (tracker or camera) were not there within the measurement timeout "
            f"{ros['measured_misses']} time(s): the simulation went on without them"
        )
    lines += [
        f"note: node {name} needed a forced end after the run: {node['how']}; stacks in "
        f"{node['stacks']}"
        for name, node in ros.get("shutdown", {}).items()
    ]
    if ros["degraded"]:
        still = ", ".join(f"robot{i} {s:.1f} s" for i, s in enumerate(ros["stopped_s"]) if s > 0)
        lines.append(f"degraded: robots stood still, stopped by a safety timeout: {still}")
    return lines


def handle_recover(args: argparse.Namespace) -> int:
    from pathlib import Path

    from circform.ros.recording import recover

    path = Path(args.mcap)
    if path.is_dir():
        raise ConfigError("MCAP", str(path), "is a folder; expected a recording (.mcap file)")
    if not path.is_file():
        raise ConfigError("MCAP", str(path), "no such file")
    out = None if args.out is None else Path(args.out)
    if out is not None and out.is_dir():
        raise ConfigError("--out", str(out), "is a folder; expected the name of a file to write")
    if out is not None and not out.parent.is_dir():
        raise ConfigError("--out", str(out), "its folder does not exist")
    done = recover(path, out)
    last = "-" if done.last_log_time_ns is None else f"{done.last_log_time_ns * 1e-9:.1f} s"
    state = "was finished" if done.was_finished else f"recovered, {done.lost_bytes} bytes lost"
    print(f"{done.path}: {state}; {done.messages} messages up to log time {last}")
    return 0
