"""Fast DDS shared-memory files left behind by processes that died: find them and remove them.

Fast DDS (the launch's middleware, :data:`circform.ros.launch.RMW`) gives every participant
shared-memory *segments* in ``/dev/shm`` (``fastdds_<16 hex>``) and every locator a *port*
(``fastdds_port<n>``, with a ``sem.fastdds_port<n>_mutex`` semaphore). Each has a lock file (the
name plus ``_el``, or ``_sl`` for a port opened shared) that its owners hold with ``flock`` for
as long as they have it open. A process that ends normally removes its files; one that is
killed (SIGKILL, a crash, the bounded teardown's ``_exit``) cannot, and its files stay in
``/dev/shm``, which is memory: about 0.25 MB a node, 15 MB a round of the ROS tests.

A file is a *zombie* when nobody holds its lock: the test Fast DDS's own ``fastdds shm clean``
makes, taking the lock without blocking. A lock that a live process holds is never taken. One
race is left, and guarded: a participant that is starting creates its lock file and only then
locks it, so a lock file that was created a moment ago may be free and still wanted. Only files
at least :data:`MIN_AGE_S` old (by the lock file's modification time) are judged, so that other
launches starting on the machine meanwhile are never touched. :func:`clean` removes the zombies;
``circform ros launch`` calls it once its nodes have ended.
"""

from __future__ import annotations

import fcntl
import os
import re
import time
from dataclasses import asdict, dataclass
from pathlib import Path

SHM_DIR = Path("/dev/shm")
"""Where Fast DDS keeps its shared memory on Linux."""

MIN_AGE_S = 30.0
"""Wall seconds a free lock file must have existed before its segment or port counts as a
zombie: far beyond the microseconds between a starting participant's creating and locking it."""

_SEGMENT_LOCK = re.compile(r"^(fastdds|fastrtps)_[0-9a-z]{16}_(el|sl)$")
_PORT_LOCK = re.compile(r"^(fastdds|fastrtps)_port\d{1,5}_(el|sl)$")


@dataclass(frozen=True)
class ShmReport:
    """What :func:`clean` found: zombies removed, and files still held by a live process."""

    segments_removed: int
    ports_removed: int
    segments_in_use: int
    ports_in_use: int
    bytes_freed: int

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


def held(lock: Path) -> bool:
    """Whether a live process holds ``lock`` (a Fast DDS ``_el``/``_sl`` file) with ``flock``.

    Takes the exclusive lock without blocking and gives it back at once; a file that is gone
    (removed meanwhile by its owner or another cleaner) counts as held: leave it alone.
    """
    try:
        fd = os.open(lock, os.O_RDWR | os.O_APPEND | os.O_NOFOLLOW)
    except OSError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)  # closing gives the lock back
    return False


def _remove(paths: list[Path]) -> int:
    """Unlink ``paths`` (skipping any that are gone or not ours); the bytes they held."""
    freed = 0
    for path in paths:
        try:
            size = path.lstat().st_size
            path.unlink()
        except OSError:
            continue
        freed += size
    return freed


def _old(lock: Path, before: float) -> bool:
    try:
        return lock.lstat().st_mtime <= before
    except OSError:
        return False  # gone meanwhile: leave it alone


def clean(shm_dir: Path = SHM_DIR, min_age_s: float = MIN_AGE_S) -> ShmReport:
    """Remove the Fast DDS segments and ports in ``shm_dir`` that no live process holds.

    A segment or port goes only when none of its lock files (``_el``, ``_sl``) is held and all
    are at least ``min_age_s`` wall seconds old (a younger one is skipped, counted nowhere). Never
    raises for a file it cannot read or remove (another user's, or one removed meanwhile): such
    a file is skipped. A missing ``shm_dir`` gives an empty report.
    """
    try:
        names = sorted(os.listdir(shm_dir))
    except OSError:
        return ShmReport(0, 0, 0, 0, 0)
    locks: dict[tuple[str, bool], list[Path]] = {}  # (segment or port name, is a port) -> locks
    for name in names:
        port = _PORT_LOCK.match(name) is not None
        if port or _SEGMENT_LOCK.match(name):
            locks.setdefault((name[:-3], port), []).append(shm_dir / name)
    counts = {"seg_removed": 0, "port_removed": 0, "seg_used": 0, "port_used": 0}
    freed = 0
    before = time.time() - min_age_s
    for (base, port), files in locks.items():
        kind = "port" if port else "seg"
        if not all(_old(lock, before) for lock in files):
            continue
        if any(held(lock) for lock in files):
            counts[f"{kind}_used"] += 1
            continue
        extra = [shm_dir / f"sem.{base}_mutex"] if port else []
        freed += _remove([shm_dir / base, *files, *extra])
        counts[f"{kind}_removed"] += 1
    return ShmReport(
        counts["seg_removed"],
        counts["port_removed"],
        counts["seg_used"],
        counts["port_used"],
        freed,
    )
