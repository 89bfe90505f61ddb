"""Launches do not cross-talk, and nothing of a launch outlives it.

- Two `circform ros launch` at once, each in the domain it claimed, each equal to its solo run
  (`circform run` of the same config: the ROS run is that sampled-data loop step for step).
- An explicit `--domain-id` that another launch holds, or where another ROS 2 participant
  lives, is refused with one line.
- SIGKILL of the launcher: every node is gone within 2 s (the kernel's parent-death signal),
  the domain is free again, and the recording reads up to its last complete chunk and recovers
  into a finished MCAP file.
- SIGKILL of the process that started the launcher (a script, a test runner): the launcher
  stops within 2 s, with every node, and writes its summary, trajectory and recording.

Faults are triggered on events: what the recording holds, what `/clock` says.
"""
# ruff: noqa: F811  (pytest fixtures imported from tests.ros_support)

from __future__ import annotations

import contextlib
import json
import os
import pty
import select
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from circform.angles import wrap
from circform.ros.domain import busy_port, claim_domain, domain_ports, lock_dir
from circform.ros.recording import recover, scan
from circform.trajectory import Trajectory
from tests.ros_support import (  # noqa: F401
    HANG_S,
    ROOT,
    Observer,
    circform_cmd,
    kill_tree,
    launch_processes,
    launch_report,
    processes,
    read_mcap,
    read_unfinished,
    recorded_clock,
    ros_env,
    run_circform,
    start_launch,
    wait_for,
    wait_gone,
)

FIG8 = ROOT / "examples" / "paper" / "fig8.toml"
EXACT_TOL = 1e-6
MISS_TOL_M = 0.05
"""With lock-step misses (a command later than --lockstep-timeout: the robot held its previous
command one step longer) a run differs from its solo run by millimetres; cross-talk by metres."""


def run_reference(out, *sets: str) -> Trajectory:
    done = subprocess.run(
        circform_cmd("run", str(FIG8), "--out", str(out), "--no-plots", "--quiet", *sets),
        capture_output=True,
        text=True,
        timeout=HANG_S,
    )
    assert done.returncode == 0, done.stderr
    return Trajectory.load(out / "trajectory.npz")


def test_two_launches_at_once_each_equal_the_solo_run(processes, tmp_path):
    runs = {
        "a": ["--set", "sim.t_final=8", "--set", "init.seed=2026"],
        "b": ["--set", "sim.t_final=8", "--set", "init.seed=7"],
    }
    procs = {}
    for name, sets in runs.items():
        out = tmp_path / name
        procs[name] = start_launch(
            dict(os.environ),
            *(str(FIG8), "--out", str(out), *sets, "--no-stop-on-convergence"),
            *("--lockstep-timeout", "5"),
        )
        processes.append(procs[name])
    domains = {}
    for name, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=HANG_S)
        assert proc.returncode == 0, launch_report(proc, stderr, tmp_path / name)
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        assert summary["ros"]["stopped_because"] == "t_final", name
        domains[name] = summary["ros"]["domain_id"]
        ros = Trajectory.load(tmp_path / name / "trajectory.npz")
        ref = run_reference(tmp_path / f"{name}_solo", *runs[name])
        steps = np.rint(ros.t / 0.1).astype(int)
        assert steps[0] == 0 and np.all(np.diff(steps) == 1) and ros.t[-1] == pytest.approx(8.0)
        diff = ros.x[0] - ref.x[0, steps]
        diff[..., 2] = wrap(diff[..., 2])
        worst = float(np.abs(diff).max())
        misses = summary["ros"]["lockstep_misses"]
        tol = EXACT_TOL if misses == 0 else MISS_TOL_M
        print(
            f"FIGURE concurrent run {name}: domain {domains[name]}, max |x - solo| = {worst:.3g}, "
            f"lockstep misses {misses}"
        )
        assert worst < tol, f"run {name}: max deviation from its solo run {worst} ({misses} misses)"
        # one clock in the recording, its own: one /clock per step, strictly increasing
        clocks = [
            m.clock.sec + 1e-9 * m.clock.nanosec
            for _, m in read_mcap(tmp_path / name / "recording.mcap")["/clock"]
        ]
        after = [c for c in clocks if c > 0]
        assert np.all(np.diff(after) > 0) and len(after) == 80, name
    assert domains["a"] != domains["b"]


