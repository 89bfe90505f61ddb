"""The launcher behind ``circform ros launch CONFIG``: processes, recording, stop, summary.

From one run config (the TOML of ``circform run``) it starts the fleet simulator, the tracker and
one controller process per robot, all on simulated time, with one YAML parameter file for all of
them; records every topic to ``recording.mcap`` from a recorder node in its own process; stops
everything on Ctrl-C, on convergence (the config's ``[convergence]`` criteria,
:func:`circform.analysis.metrics.convergence`) or at ``sim.t_final``; and writes
``summary.json`` (the keys of ``circform run`` plus ``ros``: message rates, command latency),
``trajectory.npz``, ``params.yaml``, ``processes.json`` and one log per process under ``logs/``.

Robustness:

- A simulated-time launch runs in a ROS domain of its own (:mod:`circform.ros.domain`): the first
  free one, or ``--domain-id`` if that one is free (else refused); the claim lasts as long as any
  process of the launch.
- Every node dies with the launcher, whatever ends it (:mod:`circform.ros.lifeline`), and the
  launcher stops quickly, writing its outputs, when the process that started it has ended
  (``ros.stopped_because`` = ``parent ended``).
- The recording is flushed in small chunks every :data:`FLUSH_EVERY_S`: after a SIGKILL it can be
  read up to its last complete chunk (:mod:`circform.ros.recording`).
- A required node (fleet simulator, tracker) that dies ends the run: the summary and the
  trajectory are still written from what was recorded, naming the node and its exit status.
- Time the robots stood still (a controller's stale-measurement stop, the simulator's
  ``cmd_timeout``) makes the run *degraded*, with how long per robot.

With ``real = True`` only the controllers (and optionally the tracker) start, on wall-clock time,
for robots that already publish ``/<robot>/odom`` and take ``/<robot>/cmd_vel``.

The ROS environment of the children is set here (:func:`ros_environment`), never by hand.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from circform.analysis.metrics import convergence
from circform.analysis.summary import mark_degraded
from circform.errors import ConfigError, StateError, require_positive
from circform.io import write_json
from circform.outputs import check_out_path
from circform.ros import MEASURED_TOPIC, require_ros, robot_names, topic
from circform.ros.camera_node import IDENTITIES_TOPIC, use_camera
from circform.ros.control import law_node_parameters
from circform.ros.domain import DomainClaim, check_domain_id, claim_domain
from circform.ros.lifeline import child_environment, detached, watch_parent
from circform.ros.recorder import RECORDED_TOPIC
from circform.ros.shm import ShmReport
from circform.ros.shm import clean as shm_clean
from circform.ros.teardown import bounded_teardown, hang_if_asked
from circform.ros.tracker import neighbor_names

RMW = "rmw_fastrtps_cpp"
STOP_GRACE_S = 5.0
"""Seconds a child gets to exit after SIGINT; then it is asked for its stacks (SIGUSR1, written to
its log) and, :data:`STACKS_WAIT_S` later, killed. A node's own teardown is bounded well within
this (``params.NODE_TEARDOWN_S``), so a node is killed only when it hangs before its teardown."""

STACKS_WAIT_S = 1.0
"""Seconds between the stack request (SIGUSR1) to a child that outlived its grace and its kill."""

STOP_POLL_S = 0.02
"""Wall seconds between two looks at the children being stopped (the resolution of ``stop_s``)."""

STARTUP_TIMEOUT_S = 60.0
"""Wall seconds the nodes get to start and discover each other."""

CHECK_EVERY_S = 0.5
"""Wall seconds between two checks of convergence and of the children."""

FLUSH_EVERY_S = 1.0
"""Wall seconds between two flushes of the recording (each flush closes an MCAP chunk)."""

STOPPED_FRACTION = 0.01
"""A robot whose applied forward speed is below this fraction of ``robots.v`` stands still."""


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
        text = os.environ.get("ROS_DOMAIN_ID", "0") or "0"
        try:
            domain_id = int(text)
        except ValueError:
            raise ConfigError("ROS_DOMAIN_ID", text, "expected an integer in 0..232") from None
    env["ROS_DOMAIN_ID"] = str(check_domain_id(domain_id))
    discovery = discovery or os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = check_discovery(discovery, "discovery")
    if log_dir is not None:
        env["ROS_LOG_DIR"] = str(log_dir)
    return env


DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF")
"""The values of ``ROS_AUTOMATIC_DISCOVERY_RANGE``."""


def check_discovery(value: str, field: str = "--discovery") -> str:
    """``value`` if it is a discovery range of :data:`DISCOVERY_RANGES`, else ConfigError."""
    if value not in DISCOVERY_RANGES:
        raise ConfigError(field, value, f"allowed: {', '.join(DISCOVERY_RANGES)}")
    return value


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
    measurement_timeout: float = 5.0
    """Wall seconds the fleet simulator waits for the tracker's or camera's measurements of a
    step before it takes that node for hung (``fleet_sim.measured_timeout``)."""
    stop_on_convergence: bool = True
    wall_timeout: float = 600.0
    extra: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Parameter overrides by node role (``controller``, ``tracker``, ``fleet_sim``)."""

    def check(self) -> None:
        """Refuse a value no node would take, before anything starts (ConfigError: option)."""
        timeouts = ("stale_timeout", "cmd_timeout", "lockstep_timeout", "measurement_timeout")
        for name in (*timeouts, "wall_timeout"):
            require_positive(f"--{name.replace('_', '-')}", getattr(self, name))
        for name in ("real_time_factor", "position_noise", "heading_noise"):
            require_positive(f"--{name.replace('_', '-')}", getattr(self, name), allow_zero=True)
        if self.discovery is not None:
            check_discovery(self.discovery)
        if self.domain_id is not None:
            check_domain_id(self.domain_id, "--domain-id")
        if not self.tracker and not self.real:
            raise ConfigError(
                "--no-tracker",
                True,
                "only with --real (an external tracker); a simulated run needs the tracker: "
                "without it the controllers get no measurements",
            )


