# ruff: noqa: F811  (pytest fixtures imported from tests.ros_support)
"""Fast DDS shared memory of dead processes is removed, that of live ones never
(:mod:`circform.ros.shm`): on made-up files with held and free locks, and on a real participant
killed with SIGKILL next to one that stays alive."""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from circform.ros.shm import SHM_DIR, clean, held
from tests.ros_support import HANG_S, fast_dds_segments, processes, ros_env  # noqa: F401

SEGMENT = "fastdds_0123456789abcdef"
PORT = "fastdds_port7411"


def _touch(path: Path, size: int = 0) -> Path:
    path.write_bytes(b"x" * size)
    return path


def _hold(path: Path) -> int:
    """Hold ``path``'s lock as a live owner does (a separate open file description)."""
    fd = os.open(path, os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    return fd


def test_free_segments_and_ports_go_and_held_ones_stay(tmp_path: Path) -> None:
    _touch(tmp_path / SEGMENT, 4096)
    _touch(tmp_path / f"{SEGMENT}_el")
    kept = "fastdds_fedcba9876543210"
    _touch(tmp_path / kept, 100)
    fd = _hold(_touch(tmp_path / f"{kept}_el"))
    _touch(tmp_path / PORT, 300)
    _touch(tmp_path / f"{PORT}_el")
    _touch(tmp_path / f"sem.{PORT}_mutex", 32)
    # a port opened shared by a live owner (its _sl held) stays, though its _el is free
    shared = "fastdds_port7412"
    _touch(tmp_path / shared)
    _touch(tmp_path / f"{shared}_el")
    fd2 = os.open(_touch(tmp_path / f"{shared}_sl"), os.O_RDWR)
    fcntl.flock(fd2, fcntl.LOCK_SH | fcntl.LOCK_NB)
    others = ["fastdds_short_el", "other_el", "sem.y5pgwh", "fastdds_0123456789abcdef0_el"]
    for name in others:
        _touch(tmp_path / name)
    try:
        assert held(tmp_path / f"{kept}_el")
        assert not held(tmp_path / f"{SEGMENT}_el")
        assert held(tmp_path / "no_such_el")  # gone: leave alone
        report = clean(tmp_path)
    finally:
        os.close(fd)
        os.close(fd2)
    assert report.as_dict() == {
        "segments_removed": 1,
        "ports_removed": 1,
        "segments_in_use": 1,
        "ports_in_use": 1,
        "bytes_freed": 4096 + 300 + 32,
    }
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted([kept, f"{kept}_el", shared, f"{shared}_el", f"{shared}_sl", *others])
    # the lock given back, the kept segment is a zombie now, and goes
    again = clean(tmp_path)
    assert (again.segments_removed, again.ports_removed) == (1, 1)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(others)


def test_a_missing_directory_gives_an_empty_report(tmp_path: Path) -> None:
    assert clean(tmp_path / "absent").as_dict() == dict.fromkeys(
        ("segments_removed", "ports_removed", "segments_in_use", "ports_in_use", "bytes_freed"), 0
    )


NODE = """
import sys
import rclpy
rclpy.init()
node = rclpy.create_node(sys.argv[1])
pub = node.create_publisher(__import__("std_msgs.msg", fromlist=["String"]).String, "shm_t", 10)
print("up", flush=True)
sys.stdin.readline()  # until the test closes it (or kills us)
"""


def _start_node(name: str, env: dict[str, str]) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-c", NODE, name],
        env=env,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == "up"  # an event, not a sleep
    return proc


@pytest.mark.skipif(not SHM_DIR.is_dir(), reason="no /dev/shm")
def test_a_killed_participant_leaves_files_that_clean_removes(ros_env, processes) -> None:
    pytest.importorskip("rclpy")
    dead = _start_node("shm_dead", ros_env)
    processes.append(dead)
    alive = _start_node("shm_alive", ros_env)
    processes.append(alive)
    alive_files = fast_dds_segments(alive.pid)
    own = fast_dds_segments(dead.pid) - alive_files
    if not own:
        pytest.skip("Fast DDS opened no shared-memory segment here (shared memory transport off)")
    dead.send_signal(signal.SIGKILL)
    dead.wait(timeout=HANG_S)
    # SIGKILL left them; clean() removes them (or another launch's clean did, meanwhile: the
    # counts are not asserted, since test runs of other worktrees may share this /dev/shm)
    report = clean()
    assert not any(p.exists() for p in own), own
    assert all(p.exists() for p in alive_files)  # a live participant's files stay
    assert report.segments_in_use >= 1
    alive.stdin.close()
    assert alive.wait(timeout=HANG_S) == 0
