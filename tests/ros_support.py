"""Helpers of the ROS 2 tests: isolated environments, processes that are always ended, MCAP reads.

Every test gets its own ``ROS_DOMAIN_ID`` (from the worker's pid and a counter, in 1..101) and
discovery limited to this host; every process a test starts is killed, with its children, when
the test ends.
"""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest

from circform.ros.launch import ros_environment

ROOT = Path(__file__).resolve().parents[1]
_counter = itertools.count()


def next_domain_id() -> int:
    """A domain id in 1..101 that differs between tests of this worker and, likely, workers."""
    return 1 + (os.getpid() * 13 + next(_counter)) % 101


def isolated_env(log_dir: Path) -> dict[str, str]:
    """A child environment with a fresh domain id, localhost discovery and its own log folder."""
    env = ros_environment(next_domain_id(), discovery="LOCALHOST", log_dir=log_dir)
    return {**os.environ, **env}


@pytest.fixture
def ros_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, str]:
    """This test's ROS environment, also set in ``os.environ`` for in-process nodes."""
    env = isolated_env(tmp_path / "roslog")
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION"):
        monkeypatch.setenv(key, env[key])
    monkeypatch.setenv("ROS_LOG_DIR", env["ROS_LOG_DIR"])
    return env


def kill_tree(proc: subprocess.Popen) -> None:
    """Kill a process and every process it started."""
    try:
        parent = psutil.Process(proc.pid)
        family = parent.children(recursive=True) + [parent]
    except psutil.NoSuchProcess:
        family = []
    for p in family:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass
    psutil.wait_procs(family, timeout=10)
    if proc.poll() is None:
        proc.wait(timeout=10)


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


def start_launch(env: dict[str, str], *args: str) -> subprocess.Popen:
    """``circform ros launch ARGS`` as a process with piped text output."""
    return subprocess.Popen(
        circform_cmd("ros", "launch", *args),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_for(predicate, timeout: float, step: float = 0.05) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` wall seconds have passed."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return bool(predicate())


def read_mcap(path: Path) -> dict[str, list[tuple[int, object]]]:
    """Every message of an MCAP file decoded: ``topic -> [(log_time_ns, message), ...]``."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[tuple[int, object]]] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out
