"""Nodes die with the process that started them, whatever ends it (SIGKILL included); the
launcher stops (cleanly, writing its outputs) when the process that started it ends.

The launcher (or a test) starts each node with :data:`PARENT_PID_ENV` set to its own pid
(:func:`child_environment`). The node calls :func:`die_with_parent` first thing: on Linux it asks
the kernel for SIGKILL when its parent ends (``prctl(PR_SET_PDEATHSIG)``), elsewhere a daemon
thread watches the parent pid; and if the parent is already gone (it died while the node was
starting) the node exits at once. A SIGKILL needs no cooperation from the node, so a hung or
stopped node dies too.

The launcher itself has outputs to write, so it is not killed: :func:`watch_parent` polls its
parent pid (every :data:`PARENT_POLL_S`) and calls back when the parent has gone (the process is
re-parented: a test runner or script that was killed, a terminal that closed), and the launcher
stops as on SIGTERM, quickly. The process-level parent is watched, not the thread that forked it
(what ``PR_SET_PDEATHSIG`` follows). A launch typed at an interactive shell is not watched
(:func:`parent_is_interactive_shell`: ``nohup circform ros launch ... &`` then ``exit`` asks it
to outlive the shell; the terminal's hangup still stops it, unless ``nohup`` ignores SIGHUP).
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
from collections.abc import Callable

PARENT_PID_ENV = "CIRCFORM_PARENT_PID"
"""Environment variable with the pid of the process a node must not outlive."""

PR_SET_PDEATHSIG = 1
WATCH_EVERY_S = 0.2
"""Period of the parent watchdog where ``prctl`` is not available (seconds)."""

PARENT_POLL_S = 0.1
"""Period of the launcher's parent watch (seconds)."""

ORPHAN_EXIT_STATUS = 3
"""Exit status of a node that found its parent gone at start."""


def child_environment(env: dict[str, str]) -> dict[str, str]:
    """``env`` plus this process's pid as the parent a child must not outlive."""
    return {**env, PARENT_PID_ENV: str(os.getpid())}


def _watch(parent: int) -> None:
    while True:
        threading.Event().wait(WATCH_EVERY_S)
        if os.getppid() != parent:
            os.kill(os.getpid(), signal.SIGKILL)


def die_with_parent() -> bool:
    """Arrange to be killed when the parent named by :data:`PARENT_PID_ENV` ends.

    Returns False when the variable is not set (a node started by hand: nothing to do).
    """
    text = os.environ.get(PARENT_PID_ENV, "")
    if not text.isdigit():
        return False
    parent = int(text)
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if not armed:
        threading.Thread(target=_watch, args=(parent,), daemon=True, name="parent-watch").start()
    if os.getppid() != parent:  # the parent ended before the death signal was armed
        os._exit(ORPHAN_EXIT_STATUS)
    return True


def detached() -> bool:
    """Whether this process was asked to outlive its terminal (``nohup``: SIGHUP ignored)."""
    return signal.getsignal(signal.SIGHUP) == signal.SIG_IGN


SHELLS = frozenset({"sh", "bash", "dash", "zsh", "ksh", "mksh", "fish", "tcsh", "csh", "ash"})
"""Names of the shells whose interactive instances :func:`parent_is_interactive_shell` knows."""


def parent_is_interactive_shell(pid: int | None = None) -> bool:
    """Whether process ``pid`` (default: the parent) is an interactive shell on a terminal.

    From ``/proc``: a shell by name, with a controlling terminal, running no script and no
    ``-c`` command (``bash ci.sh`` or ``sh -c "..."`` are not interactive). False where
    ``/proc`` cannot tell (then the parent is watched).
    """
    pid = os.getppid() if pid is None else pid
    try:
        argv = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")
        stat = open(f"/proc/{pid}/stat").read()
    except OSError:
        return False
    argv = [a.decode(errors="replace") for a in argv if a]
    if not argv or os.path.basename(argv[0]).lstrip("-") not in SHELLS:
        return False
    tty = int(stat[stat.rindex(")") + 2 :].split()[4])  # tty_nr: 0 without a terminal
    script = any(a == "-c" or not a.startswith("-") for a in argv[1:])
    return tty != 0 and not script


def watch_parent(on_gone: Callable[[], None], every_s: float = PARENT_POLL_S) -> bool:
    """Call ``on_gone()`` once, from a daemon thread, when this process's parent has ended.

    Returns False (nothing watched) when the parent is an interactive shell (the user may ask
    the launch to outlive it) or already gone (re-parented to init at start: nothing to follow).
    """
    parent = os.getppid()
    if parent <= 1 or parent_is_interactive_shell(parent):
        return False

    def watch() -> None:
        tick = threading.Event()
        while os.getppid() == parent:
            tick.wait(every_s)
        on_gone()

    threading.Thread(target=watch, daemon=True, name="launcher-parent-watch").start()
    return True