def graph_parameters(described: dict[str, Any]) -> dict[str, Any]:
    """The tracker's ``graph``, ``edges`` (flat) and ``directed`` for a described graph.

    A kind the robot count alone determines keeps its name; any other (an edge list, a graph
    kind of your own) is handed over as its edge list, so every ``[graph]`` kind runs in ROS.
    """
    edges = [int(v) for pair in described.get("edges", []) for v in pair]
    directed = bool(described.get("directed", False))
    return {"graph": described["kind"], "edges": edges, "directed": directed}


def node_parameters(cfg: Any, opts: LaunchOptions) -> dict[str, dict[str, Any]]:
    """The ``params.yaml`` content: fully qualified node name -> parameters."""
    robots_cfg, law_cfg, sim = (cfg.section(s) for s in ("robots", "law", "sim"))
    n = robots_cfg["n"]
    robots = robot_names(n)
    graph = graph_parameters(cfg.make_graph().describe())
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
    use_camera(params, cfg, common)  # [sensing] kind = "camera": the camera node, not the tracker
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
            "stamped": True,  # every controller of a launch sends cmd_vel_stamped
            "odom_subscribers": 2 if opts.tracker else 1,
            "t_final": float(sim["t_final"]),
            "recorder_topic": RECORDED_TOPIC,
            "measured_topic": MEASURED_TOPIC,  # lock-step includes the tracker or camera
            "measured_timeout": opts.measurement_timeout,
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
    stopped_by_launcher: bool = False
    stop_s: float | None = None
    """Wall seconds from the launcher's SIGINT to this child's end (None: not stopped by it)."""
    forced: str | None = None
    """How the launcher's stop had to end it: ``"teardown"`` (its bounded ROS teardown hung: it
    ended itself with ``TEARDOWN_HUNG_STATUS``), ``"killed"`` (still running after the grace:
    stacks requested, then SIGKILL); None: it exited cleanly or was not stopped by the launcher."""

    @property
    def died(self) -> bool:
        """Whether it ended on its own (not stopped by the launcher)."""
        return self.proc.poll() is not None and not self.stopped_by_launcher

    def last_line(self) -> str:
        lines = [ln for ln in self.log.read_text(errors="replace").splitlines() if ln.strip()]
        return lines[-1] if lines else ""

    def failure(self) -> str:
        """``"<name> <how it ended>"``; with its error line when it refused its parameters."""
        text = f"{self.name} {describe_exit(self.proc.returncode)}"
        line = self.last_line()
        if self.proc.returncode == 2 and "error:" in line:
            text += f" ({line[line.index('error:') :]})"
        return text