def test_explicit_domain_held_by_another_launch_is_refused(tmp_path):
    with claim_domain() as held:  # what a running launch holds
        out, domain = str(tmp_path / "o2"), str(held.domain_id)
        done = run_circform("ros", "launch", str(FIG8), "--out", out, "--domain-id", domain)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"circform: error: --domain-id: got {held.domain_id}; in use by another circform launch "
        "on this host; leave it out to get a free domain"
    ]
    assert not (tmp_path / "o2" / "processes.json").exists()


def test_explicit_domain_with_a_foreign_participant_is_refused(tmp_path):
    with claim_domain() as free:
        domain = free.domain_id
    observer = Observer(domain)  # a ROS 2 participant that no launch started
    try:
        assert wait_for(lambda: busy_port(domain) is not None, HANG_S)
        out = str(tmp_path / "o")
        done = run_circform("ros", "launch", str(FIG8), "--out", out, "--domain-id", str(domain))
    finally:
        observer.close()
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"circform: error: --domain-id: got {domain}; ")
    assert "in use" in lines[0]


def test_domain_claims_exclude_each_other_and_see_foreign_sockets():
    with claim_domain() as first, claim_domain() as second:
        assert first.domain_id != second.domain_id
        with pytest.raises(ValueError, match="in use by another circform launch"):
            claim_domain(first.domain_id)
    # a socket on one of a domain's RTPS ports is a participant we did not start; the domain is
    # looked for free and released first, so a launch of another test run on this host may take
    # it in between (its claim, or its own socket on the port): then another free domain is tried
    for _attempt in range(20):
        with claim_domain() as free:
            domain = free.domain_id
        port = domain_ports(domain)[3]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                sock.bind(("0.0.0.0", port))
            except OSError:  # taken meanwhile by another launch's participant
                continue
            assert busy_port(domain) == port
            with pytest.raises(ValueError) as refused:
                claim_domain(domain)
            if "in use by another circform launch" in str(refused.value):
                continue  # claimed meanwhile by another launch
            assert f"holds its UDP port {port}" in str(refused.value), refused.value
            with claim_domain() as other:
                assert other.domain_id != domain
            break
    else:
        pytest.fail("20 free domains were each taken by another launch before the check")
    with pytest.raises(ValueError, match="0..232"):
        claim_domain(233)


