"""The launcher behind ``circform ros launch CONFIG``: processes, recording, stop, summary.

From one run config (the TOML of ``circform run``) it starts the fleet simulator, the tracker and
one controller process per robot, all on simulated time, with one YAML parameter file for all of
them; records every topic to ``recording.mcap`` from a recorder node in its own process; stops
everything on Ctrl-C, on convergence (the config's ``[convergence]`` criteria,
:func:`circform.analysis.metrics.convergence`) or at ``sim.t_final``; and writes
``summary.json`` (the keys of ``circform run`` plus ``ros``: message rates, command latency),
``trajectory.npz``, ``params.yaml``, ``processes.json`` and one log per process under ``logs/``.

With ``real = True`` only the controllers (and optionally the tracker) start, on wall-clock time,
for robots that already publish ``/<robot>/odom`` and take ``/<robot>/cmd_vel``.

The ROS environment of the children is set here (:func:`ros_environment`), never by hand.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from circform.analysis.metrics import convergence
from circform.errors import ConfigError, StateError
from circform.io import write_json
from circform.ros import require_ros, robot_names, topic
from circform.ros.control import law_node_parameters
from circform.ros.tracker import neighbor_names

RMW = "rmw_fastrtps_cpp"
STOP_GRACE_S = 5.0
"""Seconds a child gets to exit after SIGINT before it is killed."""

STARTUP_TIMEOUT_S = 60.0
"""Wall seconds the nodes get to start and discover each other."""

CHECK_EVERY_S = 0.5
"""Wall seconds between two checks of convergence and of the children."""


def ros_environment(
    domain_id: int | None = None, *, discovery: str | None = None, log_dir: Path | None = None
) -> dict[str, str]:
    """The environment variables the ROS 2 wheels need, for this process and its children.

    ``RMW_IMPLEMENTATION`` is Fast DDS; node logs are unbuffered (they go to files);
    ``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE``
    come from the arguments, else from the current environment, else ``0`` and ``LOCALHOST``.
    (The wheels set their own ``LD_LIBRARY_PATH`` when Python starts.)
    """
    env = {
        "RMW_IMPLEMENTATION": RMW,
        "PYTHONUNBUFFERED": "1",
        "RCUTILS_LOGGING_BUFFERED_STREAM": "0",
    }
    if domain_id is None:
        domain_id = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    if not 0 <= domain_id <= 232:
        raise ConfigError("domain_id", domain_id, "must be an integer in 0..232")
    env["ROS_DOMAIN_ID"] = str(domain_id)
    discovery = discovery or os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    allowed = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF")
    if discovery not in allowed:
        raise ConfigError("discovery", discovery, f"allowed: {', '.join(allowed)}")
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery
    if log_dir is not None:
        env["ROS_LOG_DIR"] = str(log_dir)
    return env


@dataclass
class LaunchOptions:
    """Everything ``circform ros launch`` takes besides the config."""

    real: bool = False
    tracker: bool = True
    domain_id: int | None = None
    discovery: str | None = None
    real_time_factor: float = 0.0
    position_noise: float = 0.0
    heading_noise: float = 0.0
    stale_timeout: float = 0.5
    cmd_timeout: float = 0.5
    lockstep_timeout: float = 0.5
    stop_on_convergence: bool = True
    wall_timeout: float = 600.0
    extra: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Parameter overrides by node role (``controller``, ``tracker``, ``fleet_sim``)."""


