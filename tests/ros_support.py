"""Helpers of the ROS 2 tests: isolated environments, processes that are always ended, MCAP reads.

Every test claims a ROS domain of its own for its whole life (:func:`circform.ros.domain.
claim_domain`: the same lock files as ``circform ros launch``, so no launch, no other test and
no other worktree's test on this machine can take it meanwhile) with discovery limited to this
host; every process a test starts is killed, with its children, when the test ends. A
``circform ros launch`` started by a test picks its own free domain (``processes.json`` says
which); :class:`Observer` joins it to watch ``/clock`` and trigger faults on simulated time.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import psutil
import pytest

from circform.ros.domain import DomainClaim, claim_domain
from circform.ros.launch import ros_environment
from circform.ros.messages import stamp_seconds

ROOT = Path(__file__).resolve().parents[1]

HANG_S = 300.0
"""Wall seconds that only turn a hang into a failure (a process that never starts, a message
that never comes): generous, since a loaded machine (load 18 on 2 cores) is 10-20 times slower
than an idle one, and never what decides a verdict."""

WALL_S = 600.0
"""``--wall-timeout`` of a test's launch (the launcher's default): the launch gives up after that
many wall seconds, so it too only bounds a hang; wait for such a launch WALL_S + HANG_S."""


def isolated_env(log_dir: Path) -> tuple[dict[str, str], DomainClaim]:
    """A child environment in a freshly claimed domain, localhost discovery, its own log folder.

    Release the returned claim when done (it is also released when the process ends).
    """
    claim = claim_domain()
    atexit.register(claim.release)
    env = ros_environment(claim.domain_id, discovery="LOCALHOST", log_dir=log_dir)
    return {**os.environ, **env}, claim


@pytest.fixture
def ros_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[dict[str, str]]:
    """This test's ROS environment, also set in ``os.environ`` for in-process nodes."""
    env, claim = isolated_env(tmp_path / "roslog")
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION"):
        monkeypatch.setenv(key, env[key])
    monkeypatch.setenv("ROS_LOG_DIR", env["ROS_LOG_DIR"])
    try:
        yield env
    finally:
        claim.release()


def kill_tree(proc: subprocess.Popen) -> None:
    """Kill a process, its process group (a launch runs in its own) and every process it started.

    The nodes of a launch run in sessions of their own, found as the launcher's children.
    """
    try:
        parent = psutil.Process(proc.pid)
        family = parent.children(recursive=True) + [parent]
    except psutil.NoSuchProcess:
        family = []
    with contextlib.suppress(ProcessLookupError, PermissionError):
        if proc.poll() is None and os.getpgid(proc.pid) == proc.pid:
            os.killpg(proc.pid, signal.SIGKILL)
    for p in family:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass
    psutil.wait_procs(family, timeout=HANG_S)
    if proc.poll() is None:
        proc.wait(timeout=HANG_S)


@pytest.fixture
def processes() -> Iterator[list[subprocess.Popen]]:
    """A list the test appends every started process to; all are killed at the end."""
    started: list[subprocess.Popen] = []
    try:
        yield started
    finally:
        for proc in started:
            kill_tree(proc)


def circform_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "circform.cli.main", *args]


def run_circform(*args: str, timeout: float = HANG_S) -> subprocess.CompletedProcess:
    """``circform ARGS`` to completion, text output captured."""
    return subprocess.run(circform_cmd(*args), capture_output=True, text=True, timeout=timeout)


def start_launch(env: dict[str, str], *args: str) -> subprocess.Popen:
    """``circform ros launch ARGS`` as a process with piped text output, in its own process group.

    End it with :func:`kill_tree` (the :func:`processes` fixture does): the group, the launcher
    and its nodes. If the test runner itself is killed (no teardown runs), the launcher sees its
    parent gone and stops, and its nodes die with it (:mod:`circform.ros.lifeline`).
    """
    return subprocess.Popen(
        circform_cmd("ros", "launch", *args),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        process_group=0,
    )


def launch_and_run(
    out: Path,
    config: Path,
    *launch_args: str,
    timeout: float,
    run_timeout: float | None = None,
) -> str:
    """``circform ros launch CONFIG --out OUT/ros LAUNCH_ARGS`` to completion in a domain of its
    own (always ended, the claim released), then, with ``run_timeout``, ``circform run CONFIG
    --out OUT/run`` of the same config for comparison; both must succeed. The launch's stdout."""
    env, claim = isolated_env(out / "roslog")
    ros = start_launch(env, str(config), "--out", str(out / "ros"), *launch_args)
    try:
        stdout, stderr = ros.communicate(timeout=timeout)
    finally:
        kill_tree(ros)
        claim.release()
    assert ros.returncode == 0, launch_report(ros, stderr, out / "ros")
    if run_timeout is not None:
        sim = subprocess.run(
            circform_cmd("run", str(config), "--out", str(out / "run"), "--no-plots", "--quiet"),
            env=env,
            capture_output=True,
            text=True,
            timeout=run_timeout,
        )
        assert sim.returncode == 0, sim.stderr
    return stdout


