"""Bounded shutdown: no node and no launcher hangs or is killed silently at the end of a run.

A teardown is made to hang by the test hook ``CIRCFORM_TEST_HANG_TEARDOWN`` (a futex wait that
holds the GIL, as the Fast DDS 3.2 deadlock does; :func:`circform.ros.teardown.hang_if_asked`):
the hang is an event, never a sleep, and it lasts for ever, so every bound here is reached
whatever the machine's speed. No assertion is on wall time; every wait is bounded.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from circform.ros import launch as launch_mod
from circform.ros.launch import Child, shutdown_report, stop_children
from circform.ros.params import NODE_TEARDOWN_S, TEARDOWN_HUNG_STATUS
from circform.ros.teardown import HANG_ENV, ExitTimer
from tests.ros_support import (
    ROOT,
    isolated_env,
    kill_tree,
    launch_report,
    start_launch,
    wait_for,
)

FIG8 = ROOT / "examples" / "paper" / "fig8.toml"

BOUNDED = """
import sys, threading
from circform.ros.teardown import bounded_teardown, hang_if_asked
with bounded_teardown(0.5, {status}, sys.stderr):
    {body}
print("finished", flush=True)
"""


def run_python(code: str, env: dict | None = None, timeout: float = 60) -> subprocess.Popen:
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=timeout
    )
    return proc


@pytest.mark.parametrize(
    "body",
    [
        "hang_if_asked('me')",  # a futex wait holding the GIL (the Fast DDS deadlock)
        "threading.Event().wait()",  # a wait that releases the GIL
    ],
)
def test_hung_teardown_writes_its_stacks_and_ends_with_the_status(body, monkeypatch):
    monkeypatch.setenv(HANG_ENV, "someone,me")
    proc = run_python(BOUNDED.format(status=7, body=body))
    assert proc.returncode == 7, proc.stderr
    assert "finished" not in proc.stdout
    assert "Timeout (0:00:00.500000)!" in proc.stderr
    stack = proc.stderr[proc.stderr.index("Timeout") :]
    assert "most recent call first" in stack and 'File "<string>", line 5' in stack
    if "hang_if_asked" in body:
        assert "in hang_if_asked" in stack


def test_teardown_that_finishes_leaves_no_stacks_and_the_process_goes_on(monkeypatch):
    monkeypatch.setenv(HANG_ENV, "someone else")  # not this one: hang_if_asked returns
    proc = run_python(BOUNDED.format(status=7, body="hang_if_asked('me')"))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "finished\n" and "Timeout" not in proc.stderr


def test_exit_timer_refuses_a_status_outside_0_255():
    with pytest.raises(ValueError, match="300"):
        ExitTimer(1.0, 300)


NODE = """
import rclpy
from rclpy.node import Node
from circform.ros.params import run_node

def make_node():
    node = Node("teardown_probe")
    print("ready", flush=True)
    return node