def describe_exit(code: int | None) -> str:
    """How a process ended, from its ``returncode``: ``killed by SIGKILL``, ``exited with 1``."""
    if code is None:
        return "is running"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"killed by {name}"
    return f"exited with status {code}"


class _StopRequest:
    """Signal handler: the first SIGINT/SIGTERM asks for a clean stop, the second interrupts.

    :meth:`parent_ended` (from the parent watch) asks for a quick stop: the process that started
    the launch is gone, nobody waits for the run any more; its outputs are still written.
    """

    def __init__(self) -> None:
        self.requested = False
        self.parent_gone = False

    def __call__(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def parent_ended(self) -> None:
        self.parent_gone = True
        self.requested = True

    @property
    def reason(self) -> str:
        return PARENT_GONE if self.parent_gone else "interrupted"


PARENT_GONE = "parent ended"
"""``ros.stopped_because`` of a launch whose parent process ended (it stops quickly)."""

PARENT_GONE_GRACE_S = 0.0
"""Seconds a child gets to exit after SIGINT when the launcher's parent has ended: none, it is
killed at once (a node holds no output; the launcher writes them all), so that the whole launch
is gone within about a second of its parent (``tests/test_ros_isolation.py``)."""


def start_child(
    name: str,
    module: str,
    params: Path,
    logs: Path,
    env: dict,
    required: bool,
    *,
    keep_fds: tuple[int, ...] = (),
) -> Child:
    """Start ``python -m module`` as node ``name`` with the parameter file.

    The node dies with this process (:func:`circform.ros.lifeline.child_environment`) and runs
    in its own session (a Ctrl-C in the terminal reaches the launcher only, which stops the
    nodes in order). ``keep_fds`` are inherited (the domain claim).
    """
    log = logs / f"{name}.log"
    cmd = [sys.executable, "-m", module, "--ros-args", "-r", f"__node:={name}"]
    cmd += ["--params-file", str(params)]
    with open(log, "wb") as fh:
        proc = subprocess.Popen(
            cmd,
            stdout=fh,
            stderr=subprocess.STDOUT,
            env=child_environment(env),
            start_new_session=True,
            pass_fds=keep_fds,
        )
    return Child(name, module, proc, log, required)


def stop_children(children: list[Child], grace_s: float = STOP_GRACE_S) -> None:
    """SIGINT every running child and wait up to ``grace_s``; a child still running then writes
    its stacks to its log (SIGUSR1, :data:`STACKS_WAIT_S`) and is killed. With ``grace_s`` 0
    (the launcher's parent has ended) every child is killed at once, without stacks.

    Marks :attr:`Child.forced` for a child that needed it: ``killed`` (not with ``grace_s`` 0),
    or ``teardown`` when it ended itself after a hung ROS teardown
    (``params.TEARDOWN_HUNG_STATUS``), and :attr:`Child.stop_s` for every child it stopped."""
    from circform.ros.params import STACKS_SIGNAL, TEARDOWN_HUNG_STATUS

    stopping = [c for c in children if c.proc.poll() is None]
    start = time.monotonic()
    for c in stopping:
        c.stopped_by_launcher = True
        c.proc.send_signal(signal.SIGINT)
    late = _wait_ended(stopping, start, start + grace_s)
    if grace_s > 0 and late:
        for c in late:
            with contextlib.suppress(ProcessLookupError):
                c.proc.send_signal(STACKS_SIGNAL)
        late = _wait_ended(late, start, time.monotonic() + STACKS_WAIT_S)
    for c in late:
        c.proc.kill()
        c.proc.wait()
        if grace_s > 0:  # with no grace the kill is the plan, not a forced end
            c.forced = "killed"
    for c in stopping:
        if c.stop_s is None:
            c.stop_s = time.monotonic() - start
        if c.forced is None and c.proc.returncode == TEARDOWN_HUNG_STATUS:
            c.forced = "teardown"


def _wait_ended(children: list[Child], start: float, deadline: float) -> list[Child]:
    """Reap ``children`` as they end, until all have or ``deadline`` (monotonic); set each
    one's :attr:`Child.stop_s` from ``start``; return those still running."""
    running = list(children)
    while True:
        now = time.monotonic()
        for c in [c for c in running if c.proc.poll() is not None]:
            c.stop_s = now - start
            running.remove(c)
        if not running or now >= deadline:
            return running
        time.sleep(min(STOP_POLL_S, max(0.0, deadline - now)))


def shutdown_report(children: list[Child], grace_s: float = STOP_GRACE_S) -> dict[str, Any]:
    """The nodes the launcher's stop had to force (:attr:`Child.forced`): exit status and what
    happened, with where their stacks are. Empty for a launch whose nodes all exited cleanly."""
    from circform.ros.params import NODE_TEARDOWN_S, TEARDOWN_HUNG_STATUS

    how = {
        "teardown": f"its ROS teardown did not finish within {NODE_TEARDOWN_S:g} s after its "
        f"work was done (middleware hang): it wrote its stacks and ended with status "
        f"{TEARDOWN_HUNG_STATUS}",
        "killed": f"still running {grace_s:g} s after SIGINT: its stacks were requested "
        f"(SIGUSR1), then it was killed",
    }
    return {
        c.name: {
            "exit_status": c.proc.returncode,
            "forced": c.forced,
            "how": how[c.forced],
            "stacks": str(c.log),
        }
        for c in children
        if c.forced is not None
    }


def launch(
    cfg: Any,
    out: Path,
    opts: LaunchOptions | None = None,
    on_written: Callable[[dict[str, Any]], int | None] | None = None,
) -> dict[str, Any]:
    """Run ``cfg`` on the ROS 2 stack; write the outputs into ``out``; return the summary.

    ``on_written(summary)`` is called as soon as the outputs are on disk, before the ROS
    teardown, which is bounded (:data:`TEARDOWN_S`) and may end the process (parent gone, or a
    Fast DDS deadlock): what it reports is not lost with it, and the exit status it returns (an
    int; else 1) is the status of that forced end."""
    require_ros("circform ros launch")
    opts = opts or LaunchOptions()
    if cfg.section("init")["batch"] != 1:
        raise ConfigError("init.batch", cfg.section("init")["batch"], "ROS runs one trial: use 1")
    opts.check()
    out = check_out_path(out, names=LAUNCH_OUTPUTS)
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    with hold_out_dir(out), launch_domain(opts) as claim:
        return _launch(cfg, out, opts, claim, on_written)


LAUNCH_OUTPUTS = (
    "summary.json",
    "trajectory.npz",
    "recording.mcap",
    "params.yaml",
    "processes.json",
    "logs/launch.lock",
)
"""What a launch writes into ``--out`` (checked before anything starts)."""


@contextlib.contextmanager
def hold_out_dir(out: Path) -> Iterator[None]:
    """An exclusive lock on ``out`` for the launch: a second launch into it is refused."""
    fd = os.open(out / "logs" / "launch.lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ConfigError(
                "--out", str(out), "another circform ros launch is writing there; choose a folder"
            ) from None
        yield
    finally:
        os.close(fd)


def launch_domain(opts: LaunchOptions) -> DomainClaim:
    """The domain of a launch: its own free one on simulated time, the robots' one with ``real``.

    Simulated time: ``opts.domain_id`` when it is free, else the first free domain (the
    environment's ``ROS_DOMAIN_ID`` is not used: a simulated run is a world of its own). Real
    robots: ``opts.domain_id``, else ``ROS_DOMAIN_ID``, else 0, not claimed (the robots' drivers
    are there; simulated launches see their participants and keep away).
    """
    if not opts.real:
        return claim_domain(opts.domain_id)
    domain = opts.domain_id
    if domain is None:
        domain = int(ros_environment()["ROS_DOMAIN_ID"])
    return DomainClaim(check_domain_id(domain, "--domain-id"), -1, None)


def _launch(
    cfg: Any,
    out: Path,
    opts: LaunchOptions,
    claim: DomainClaim,
    on_written: Callable[[dict[str, Any]], int | None] | None,
) -> dict[str, Any]:
    logs = out / "logs"
    env_ros = ros_environment(claim.domain_id, discovery=opts.discovery, log_dir=logs)
    os.environ.update(env_ros)
    env = {**os.environ, **env_ros}
    params = node_parameters(cfg, opts)
    params_file = write_params_yaml(out / "params.yaml", params)
    roles = {
        "circform_fleet_sim": "circform.ros.fleet_sim",
        "circform_tracker": "circform.ros.tracker",
        "circform_camera": "circform.ros.camera_node",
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
    from circform.scene.ros import scene_builder_for_config as recording_scene

    robots = robot_names(cfg.section("robots")["n"])
    context = rclpy.Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    children: list[Child] = []
    recorder = executor = None
    stop = _StopRequest()
    stop_signals = (signal.SIGINT, signal.SIGTERM) + (() if detached() else (signal.SIGHUP,))
    previous = {sig: signal.signal(sig, stop) for sig in stop_signals}
    watch_parent(stop.parent_ended)  # the launch does not outlive what started it
    reason, decided_at = "interrupted", None
    status = 1  # the exit status of a forced teardown, until on_written gives the run's own
    wall0 = time.monotonic()
    try:
        recorder, record = make_recorder(
            robots,
            out / "recording.mcap",
            use_sim_time=not opts.real,
            context=context,
            scene=recording_scene(cfg),
            camera="circform_camera" in params,
        )
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(recorder)
        # the clock last: the recorder must hear every publisher before simulated time starts
        plan.sort(key=lambda p: p[0] == "circform_fleet_sim")
        for name, module, required in plan:
            if name == "circform_fleet_sim":
                wait_for_publishers(executor, recorder, robots, children, opts, stop)
            if stop.requested:
                break
            child = start_child(
                name, module, params_file, logs, env, required, keep_fds=claim.inherit()
            )
            children.append(child)
            write_processes(out, claim.domain_id, children)
        reason, decided_at = supervise(cfg, opts, executor, recorder, children, wall0, stop)
    except KeyboardInterrupt:
        reason = stop.reason
    finally:
        if stop.parent_gone:  # quickly: every node at once, the recording as it is
            reason = PARENT_GONE
            stop_children(children, PARENT_GONE_GRACE_S)
        # the clock first, then let the recorder write what is still queued, then the rest
        stop_children([c for c in children if c.name == "circform_fleet_sim"])
        if recorder is not None and not stop.parent_gone:
            camera = [c for c in children if c.name == "circform_camera"]

            def camera_record_due() -> bool:  # the last steps' camera record is on its way
                return bool(camera) and camera[0].proc.poll() is None and record.slots_due()

            drain(executor, record, waiting=camera_record_due)
        stop_children(children)
        if children:  # every node's exit status, and the ends that had to be forced
            # and the shared memory of nodes that died without removing it (SIGKILL, a crash)
            write_processes(out, claim.domain_id, children, final=True, shm=shm_clean())
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        try:
            if recorder is not None:
                recorder.close()  # the recording is finished on disk
                wall = time.monotonic() - wall0
                summary = write_summary(
                    cfg, opts, record, out, reason, wall, children, t_end=decided_at
                )
                if on_written is not None:
                    got = on_written(summary)
                    status = got if isinstance(got, int) else status
        finally:  # the ROS side last, once every output is written
            limit = PARENT_GONE_TEARDOWN_S if stop.parent_gone else TEARDOWN_S
            with bounded(limit, logs / "teardown.log", status):
                hang_if_asked("launcher")
                if executor is not None:
                    executor.shutdown()
                if recorder is not None:
                    recorder.destroy_node()
                rclpy.try_shutdown(context=context)
                context.destroy()  # and with it the DDS participant, within the bound
    return summary


TEARDOWN_S = 3.0
"""Wall seconds the launcher's own ROS teardown may take (its executor, the recorder node, its
context and DDS participant), once the outputs are written and the result line printed; past
that the stacks go to ``logs/teardown.log`` and the process ends with the run's own exit status
(what ``on_written`` returned: 0 for a good run), so that a middleware hang neither turns a good
run into a failure nor makes it wait. Fast DDS can deadlock there (:mod:`circform.ros.teardown`):
seen once, destroying a publisher after the nodes had been killed while the fleet simulator
was stopped (SIGSTOP)."""

PARENT_GONE_TEARDOWN_S = 1.0
""":data:`TEARDOWN_S` when the launcher's parent has ended (the whole launch must be gone fast)."""


@contextlib.contextmanager
def bounded(limit_s: float, log: Path, status: int) -> Iterator[None]:
    """End the process with ``status`` if the block takes longer than ``limit_s`` wall seconds,
    even if it hangs in C code holding the GIL (:func:`circform.ros.teardown.bounded_teardown`:
    every stack goes to ``log`` first, after a line saying what happened). ``log`` is removed
    when the block finishes in time."""
    with open(log, "w") as fh:
        fh.write(
            f"circform ros launch (pid {os.getpid()}): the ROS teardown after the outputs were "
            f"written did not finish within {limit_s:g} s; the stacks follow; the process ended "
            f"with exit status {status} (the run's own)\n"
        )
        with bounded_teardown(limit_s, status, fh):
            yield
    log.unlink()


def stop_times(children: list[Child]) -> dict[str, float]:
    """Wall seconds from the launcher's SIGINT to each node's end (nodes it stopped), rounded to
    :data:`STOP_POLL_S`: how close a node came to its grace, a figure, not a verdict."""
    return {c.name: round(c.stop_s, 2) for c in children if c.stop_s is not None}


def write_processes(
    out: Path,
    domain_id: int,
    children: list[Child],
    *,
    final: bool = False,
    shm: ShmReport | None = None,
) -> None:
    """``processes.json``: the launch's domain, the launcher's pid and every node's pid; once
    every node has been stopped (``final``) also each node's exit status and ``shutdown``, the
    nodes whose end had to be forced (:func:`shutdown_report`), and ``shared_memory``: the Fast
    DDS files of dead processes removed then (:func:`circform.ros.shm.clean`)."""
    data: dict[str, Any] = {
        "domain_id": domain_id,
        "launcher": os.getpid(),
        "nodes": {c.name: c.proc.pid for c in children},
    }
    if final:
        data["exit_codes"] = {c.name: c.proc.returncode for c in children}
        data["stop_s"] = stop_times(children)
        data["shutdown"] = shutdown_report(children)
    if shm is not None:
        data["shared_memory"] = shm.as_dict()
    write_json(out / "processes.json", data)


def drain(
    executor: Any,
    record: Any,
    quiet_s: float = 0.3,
    limit_s: float = 10.0,
    waiting: Callable[[], bool] = lambda: False,
) -> None:
    """Spin the recorder until no message has come for ``quiet_s`` and nothing is ``waiting``
    for (at most ``limit_s``)."""
    deadline = time.monotonic() + limit_s
    last_count, last_change = -1, time.monotonic()

    def busy() -> bool:
        return time.monotonic() - last_change < quiet_s or waiting()

    while time.monotonic() < deadline and busy():
        executor.spin_once(timeout_sec=0.05)
        count = sum(record.counts.values())
        if count != last_count:
            last_count, last_change = count, time.monotonic()


def wait_for_publishers(executor, node, robots, children, opts, stop) -> None:
    """Spin until the recorder sees a publisher on every robot's command and tracker topic."""
    topics = [topic(r, "cmd_vel") for r in robots]
    if opts.tracker:
        camera = any(c.name == "circform_camera" for c in children)
        topics += [topic(r, "detections" if camera else "tracked") for r in robots]
        if camera:  # the camera's record of what each robot saw (the run's seen, mislabeled)
            topics.append(IDENTITIES_TOPIC)
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while time.monotonic() < deadline:
        if stop.requested or all(node.count_publishers(t) > 0 for t in topics):
            return
        for c in children:
            if c.proc.poll() is not None:
                raise StateError(f"at start-up: {c.failure()}; see {c.log}")
        executor.spin_once(timeout_sec=0.05)
    missing = [t for t in topics if node.count_publishers(t) == 0]
    raise StateError(f"no publisher on {', '.join(missing)} after {STARTUP_TIMEOUT_S} s")


def supervise(
    cfg, opts, executor, recorder, children, wall0, stop: _StopRequest
) -> tuple[str, float | None]:
    """Spin the recorder until a stop condition; return why the run stopped and, for a run that
    converged, the last sample time of the samples that showed it.

    The run goes on a little after the decision (the recorder lags the simulation; on a loaded
    machine by up to the fleet simulator's ``recorder_lag``); the summary is made of the samples
    the decision was made on (:func:`write_summary` ``t_end``), so that the convergence it
    reports is the one that stopped the run: with later samples, the last run of balanced
    samples may restart at a sample that strays out of the tolerances, and a run stopped as
    converged would report that it had not dwelt long enough.

    A required node that ends, or any node that refused its parameters (exit status 2), ends
    the run: the reason is :meth:`Child.failure`. A controller that dies otherwise does not:
    its robot stops (the simulator's ``cmd_timeout``) and the run goes on, degraded.
    """
    record = recorder.record
    sim, robots_cfg, omega0 = cfg.section("sim"), cfg.section("robots"), cfg.make_law().omega0
    criteria = cfg.criteria()
    control_dt = sim["control_dt"] or sim["dt"]
    next_check = next_snapshot = next_flush = time.monotonic()
    while True:
        executor.spin_once(timeout_sec=0.02)
        if stop.requested:
            return stop.reason, None
        now = time.monotonic()
        if opts.real and now >= next_snapshot:
            record.snapshot(int((now - wall0) * 1e9))
            next_snapshot += control_dt
        if now >= next_flush:
            recorder.flush()
            next_flush = now + FLUSH_EVERY_S
        if now < next_check:
            continue
        next_check = now + CHECK_EVERY_S
        for c in children:
            code = c.proc.poll()
            if code is not None and (c.required or code == 2):
                return c.failure(), None
        if now - wall0 > opts.wall_timeout:
            return f"wall timeout ({opts.wall_timeout} s)", None
        t, x, _, _ = record.samples()
        if len(t) == 0:
            continue
        if t[-1] - (t[0] if opts.real else 0.0) >= sim["t_final"] - 1e-9:
            return "t_final", None
        if opts.stop_on_convergence:
            conv = convergence(t, x[None], v=robots_cfg["v"], omega0=omega0, criteria=criteria)
            if conv["converged"][0]:
                return "converged", float(t[-1])


FINISHED = ("converged", "t_final")
"""Reasons to stop that end a complete run."""


def dead_nodes(children: list[Child]) -> dict[str, dict[str, Any]]:
    """Nodes that ended on their own (not stopped by the launcher): exit status and how."""
    return {
        c.name: {"exit_status": c.proc.returncode, "how": describe_exit(c.proc.returncode)}
        for c in children
        if c.died
    }


def standstill(t: np.ndarray, v: np.ndarray, v_nominal: float) -> dict[str, Any]:
    """How long each robot stood still: applied speed below :data:`STOPPED_FRACTION` of ``v``.

    ``t (T,)`` sample times, ``v (T, N)`` forward speed applied from each sample on, counted from
    each robot's first move. A robot commanded to drive stands still only when a safety rule
    stopped it (a controller's
    stale-measurement stop, the simulator's ``cmd_timeout``); any such time makes the run
    degraded.
    """
    if v_nominal <= 0 or len(t) < 2:
        per = [0.0] * v.shape[1]
    else:
        # counted from a robot's first move on (real robots wait for their first command)
        moving = v[:-1] >= STOPPED_FRACTION * v_nominal
        started = np.maximum.accumulate(moving, axis=0)
        still = started & ~moving & np.isfinite(v[:-1])
        per = [float(x) for x in np.diff(t) @ still]
    return {
        "degraded": any(s > 0 for s in per),
        "stopped_s": per,
        "max_stopped_s": max(per) if per else 0.0,
        "what": "simulated (or wall, --real) seconds each robot stood still, stopped by a "
        "safety timeout (stale measurements, cmd_vel timeout, dead controller)",
    }


def degraded_reason(ros: dict[str, Any]) -> str:
    """Why a complete run is degraded, for ``summary.json``'s ``status_reason``."""
    why = [f"{name} {node['how']}" for name, node in ros["dead_nodes"].items()]
    if ros["degraded"]:
        why.insert(0, f"robots stood still up to {ros['max_stopped_s']:.3g} s (safety timeout)")
    return "; ".join(why)


def verdict(ros: dict[str, Any]) -> str:
    """``ok`` (complete, nobody stopped, no node died), ``degraded`` or ``failed``."""
    if ros["stopped_because"] not in FINISHED:
        return "failed" if ros["dead_nodes"] else "incomplete"
    return "degraded" if ros["degraded"] or ros["dead_nodes"] else "ok"


def rates(record: Any, sim_s: float, wall_s: float) -> dict[str, Any]:
    """Messages per second of each topic kind, per robot for per-robot topics.

    ``sim_s`` and ``wall_s`` are the simulated and wall time from the first step to the last
    recorded (start-up excluded; the run may go on a little after the stop condition).
    """
    n = record.n
    out = {}
    for kind, count in sorted(record.counts.items()):
        per_robot = (
            "odom",
            "cmd_vel",
            "cmd_vel_stamped",
            "tracked",
            "detections",
            "controller_stats",
        )
        per = count / n if kind in per_robot else count
        out[kind] = {
            "messages": count,
            "per_robot_sim_hz": per / sim_s if sim_s > 0 else None,
            "per_robot_wall_hz": per / wall_s if wall_s > 0 else None,
        }
    return out


def write_summary(
    cfg, opts, record, out: Path, reason: str, wall_s: float, children, t_end: float | None = None
) -> dict:
    """Build the Trajectory of the run, then ``summary.json`` with the ``ros`` statistics.

    The samples after ``t_end`` (the stop decision's last sample; None: all) and after
    ``sim.t_final`` are left out (they stay in the recording)."""
    from circform.sim import make_problem
    from circform.trajectory import Trajectory

    t, x, omega, vis = record.samples()
    speed = record.speeds()
    seen, wrong = record.slot_records()  # a camera launch: what each robot saw, mislabelled
    last = cfg.section("sim")["t_final"] if t_end is None else t_end
    keep = t <= last + 1e-9 if not opts.real else slice(None)
    t, x, omega, vis, speed = t[keep], x[keep], omega[keep], vis[keep], speed[keep]
    seen = None if seen is None else seen[keep][None]
    wrong = None if wrong is None else wrong[keep][None]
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
    # bodies (the fleet simulator's MuJoCo engine): the contacts it reported, as `circform run`
    # records them; no contact model (None) for the kinematic unicycle or real robots
    bodies = cfg.section("plant")["kind"] != "kinematic" and not opts.real
    contacts = record.contacts(float(t[-1])) if bodies else None
    traj = Trajectory(
        t=t - t[0] if opts.real else t,
        x=x[None],
        omega=omega[None],
        n_visible=vis[None],
        coincident_events=np.zeros(1, dtype=np.int64),
        config=config,
        status="ok" if reason in FINISHED else reason,
        wall_time_s=wall_s,
        contacts=contacts,
        seen=seen,
        mislabeled=wrong,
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
        "measured_misses": int(record.fleet_stats[3]) if len(record.fleet_stats) > 3 else None,
        "camera_records_refused": record.refused,
        "exit_codes": {c.name: c.proc.returncode for c in children},
        "dead_nodes": dead_nodes(children),
        "shutdown": shutdown_report(children),
        "stop_s": stop_times(children),
        "domain_id": int(os.environ.get("ROS_DOMAIN_ID", "0")),
        **standstill(t, speed, float(cfg.section("robots")["v"])),
    }
    summary["ros"]["verdict"] = verdict(summary["ros"])
    if summary["ros"]["verdict"] == "degraded":  # summary.json's status (analysis.summary)
        mark_degraded(summary, degraded_reason(summary["ros"]))
    write_json(out / "summary.json", summary)
    return summary