def launch_report(proc: subprocess.Popen, stderr: str | None, out: Path, lines: int = 15) -> str:
    """What a failed launch left, for an assertion message: its exit status, its stderr, the
    verdict and ``ros`` section of ``summary.json`` and the last ``lines`` lines of each node's log
    in ``out/logs`` (stderr alone can be empty: a node's fault is in its log)."""
    parts = [f"launcher exit status {proc.returncode}", f"stderr: {stderr or '(empty)'}"]
    try:
        summary = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        parts.append(f"summary.json: {exc}")
    else:
        keep = {k: summary.get(k) for k in ("converged", "steps", "ros")}
        parts.append("summary.json: " + json.dumps(keep, default=str)[:4000])
    for log in sorted((out / "logs").glob("*.log")):
        tail = log.read_text(errors="replace").splitlines()[-lines:]
        parts.append(f"--- {log.name} (last {len(tail)} lines)\n" + "\n".join(tail))
    return "\n".join(parts)


def launch_processes(out: Path, timeout: float = HANG_S) -> dict:
    """``processes.json`` of a launch writing into ``out`` once it lists the fleet simulator."""

    def ready() -> bool:
        try:
            data = json.loads((out / "processes.json").read_text())
        except (OSError, ValueError):
            return False
        return "circform_fleet_sim" in data.get("nodes", {})

    assert wait_for(ready, timeout), f"no fleet simulator in {out / 'processes.json'}"
    return json.loads((out / "processes.json").read_text())


@dataclass
class ObservedLaunch:
    """What :func:`observed_launch` yields: the launch process, its ``processes.json``, an
    :class:`Observer` joined to its domain and the environment it runs in."""

    proc: subprocess.Popen
    processes: dict
    observer: Observer
    env: dict[str, str]


@contextlib.contextmanager
def observed_launch(tmp_path: Path, *args: str) -> Iterator[ObservedLaunch]:
    """``circform ros launch ARGS`` (``--out`` among them) in a freshly claimed domain, once its
    ``processes.json`` lists the fleet simulator, with an observer on its domain. At the end the
    launch is killed (:func:`kill_tree`), the observer closed and the domain released."""
    env, claim = isolated_env(tmp_path / "roslog")
    observer = proc = None
    try:
        proc = start_launch(env, *args)
        out = Path(args[list(args).index("--out") + 1])
        procs = launch_processes(out)
        observer = Observer(procs["domain_id"])
        yield ObservedLaunch(proc, procs, observer, env)
    finally:
        if proc is not None:
            kill_tree(proc)
        if observer is not None:
            observer.close()
        claim.release()


def assert_nodes_ended_cleanly(ros: dict, logs: Path, names=None) -> None:
    """Every node of a launch (``names``: all in ``ros["exit_codes"]``) exited by itself on the
    launcher's stop: none was killed. A node whose ROS teardown hung in Fast DDS after its work
    was done ends itself with ``TEARDOWN_HUNG_STATUS``, its stacks in its log, and is named
    under ``ros["shutdown"]`` (docs/ROS.md, Shutdown): that is a clean end too."""
    from circform.ros.params import TEARDOWN_HUNG_STATUS

    codes = ros["exit_codes"]
    if names is not None:
        assert set(codes) == set(names), codes
    hung = {name for name, node in ros["shutdown"].items() if node["forced"] == "teardown"}
    assert set(ros["shutdown"]) == hung, ros["shutdown"]
    for name, code in codes.items():
        assert code == (TEARDOWN_HUNG_STATUS if name in hung else 0), codes
    for name in hung:
        assert "most recent call first" in (logs / f"{name}.log").read_text()