raise SystemExit(run_node("teardown-probe", make_node, ["teardown-probe"]))
"""


def start_node(tmp_path: Path, env: dict) -> tuple[subprocess.Popen, Path]:
    log = tmp_path / "node.log"
    with open(log, "wb") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-c", NODE], stdout=fh, stderr=subprocess.STDOUT, env=env
        )
    return proc, log


@pytest.mark.parametrize("hang", [True, False])
def test_run_node_teardown_is_bounded(tmp_path, hang):
    """A node whose teardown hangs (hook) writes its stacks and ends with TEARDOWN_HUNG_STATUS
    after SIGINT; without the hook it ends with 0 and no stacks."""
    env, claim = isolated_env(tmp_path / "roslog")
    if hang:
        env[HANG_ENV] = "teardown_probe"
    proc, log = start_node(tmp_path, env)
    try:
        assert wait_for(lambda: "ready" in log.read_text(), 60), log.read_text()
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=60)
    finally:
        kill_tree(proc)
        claim.release()
    text = log.read_text()
    if hang:
        assert code == TEARDOWN_HUNG_STATUS, text
        assert f"Timeout (0:00:0{NODE_TEARDOWN_S:g})!" in text
        stack = text[text.index("Timeout") :]
        assert "in hang_if_asked" in stack and "in run_node" in stack
    else:
        assert code == 0, text
        assert "Timeout" not in text


HUNG_BEFORE_TEARDOWN = textwrap.dedent(
    """
    import faulthandler, signal, sys
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    faulthandler.register(signal.SIGUSR1, file=sys.stderr, all_threads=True, chain=False)

    def hung_before_teardown():
        print("ready", flush=True)
        sys.stdin.read()  # never gets an end of file

    hung_before_teardown()
    """
)


def stop_stuck_child(tmp_path: Path, grace_s: float) -> Child:
    """Start a process that ignores SIGINT and hangs (as a node hung before its teardown), wait
    until it is up, then stop it as the launcher does with ``grace_s``."""
    log = tmp_path / "stuck.log"
    with open(log, "wb") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-c", HUNG_BEFORE_TEARDOWN],
            stdin=subprocess.PIPE,
            stdout=fh,
            stderr=subprocess.STDOUT,
        )
    child = Child("stuck_node", "-", proc, log, required=False)
    try:
        assert wait_for(lambda: "ready" in log.read_text(), 60)
        stop_children([child], grace_s=grace_s)
    finally:
        kill_tree(proc)
    return child


def test_child_that_outlives_its_grace_leaves_its_stacks_then_is_killed(tmp_path, monkeypatch):
    monkeypatch.setattr(launch_mod, "STACKS_WAIT_S", 5.0)  # the stacks are in within it
    child = stop_stuck_child(tmp_path, 0.2)
    assert child.proc.returncode == -signal.SIGKILL
    assert child.forced == "killed" and child.stopped_by_launcher and not child.died
    assert child.stop_s >= 0.2  # killed after its grace and the stack request, never before
    assert "in hung_before_teardown" in child.log.read_text()
    report = shutdown_report([child], grace_s=0.2)
    assert report == {
        "stuck_node": {
            "exit_status": -9,
            "forced": "killed",
            "how": "still running 0.2 s after SIGINT: its stacks were requested (SIGUSR1), "
            "then it was killed",
            "stacks": str(child.log),
        }
    }


def test_no_grace_kills_at_once_and_is_no_forced_end(tmp_path):
    """The launcher's parent has ended: every node is killed at once, by plan (not reported as
    a forced end), without a stack request."""
    child = stop_stuck_child(tmp_path, 0.0)
    assert child.proc.returncode == -signal.SIGKILL and child.forced is None
    assert shutdown_report([child]) == {}
    assert "hung_before_teardown" not in child.log.read_text()  # no stacks were asked for


def test_launch_reports_a_hung_node_teardown_and_its_own_hung_teardown_keeps_status_0(tmp_path):
    """One controller's teardown and the launcher's own hang for ever (hook): the run is still
    a good run (exit 0, verdict ok), the controller ended itself with TEARDOWN_HUNG_STATUS and
    is named in summary.json and processes.json with its stacks; the launcher's stacks are in
    logs/teardown.log."""
    env, claim = isolated_env(tmp_path / "roslog")
    env[HANG_ENV] = "robot1_controller,launcher"
    out = tmp_path / "ros"
    args = ["--out", str(out), "--set", "sim.t_final=3", "--no-stop-on-convergence"]
    proc = start_launch(env, str(FIG8), *args, "--lockstep-timeout", "5")
    try:
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        kill_tree(proc)
        claim.release()
    assert proc.returncode == 0, launch_report(proc, stderr, out)
    assert "stopped=t_final" in stdout and "verdict=ok" in stdout
    summary = json.loads((out / "summary.json").read_text())["ros"]
    processes = json.loads((out / "processes.json").read_text())
    assert summary["verdict"] == "ok" and summary["dead_nodes"] == {}
    node_log = out / "logs" / "robot1_controller.log"
    expected = {
        "exit_status": TEARDOWN_HUNG_STATUS,
        "forced": "teardown",
        "how": f"its ROS teardown did not finish within {NODE_TEARDOWN_S:g} s after its work "
        f"was done (middleware hang): it wrote its stacks and ended with status "
        f"{TEARDOWN_HUNG_STATUS}",
        "stacks": str(node_log),
    }
    for report in (summary["shutdown"], processes["shutdown"]):
        assert report["robot1_controller"] == expected
        # any other entry can only be the real Fast DDS deadlock, ended the same way
        assert all(r["forced"] == "teardown" for r in report.values()), report
    assert processes["exit_codes"] == summary["exit_codes"]
    assert processes["stop_s"] == summary["stop_s"]
    assert set(processes["stop_s"]) == set(processes["nodes"])
    # it ended itself after its teardown bound, which starts after the launcher's SIGINT
    assert processes["stop_s"]["robot1_controller"] >= NODE_TEARDOWN_S
    assert summary["exit_codes"]["robot1_controller"] == TEARDOWN_HUNG_STATUS
    assert all(code in (0, TEARDOWN_HUNG_STATUS) for code in summary["exit_codes"].values()), (
        summary["exit_codes"]
    )
    text = node_log.read_text()
    assert "in hang_if_asked" in text[text.index("Timeout") :]
    assert "note: node robot1_controller needed a forced end after the run" in stderr
    teardown = (out / "logs" / "teardown.log").read_text()
    assert teardown.startswith("circform ros launch (pid ")
    assert "exit status 0 (the run's own)" in teardown.splitlines()[0]
    assert "in hang_if_asked" in teardown and "in _launch" in teardown