def node_parameters(cfg: Any, opts: LaunchOptions) -> dict[str, dict[str, Any]]:
    """The ``params.yaml`` content: fully qualified node name -> parameters."""
    robots_cfg, law_cfg, sim, graph_cfg = (
        cfg.section(s) for s in ("robots", "law", "sim", "graph")
    )
    n = robots_cfg["n"]
    robots = robot_names(n)
    edges = [int(v) for pair in (graph_cfg.get("edges") or []) for v in pair]
    directed = bool(graph_cfg.get("directed", False))
    graph = {"graph": graph_cfg["kind"], "edges": edges, "directed": directed}
    neighbors = neighbor_names(robots, **graph)
    control_dt = sim["control_dt"] or sim["dt"]
    law = cfg.make_law()
    common = {"use_sim_time": not opts.real}
    params: dict[str, dict[str, Any]] = {}
    for robot, mine in zip(robots, neighbors, strict=True):
        p = {
            **common,
            "robot": robot,
            "neighbors": mine,
            **law_node_parameters(law, law_cfg["kind"]),
            "v": float(robots_cfg["v"]),
            "control_rate": 1.0 / control_dt,
            "stale_timeout": opts.stale_timeout,
        }
        if robots_cfg["omega_max"] is not None:
            p["omega_max"] = float(robots_cfg["omega_max"])
        params[f"{robot}_controller"] = {**p, **opts.extra.get("controller", {})}
    tracker = {
        **common,
        "robots": robots,
        **graph,
        "position_noise": opts.position_noise,
        "heading_noise": opts.heading_noise,
        "seed": int(cfg.section("init")["seed"]),
        "stale_timeout": opts.stale_timeout,
        "sync": not opts.real,
        "rate": 0.0,
    }
    params["circform_tracker"] = {**tracker, **opts.extra.get("tracker", {})}
    if not opts.real:
        x0 = cfg.initial_states()[0]
        fleet = {
            "robots": robots,
            "initial_poses": [float(v) for v in x0.ravel()],
            "dt": float(sim["dt"]),
            "real_time_factor": opts.real_time_factor,
            "cmd_timeout": opts.cmd_timeout,
            "lockstep": True,
            "lockstep_every": int(round(control_dt / sim["dt"])),
            "lockstep_timeout": opts.lockstep_timeout,
            "odom_subscribers": 2 if opts.tracker else 1,
        }
        if robots_cfg["omega_max"] is not None:
            fleet["omega_max"] = float(robots_cfg["omega_max"])
        if cfg.section("plant")["kind"] != "kinematic":  # bodies: the engine builds the plant
            fleet["run_config"] = json.dumps({**cfg.to_dict(), "robots": cfg.section("robots")})
        params["circform_fleet_sim"] = {**fleet, **opts.extra.get("fleet_sim", {})}
    return params


def write_params_yaml(path: Path, params: dict[str, dict[str, Any]]) -> Path:
    """Write a ROS 2 parameter file (YAML; values in JSON flow style, which YAML reads)."""
    lines = []
    for node, values in params.items():
        lines += [f"/{node}:", "  ros__parameters:"]
        for key, value in values.items():
            if isinstance(value, float) and math.isinf(value):
                value_text = ".inf" if value > 0 else "-.inf"
            else:
                value_text = json.dumps(value)
            lines.append(f"    {key}: {value_text}")
    path.write_text("\n".join(lines) + "\n")
    return path


@dataclass
class Child:
    """One started process and its log."""

    name: str
    module: str
    proc: subprocess.Popen
    log: Path
    required: bool

    def last_line(self) -> str:
        lines = [ln for ln in self.log.read_text(errors="replace").splitlines() if ln.strip()]
        return lines[-1] if lines else f"{self.name} exited with status {self.proc.returncode}"


class _StopRequest:
    """Signal handler: the first SIGINT/SIGTERM asks for a clean stop, the second interrupts."""

    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True


def start_child(name: str, module: str, params: Path, logs: Path, env: dict, required: bool):
    """Start ``python -m module`` as node ``name`` with the parameter file."""
    log = logs / f"{name}.log"
    cmd = [sys.executable, "-m", module, "--ros-args", "-r", f"__node:={name}"]
    cmd += ["--params-file", str(params)]
    with open(log, "wb") as fh:
        proc = subprocess.Popen(
            cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, start_new_session=True
        )
    return Child(name, module, proc, log, required)


def stop_children(children: list[Child]) -> None:
    """SIGINT every running child, wait up to :data:`STOP_GRACE_S`, then kill what is left."""
    for c in children:
        if c.proc.poll() is None:
            c.proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + STOP_GRACE_S
    for c in children:
        try:
            c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            c.proc.kill()
            c.proc.wait()