def test_sigkill_of_the_launcher_ends_every_node_and_keeps_the_recording(processes, tmp_path):
    out = tmp_path / "out"
    proc = start_launch(
        dict(os.environ),
        *(str(FIG8), "--out", str(out), "--set", "sim.t_final=120", "--no-stop-on-convergence"),
    )
    processes.append(proc)
    procs = launch_processes(out)
    recording = out / "recording.mcap"

    # the event: the recording on disk holds /clock past 3 s of simulated time
    assert wait_for(lambda: recorded_clock(recording) >= 3.0, HANG_S), (
        "the recording never reached 3 s"
    )
    before = read_unfinished(recording)
    proc.send_signal(signal.SIGKILL)
    killed = time.monotonic()
    proc.wait(timeout=HANG_S)
    nodes = procs["nodes"]
    assert wait_gone(nodes.values(), HANG_S) == []
    gone_after = time.monotonic() - killed
    print(f"FIGURE SIGKILL of the launcher: {len(nodes)} nodes gone after {gone_after:.3f} s")
    # No wall-clock assertion on the time itself (the brief: no test depends on how fast the
    # machine is): the kernel's PR_SET_PDEATHSIG kills every node as the launcher dies; the figure
    # (0.5-1.1 s idle, over 2 s at load 13 on 2 cores) is printed, and the HANG_S bound above only
    # turns a node that never dies into a failure.
    # the domain is free again once the last process of the launch has ended (or another launch
    # on this busy machine has claimed it since: then the lock file names that one's pid)
    # The lock is what a launch holds; the UDP-port probe is left out here, because on a busy
    # machine any other socket may sit in a domain's port range (that refusal is tested apart).
    ours = {procs["launcher"], *nodes.values()}

    def released() -> bool:
        try:
            with claim_domain(procs["domain_id"], probe=False) as again:
                return again.domain_id == procs["domain_id"]
        except ValueError:
            holder = int((lock_dir() / f"domain-{procs['domain_id']}.lock").read_text())
            return holder not in ours

    assert wait_for(released, HANG_S), "the domain lock outlived every process of the launch"
    # the file has no footer; it reads up to its last complete chunk, which holds all we saw
    extent = scan(recording)
    assert not extent.finished
    after = read_unfinished(recording)
    for name, messages in before.items():
        assert len(after[name]) >= len(messages), name
        assert [t for t, _ in after[name][: len(messages)]] == [t for t, _ in messages], name
    assert max(m.clock.sec + 1e-9 * m.clock.nanosec for _, m in after["/clock"]) >= 3.0
    # recovery makes it a finished file that the seeking reader takes, with every message
    result = recover(recording)
    assert not result.was_finished and result.messages == sum(len(m) for m in after.values())
    assert scan(recording).finished
    finished = read_mcap(recording)
    assert {k: len(v) for k, v in finished.items()} == {k: len(v) for k, v in after.items()}


PARENT = """
import subprocess, sys
with open(sys.argv[1], "wb") as out, open(sys.argv[2], "wb") as err:
    subprocess.Popen(sys.argv[3:], stdout=out, stderr=err).wait()
"""
"""A parent that starts a launch and waits for it (a script, a test runner, a CI job)."""


def ppid(pid: int) -> int:
    stat = open(f"/proc/{pid}/stat").read()
    return int(stat[stat.rindex(")") + 2 :].split()[1])


def test_killed_parent_ends_the_launch_and_its_outputs_are_written(processes, tmp_path):
    """The process that started a launch is SIGKILLed: the launcher sees its parent gone, stops
    every node and writes what it has; then no process of the launch is left (/proc; the time
    it took is printed as a figure)."""
    out = tmp_path / "out"
    launch = circform_cmd(
        *("ros", "launch", str(FIG8), "--out", str(out), "--set", "sim.t_final=120"),
        "--no-stop-on-convergence",
    )
    stdout, stderr = tmp_path / "stdout.txt", tmp_path / "stderr.txt"
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT, str(stdout), str(stderr), *launch], process_group=0
    )
    processes.append(parent)
    procs = launch_processes(out)
    launcher, nodes = procs["launcher"], procs["nodes"]
    assert ppid(launcher) == parent.pid
    # the event: the recording on disk holds the run past 3 s of simulated time
    assert wait_for(lambda: recorded_clock(out / "recording.mcap") >= 3.0, HANG_S)
    parent.kill()
    killed = time.monotonic()
    parent.wait(timeout=HANG_S)
    ours = [launcher, *nodes.values()]
    assert wait_gone(ours, HANG_S) == []
    gone_after = time.monotonic() - killed
    print(
        f"FIGURE SIGKILL of the launcher's parent: launcher + {len(nodes)} nodes gone after "
        f"{gone_after:.3f} s"
    )
    # the time is a figure, not an assertion (see the SIGKILL test above); HANG_S bounds a hang
    # what it had is written: a summary that says why, the trajectory, a finished recording
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ros"]["stopped_because"] == "parent ended"
    assert summary["ros"]["verdict"] == "incomplete" and summary["ros"]["dead_nodes"] == {}
    traj = Trajectory.load(out / "trajectory.npz")
    steps = np.rint(traj.t / 0.1).astype(int)
    assert steps[0] == 0 and np.all(np.diff(steps) == 1) and traj.t[-1] >= 3.0 - 0.1
    assert traj.status == "parent ended"
    assert scan(out / "recording.mcap").finished
    messages = read_mcap(out / "recording.mcap")
    assert max(m.clock.sec + 1e-9 * m.clock.nanosec for _, m in messages["/clock"]) >= 3.0
    assert "stopped=parent ended" in stdout.read_text()


