"""Bounded ROS teardown: a process whose work is done ends within a stated time, with its stacks.

Fast DDS 3.2 can deadlock inside a participant while its peers go away (its receive thread
removes a vanished remote writer holding the discovery mutex and waits for the event thread,
which waits for that mutex in a remote participant's liveliness check; Fast-DDS issue 6502).
Any later call that needs the event thread then blocks for ever: destroying a publisher
(``destroy_node``), shutting down the context, even the destructors at interpreter exit. The
thread that hangs is in rclpy's C++ code *holding the GIL* (gdb stacks of such a hang:
``rcl_publisher_fini`` -> ``DataWriterImpl::~DataWriterImpl`` -> ``unregister_timer``), so no
Python thread, signal handler or ``atexit`` hook can end the process.

:func:`bounded_teardown` therefore arms two C-level timers that need no GIL:

1. at ``limit_s``, :func:`faulthandler.dump_traceback_later` writes every thread's Python stack
   to the given file (a node's log);
2. :data:`STACKS_MARGIN_S` later, a POSIX timer (``timer_create`` with ``SIGEV_THREAD``, whose
   notification function is libc's ``_exit``) ends the process with the status asked for.

Both are cancelled when the block finishes in time. Where the POSIX timer is not available
(not glibc), the stack dump itself ends the process, with faulthandler's status 1.

:func:`hang_if_asked` is the test hook that makes a teardown hang the way Fast DDS does (a
futex wait holding the GIL), for the process named in :data:`HANG_ENV`.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import faulthandler
import os
from collections.abc import Iterator
from typing import IO

STACKS_MARGIN_S = 0.5
"""Wall seconds between the stack dump and the end of the process (the dump takes milliseconds)."""

HANG_ENV = "CIRCFORM_TEST_HANG_TEARDOWN"
"""Test hook: a comma-separated list of process names (a node's name, ``launcher`` for the
launcher) whose ROS teardown hangs for ever, holding the GIL (:func:`hang_if_asked`)."""


class _SigevThread(ctypes.Structure):
    _fields_ = [("function", ctypes.c_void_p), ("attribute", ctypes.c_void_p)]


class _SigevUnion(ctypes.Union):
    _fields_ = [("pad", ctypes.c_int * 12), ("tid", ctypes.c_int), ("thread", _SigevThread)]


class _Sigevent(ctypes.Structure):
    # glibc's struct sigevent: sigval (8 bytes), signo, notify, then the 48-byte union
    _fields_ = [
        ("value", ctypes.c_void_p),
        ("signo", ctypes.c_int),
        ("notify", ctypes.c_int),
        ("un", _SigevUnion),
    ]


class _Timespec(ctypes.Structure):
    _fields_ = [("sec", ctypes.c_long), ("nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("interval", _Timespec), ("value", _Timespec)]


_SIGEV_THREAD = 2
_CLOCK_MONOTONIC = 1


def _libc_with_timers() -> ctypes.CDLL | None:
    """libc (glibc >= 2.34 holds the POSIX timers), else librt; None where neither has them."""
    for name in (None, ctypes.util.find_library("rt")):
        try:
            lib = ctypes.CDLL(name, use_errno=True)
            lib.timer_create.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
            settime_args = [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
            lib.timer_settime.argtypes = settime_args
            lib.timer_delete.argtypes = [ctypes.c_void_p]
        except (OSError, AttributeError, TypeError):
            continue
        return lib
    return None


class ExitTimer:
    """End this process with ``status`` after ``delay_s`` wall seconds, whatever holds the GIL.

    A POSIX timer whose expiry runs libc's ``_exit(status)`` in a thread of its own (no Python
    code runs, no buffer is flushed). :meth:`cancel` disarms it. ``armed`` is False where the
    platform has no such timer (then nothing happens).
    """

    def __init__(self, delay_s: float, status: int) -> None:
        if not 0 <= status <= 255:
            raise ValueError(f"exit status {status} not in 0..255")
        self.armed = False
        self._lib = _libc_with_timers()
        if self._lib is None:
            return
        exit_fn = ctypes.cast(ctypes.CDLL(None)._exit, ctypes.c_void_p).value
        event = _Sigevent()
        event.value = status  # sigval: _exit's int argument
        event.notify = _SIGEV_THREAD
        event.un.thread.function = exit_fn
        event.un.thread.attribute = None
        self._timer = ctypes.c_void_p()
        lib = self._lib
        if lib.timer_create(_CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(self._timer)):
            return
        sec = int(delay_s)
        spec = _Itimerspec()
        spec.value.sec, spec.value.nsec = sec, max(1, int((delay_s - sec) * 1e9))
        if lib.timer_settime(self._timer, 0, ctypes.byref(spec), None):
            lib.timer_delete(self._timer)
            return
        self.armed = True

    def cancel(self) -> None:
        """Disarm the timer (the process goes on)."""
        if self.armed:
            self._lib.timer_delete(self._timer)
            self.armed = False


@contextlib.contextmanager
def bounded_teardown(limit_s: float, status: int, stacks: IO) -> Iterator[None]:
    """Run the block; if it has not finished after ``limit_s`` wall seconds, write every
    thread's stack to ``stacks`` (an open file) and, :data:`STACKS_MARGIN_S` later, end the
    process with exit status ``status`` (:class:`ExitTimer`; where that is not available, the
    stack dump ends it with status 1). Works while the block hangs in C code holding the GIL."""
    stacks.flush()
    timer = ExitTimer(limit_s + STACKS_MARGIN_S, status)
    faulthandler.dump_traceback_later(limit_s, exit=not timer.armed, file=stacks)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()
        timer.cancel()


def hang_if_asked(name: str) -> None:
    """Test hook: hang for ever, holding the GIL, if :data:`HANG_ENV` lists ``name``.

    Locks a fresh pthread mutex twice from this thread through ``ctypes.PyDLL`` (which keeps
    the GIL during the call): a futex wait no signal ends, as in the Fast DDS deadlock.
    """
    if name not in os.environ.get(HANG_ENV, "").split(","):
        return
    mutex = ctypes.create_string_buffer(64)  # zeroed: PTHREAD_MUTEX_INITIALIZER
    libc = ctypes.PyDLL(None)
    libc.pthread_mutex_lock(mutex)
    libc.pthread_mutex_lock(mutex)  # never returns