def launch(cfg: Any, out: Path, opts: LaunchOptions | None = None) -> dict[str, Any]:
    """Run ``cfg`` on the ROS 2 stack; write the outputs into ``out``; return the summary."""
    require_ros("circform ros launch")
    opts = opts or LaunchOptions()
    if cfg.section("init")["batch"] != 1:
        raise ConfigError("init.batch", cfg.section("init")["batch"], "ROS runs one trial: use 1")
    out = Path(out)
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    env_ros = ros_environment(opts.domain_id, discovery=opts.discovery, log_dir=logs)
    os.environ.update(env_ros)
    env = {**os.environ, **env_ros}
    params = node_parameters(cfg, opts)
    params_file = write_params_yaml(out / "params.yaml", params)
    roles = {
        "circform_fleet_sim": "circform.ros.fleet_sim",
        "circform_tracker": "circform.ros.tracker",
    }
    if not opts.tracker:
        roles.pop("circform_tracker")
    plan = [(name, mod, True) for name, mod in roles.items() if name in params]
    plan += [
        (name, "circform.ros.controller", False) for name in params if name.endswith("_controller")
    ]

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from circform.ros.recorder import make_recorder

    robots = robot_names(cfg.section("robots")["n"])
    context = rclpy.Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    children: list[Child] = []
    recorder = None
    stop = _StopRequest()
    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    reason = "interrupted"
    wall0 = time.monotonic()
    try:
        recorder, record = make_recorder(
            robots, out / "recording.mcap", use_sim_time=not opts.real, context=context
        )
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(recorder)
        # the clock last: the recorder must hear every publisher before simulated time starts
        plan.sort(key=lambda p: p[0] == "circform_fleet_sim")
        for name, module, required in plan:
            if name == "circform_fleet_sim":
                wait_for_publishers(executor, recorder, robots, children, opts, stop)
            children.append(start_child(name, module, params_file, logs, env, required))
            write_json(out / "processes.json", {c.name: c.proc.pid for c in children})
        reason = supervise(cfg, opts, executor, record, children, wall0, stop)
    except KeyboardInterrupt:
        reason = "interrupted"
    finally:
        # the clock first, then let the recorder write what is still queued, then the rest
        stop_children([c for c in children if c.name == "circform_fleet_sim"])
        if recorder is not None:
            drain(executor, record)
        stop_children(children)
        if recorder is not None:
            recorder.close()
            recorder.destroy_node()
        rclpy.try_shutdown(context=context)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    wall = time.monotonic() - wall0
    return write_summary(cfg, opts, record, out, reason, wall, children)


def drain(executor: Any, record: Any, quiet_s: float = 0.3, limit_s: float = 10.0) -> None:
    """Spin the recorder until no message has come for ``quiet_s`` (at most ``limit_s``)."""
    deadline = time.monotonic() + limit_s
    last_count, last_change = -1, time.monotonic()
    while time.monotonic() < deadline and time.monotonic() - last_change < quiet_s:
        executor.spin_once(timeout_sec=0.05)
        count = sum(record.counts.values())
        if count != last_count:
            last_count, last_change = count, time.monotonic()


def wait_for_publishers(executor, node, robots, children, opts, stop) -> None:
    """Spin until the recorder sees a publisher on every robot's command and tracker topic."""
    topics = [topic(r, "cmd_vel") for r in robots]
    if opts.tracker:
        topics += [topic(r, "tracked") for r in robots]
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while time.monotonic() < deadline:
        if stop.requested or all(node.count_publishers(t) > 0 for t in topics):
            return
        for c in children:
            if c.proc.poll() is not None:
                raise StateError(f"{c.name}: {c.last_line()}")
        executor.spin_once(timeout_sec=0.05)
    missing = [t for t in topics if node.count_publishers(t) == 0]
    raise StateError(f"no publisher on {', '.join(missing)} after {STARTUP_TIMEOUT_S} s")


def supervise(cfg, opts, executor, record, children, wall0, stop: _StopRequest) -> str:
    """Spin the recorder until a stop condition; return why the run stopped."""
    sim, robots_cfg, omega0 = cfg.section("sim"), cfg.section("robots"), cfg.make_law().omega0
    criteria = cfg.criteria()
    control_dt = sim["control_dt"] or sim["dt"]
    next_check = next_snapshot = time.monotonic()
    while True:
        executor.spin_once(timeout_sec=0.02)
        if stop.requested:
            return "interrupted"
        now = time.monotonic()
        if opts.real and now >= next_snapshot:
            record.snapshot(int((now - wall0) * 1e9))
            next_snapshot += control_dt
        if now < next_check:
            continue
        next_check = now + CHECK_EVERY_S
        for c in children:
            code = c.proc.poll()
            if code is None:
                continue
            if code == 2 or (c.required and code != 0):
                raise StateError(f"{c.name}: {c.last_line()}")
            if c.required:
                return f"{c.name} exited"
        if now - wall0 > opts.wall_timeout:
            return f"wall timeout ({opts.wall_timeout} s)"
        t, x, _, _ = record.samples()
        if len(t) == 0:
            continue
        if t[-1] - (t[0] if opts.real else 0.0) >= sim["t_final"] - 1e-9:
            return "t_final"
        if opts.stop_on_convergence:
            conv = convergence(t, x[None], v=robots_cfg["v"], omega0=omega0, criteria=criteria)
            if conv["converged"][0]:
                return "converged"