def is_gone(pid: int) -> bool:
    """Whether ``pid`` has ended (a zombie nobody has reaped yet counts as ended), from /proc."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return True
    return stat[stat.rindex(")") + 2] in "ZX"  # the state field follows "(comm) "


class Observer:
    """An in-process node on simulated time in domain ``domain_id``: ``/clock`` and topics.

    ``subscribe(topic, type)`` keeps ``(sim time received, message)`` of a topic.

    Close it as soon as the test is done with it, before the launch it watches ends: a
    participant that is alive while a launch's nodes go away can deadlock inside Fast DDS 3.2
    (its receive thread removes a vanished remote writer holding the discovery mutex and waits
    for the event thread, which waits for that mutex in a remote participant's liveliness check;
    Fast-DDS issue 6502). Seen once in 6 runs of the resumed-tracker test: the test process hung
    in the observer's teardown after the launch had ended. :meth:`close` may be called again.
    """

    def __init__(self, domain_id: int | None = None) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from rosgraph_msgs.msg import Clock

        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id)
        self.node = Node(
            "test_observer",
            context=self.context,
            parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, True)],
        )
        self.clock_s = -1.0
        self.node.create_subscription(Clock, "/clock", self._on_clock, 100)
        self.messages: dict[str, list] = {}
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _on_clock(self, msg) -> None:
        self.clock_s = max(self.clock_s, stamp_seconds(msg.clock))

    def subscribe(self, topic: str, msg_type, keep=None) -> list:
        """Keep ``keep(msg)`` (default the message) with the sim time of arrival."""
        got = self.messages.setdefault(topic, [])
        self.node.create_subscription(
            msg_type, topic, lambda m: got.append((self.now(), keep(m) if keep else m)), 100
        )
        return got

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def spin_until(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
            if predicate():
                return True
        return False

    def wait_clock(self, t_s: float, timeout: float = HANG_S) -> float:
        """Spin until ``/clock`` has passed ``t_s`` seconds; return the clock seen."""
        assert self.spin_until(lambda: self.clock_s >= t_s, timeout), (
            f"/clock did not reach {t_s} s (last {self.clock_s} s) within {timeout} wall s"
        )
        return self.clock_s

    def close(self) -> None:
        import rclpy

        if self.node is None:
            return
        self.node.destroy_node()
        self.node = None
        rclpy.try_shutdown(context=self.context)


def wait_for(predicate, timeout: float, step: float = 0.05) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` wall seconds have passed.

    Only for what has no event to wait on: a file's content (a recording growing on disk,
    ``processes.json``, a log line, a lock file, ``/proc``). A process's end is awaited on the
    event itself (:func:`wait_gone`, ``Popen.wait``), a topic by spinning (:class:`Observer`).
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)  # polling a file's content: nothing to wake us up when it changes
    return bool(predicate())


def wait_gone(pids, timeout: float) -> list[int]:
    """Wait until every process of ``pids`` has ended (or ``timeout`` wall seconds have passed);
    return those still running. Not only children: each end is awaited on a pidfd (readable
    once the process has exited, zombie or reaped), not polled."""
    import select

    fds: dict[int, int] = {}
    for pid in pids:
        try:
            fds[os.pidfd_open(pid)] = pid
        except ProcessLookupError:
            pass  # already reaped
    try:
        poller = select.poll()
        for fd in fds:
            poller.register(fd, select.POLLIN)
        left = dict(fds)
        deadline = time.monotonic() + timeout
        while left:
            wait_ms = max(0, int(1000 * (deadline - time.monotonic())))
            ready = poller.poll(wait_ms)
            if not ready:
                break
            for fd, _ in ready:
                poller.unregister(fd)
                left.pop(fd, None)
        return sorted(left.values())
    finally:
        for fd in fds:
            os.close(fd)


def read_unfinished(path: Path) -> dict[str, list[tuple[int, object]]]:
    """:func:`read_mcap` of a file that may be unfinished (:mod:`circform.ros.recording`)."""
    from circform.ros.recording import read_messages

    out: dict[str, list[tuple[int, object]]] = {}
    for topic_name, log_time, message in read_messages(path):
        out.setdefault(topic_name, []).append((log_time, message))
    return out


def topic_reached(path: Path, name: str) -> float:
    """Log time (s, simulated) of the newest ``name`` message in the readable part of the
    recording ``path`` so far (-1 before there is one)."""
    from circform.ros.recording import read_messages

    try:
        times = [t for topic_, t, _ in read_messages(path, decode=False) if topic_ == name]
    except (OSError, ValueError):
        return -1.0
    return 1e-9 * max(times, default=-1_000_000_000)


def launch_killed_once_recorded(
    processes: list, out: Path, reached, t_s: float, *launch_args: str
) -> Path:
    """``circform ros launch LAUNCH_ARGS --out OUT``, killed (SIGKILL to the launcher) once
    ``reached(recording)`` (simulated seconds the recording on disk holds, e.g.
    :func:`topic_reached`) is past ``t_s`` (the event; its nodes then die with it); returns the
    recording's path."""
    proc = start_launch(dict(os.environ), *launch_args, "--out", str(out))
    processes.append(proc)
    launch_processes(out)
    recording = out / "recording.mcap"
    assert wait_for(lambda: reached(recording) >= t_s, HANG_S, step=0.5), (
        f"the recording never reached {t_s} s"
    )
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=HANG_S)
    return recording


def recorded_clock(path) -> float:
    """The latest ``/clock`` in the recording on disk so far (-1 before there is one)."""
    try:
        clocks = [stamp_seconds(m.clock) for t, m in read_unfinished(path).get("/clock", [])]
    except (OSError, ValueError):
        return -1.0
    return max(clocks, default=-1.0)


def read_mcap(path: Path) -> dict[str, list[tuple[int, object]]]:
    """Every message of a finished MCAP file decoded: ``topic -> [(log_time_ns, message), ...]``.

    Uses the ``mcap`` package's seeking reader, which needs the file's footer.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[tuple[int, object]]] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def fast_dds_segments(pid: int) -> set[Path]:
    """The Fast DDS shared-memory segments (``/dev/shm/fastdds_<16 hex>`` and their ``_el``
    lock files) that process ``pid`` has open; empty where it has none (or no ``/proc``)."""
    from circform.ros.shm import SHM_DIR

    found: set[Path] = set()
    with contextlib.suppress(OSError):
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            with contextlib.suppress(OSError):
                target = Path(os.readlink(fd))
                if target.parent == SHM_DIR and target.name.endswith("_el"):
                    if "_port" not in target.name and target.name.startswith("fastdds_"):
                        found |= {target, target.with_name(target.name[:-3])}
    return found