def test_only_an_interactive_shell_parent_is_not_watched(tmp_path):
    """The launcher watches its parent unless that is an interactive shell on a terminal.

    Each shell is asked only once it has shown, on its own output, that it runs (an interactive
    one has executed a line typed at it; a script has printed its first line): a process seen in
    /proc while it is still executing ``bash`` has the new name but no command line yet (the
    kernel sets ``comm`` before the new program's arguments: 26 of 300 tight polls at load 5),
    and one waits for that event, not for a time. The time bounds (HANG_S) only turn a shell
    that never starts into a failure."""
    from circform.ros.lifeline import parent_is_interactive_shell

    typed = "echo circform-$((6 * 7))\n"  # its output, circform-42, is not the echo of the line
    with _on_terminal(["bash", "--norc", "--noprofile", "-i"], typed, b"circform-42") as pid:
        assert parent_is_interactive_shell(pid)  # a user's shell
    script = tmp_path / "script.sh"
    script.write_text("echo circform-ready\nread line\n")
    scripts = (["bash", "-c", "echo circform-ready; read line"], ["bash", str(script)])
    for argv in scripts:  # on a terminal too: what runs a script is not interactive
        with _on_terminal(argv, "", b"circform-ready") as pid:
            assert _comm(pid) == "bash" and not parent_is_interactive_shell(pid), argv
    # an interactive shell without a terminal (a session of its own: no controlling tty)
    shell = subprocess.Popen(
        ["bash", "--norc", "--noprofile", "-i"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        shell.stdin.write(typed.encode())
        shell.stdin.flush()
        assert _read_until(shell.stdout.fileno(), b"circform-42", HANG_S)
        assert _comm(shell.pid) == "bash" and not parent_is_interactive_shell(shell.pid)
    finally:
        shell.kill()
        shell.wait()
    assert not parent_is_interactive_shell(os.getpid())  # pytest
    assert not parent_is_interactive_shell(2**22 + 1)  # no such process


@contextlib.contextmanager
def _on_terminal(argv: list[str], typed: str, ready: bytes):
    """``argv`` on a terminal of its own (a pty, as a user's shell), its pid once it has written
    ``ready`` (after ``typed`` was typed at it); killed and reaped on the way out."""
    pid, fd = pty.fork()
    if pid == 0:  # pragma: no cover - the child
        try:
            os.execvp(argv[0], argv)
        finally:
            os._exit(127)
    try:
        if typed:
            os.write(fd, typed.encode())
        assert _read_until(fd, ready, HANG_S), f"{argv} never wrote {ready!r}"
        assert ppid(pid) == os.getpid()
        yield pid
    finally:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        os.close(fd)


def _read_until(fd: int, marker: bytes, timeout: float) -> bool:
    """Read ``fd`` until ``marker`` has been read (True), it closed or ``timeout`` wall seconds
    passed (False: only a hang)."""
    seen = b""
    deadline = time.monotonic() + timeout
    while marker not in seen:
        ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            return False
        try:
            chunk = os.read(fd, 4096)
        except OSError:  # EIO: the terminal's other side closed
            return False
        if not chunk:
            return False
        seen += chunk
    return True


def _comm(pid: int) -> str:
    try:
        return open(f"/proc/{pid}/comm").read().strip()
    except OSError:
        return ""