def rates(record: Any, sim_s: float, wall_s: float) -> dict[str, Any]:
    """Messages per second of each topic kind, per robot for per-robot topics.

    ``sim_s`` and ``wall_s`` are the simulated and wall time from the first step to the last
    recorded (start-up excluded; the run may go on a little after the stop condition).
    """
    n = record.n
    out = {}
    for kind, count in sorted(record.counts.items()):
        per_robot = ("odom", "cmd_vel", "cmd_vel_stamped", "tracked", "controller_stats")
        per = count / n if kind in per_robot else count
        out[kind] = {
            "messages": count,
            "per_robot_sim_hz": per / sim_s if sim_s > 0 else None,
            "per_robot_wall_hz": per / wall_s if wall_s > 0 else None,
        }
    return out


def write_summary(cfg, opts, record, out: Path, reason: str, wall_s: float, children) -> dict:
    """Build the Trajectory of the run, then ``summary.json`` with the ``ros`` statistics."""
    from circform.sim import make_problem
    from circform.trajectory import Trajectory

    t, x, omega, vis = record.samples()
    keep = t <= cfg.section("sim")["t_final"] + 1e-9 if not opts.real else slice(None)
    t, x, omega, vis = t[keep], x[keep], omega[keep], vis[keep]
    if len(t) < 2:
        raise StateError(
            f"ROS run stopped ({reason}) before two complete steps were recorded; "
            f"see the logs in {out / 'logs'}"
        )
    kwargs = cfg.simulate_kwargs()
    kwargs.pop("backend")  # a backend runs a problem; making one takes none
    problem = make_problem(x[0][None], **kwargs, progress=False)
    config = dict(problem.config)
    params = node_parameters(cfg, opts)
    config["ros"] = {"mode": "real" if opts.real else "sim", "parameters": params}
    traj = Trajectory(
        t=t - t[0] if opts.real else t,
        x=x[None],
        omega=omega[None],
        n_visible=vis[None],
        coincident_events=np.zeros(1, dtype=np.int64),
        config=config,
        status="ok" if reason in ("converged", "t_final") else reason,
        wall_time_s=wall_s,
    )
    traj.save(out / "trajectory.npz")
    summary = traj.summary()
    stats = [record.controller_stats.get(i) for i in range(record.n)]
    got = [s for s in stats if s]
    means = [s[1] for s in got if s[0] > 0]
    sim_s = float(t[-1] - t[0])
    run_sim_s, run_wall_s = record.running()
    loop = np.asarray(record.loop_latency_s)
    summary["ros"] = {
        "stopped_because": reason,
        "sim_time_s": sim_s,
        "wall_time_s": wall_s,
        "running_wall_time_s": run_wall_s,
        "real_time_factor": run_sim_s / run_wall_s if run_wall_s > 0 else None,
        "message_rates": rates(record, run_sim_s, run_wall_s),
        "control_rate_hz": {
            "configured": 1.0 / (cfg.section("sim")["control_dt"] or cfg.section("sim")["dt"]),
            "achieved_sim": [
                record.cmd_counts.get(i, 0) / run_sim_s if run_sim_s > 0 else None
                for i in range(record.n)
            ],
            "achieved_wall": [
                record.cmd_counts.get(i, 0) / run_wall_s if run_wall_s > 0 else None
                for i in range(record.n)
            ],
        },
        "command_latency_ms": {
            "what": "measurement received -> Twist published, inside each controller (wall)",
            "mean": 1e3 * float(np.mean(means)) if means else None,
            "max": 1e3 * max(s[2] for s in got) if got else None,
        },
        "loop_latency_ms": {
            "what": "odom received -> that robot's next cmd_vel received, at the recorder (wall)",
            "mean": 1e3 * float(loop.mean()) if loop.size else None,
            "p95": 1e3 * float(np.percentile(loop, 95)) if loop.size else None,
        },
        "stops": [int(s[3]) if s else None for s in stats],
        "lockstep_misses": int(record.fleet_stats[1]) if len(record.fleet_stats) > 1 else None,
        "exit_codes": {c.name: c.proc.returncode for c in children},
    }
    write_json(out / "summary.json", summary)
    return summary
