"""Stop requests: how SIGINT, SIGTERM and SIGHUP stop a circform command, and are never lost.

A command of the ``circform`` CLI runs inside :func:`handling`. There a stop signal (Ctrl-C's
SIGINT, SIGTERM, SIGHUP) does two things:

1. it **records** the request here (:func:`requested`), and
2. it **raises** :class:`Terminated` (a ``KeyboardInterrupt``) in the main thread, so every
   ``finally`` and ``except BaseException`` on the way out runs (an output folder is left as it
   was, pool workers are stopped).

The record is what makes the stop reliable. The exception alone can be lost: Python runs the
handler between two bytecodes of whatever the main thread is doing, and code on the way may
swallow it. It happens: Cython's typed-memoryview support code, run when a Cython extension
(``numpy.random._generator``, imported lazily by the first ``np.random.default_rng``) is
imported, registers its types with ``collections.abc.Sequence`` inside a bare ``try: ...
except: pass``, and a KeyboardInterrupt raised there vanishes; the run then went on to its end
(1 SIGTERM in 15-80 was lost that way: ``bench/signal_loss.py``). So the loops that take time
call :func:`check` and raise the interruption themselves while a stop is requested:

- the reference loop (:func:`circform.sim.reference.run_numpy`) at every step;
- the compiled path (:mod:`circform.fast`) between spans of about 2^26 pair evaluations (the
  spans of the observer seam, :mod:`circform.sim.observe`: the same bits as one call);
- sweeps between parts, and between the trials of a part run in this process;
- :func:`circform.sim.run_problem` before and after any backend.

While a stop unwinds, what must not be half done runs :func:`deferred`: the commit and the
clean-up of an output folder (:mod:`circform.outputs`). A signal that arrives there (a second
Ctrl-C) is recorded, not raised inside; the section finishes and then the stop goes on.

Library users who never enter :func:`handling` see no change: :func:`check` does nothing, no
handler is installed, the compiled path runs in one call. A process forked from a handling one
(a sweep's pool worker) is not handling: its signals take their default action, as before.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""The signals that ask a command to stop (128 + the signal is its exit status)."""


class Terminated(KeyboardInterrupt):
    """A stop signal arrived (SIGINT, SIGTERM or SIGHUP): unwound like Ctrl-C. ``signum`` is
    the signal; a command stopped by it exits with status ``128 + signum``."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = int(signum)

    def __str__(self) -> str:
        return f"stopped by {signal.Signals(self.signum).name}"


class _State:
    """This process's stop state (one per process; reset in a forked child)."""

    def __init__(self) -> None:
        self.owner: int | None = None  # pid of the process handling stop signals
        self.requested: int | None = None  # the first stop signal received
        self.deferring = 0  # depth of :func:`deferred` sections


_state = _State()


def _forget_in_child() -> None:
    global _state
    _state = _State()


os.register_at_fork(after_in_child=_forget_in_child)


def armed() -> bool:
    """Whether this process handles stop signals (it runs inside :func:`handling`)."""
    return _state.owner == os.getpid()


def requested() -> int | None:
    """The stop signal received (the first one), or None."""
    return _state.requested if armed() else None


def request(signum: int) -> None:
    """Record a stop request for ``signum`` (the first one wins); does not raise."""
    if armed() and _state.requested is None:
        _state.requested = int(signum)


def check() -> None:
    """Raise :class:`Terminated` if a stop was requested (and no :func:`deferred` section
    runs). Cheap: loops call it at every step. Does nothing outside :func:`handling`."""
    if _state.requested is not None and not _state.deferring and armed():
        raise Terminated(_state.requested)


@contextlib.contextmanager
def deferred(*, raise_after: bool = True) -> Iterator[None]:
    """A section a stop must not cut in half (creating a staging folder, moving results into
    place, removing it): a stop signal inside is recorded, not raised. A stop that arrived
    during the section is raised when it ends, unless the section runs while an exception is
    already being handled (the clean-up of an interruption: that one goes on), or
    ``raise_after`` is False (the caller calls :func:`check` where it can clean up)."""
    before = _state.requested
    _state.deferring += 1
    try:
        yield
    finally:
        _state.deferring -= 1
    if raise_after and before is None and sys.exc_info()[0] is None:
        check()


def _handler(signum: int, frame: Any) -> None:
    if not armed():  # a forked child (pool worker): the default action, as before
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)
        return
    request(signum)
    if not _state.deferring:
        raise Terminated(signum)


def _is_default(sig: int) -> bool:
    handler = signal.getsignal(sig)
    if sig == signal.SIGINT:
        return handler is signal.default_int_handler
    return handler is signal.SIG_DFL


@contextlib.contextmanager
def handling() -> Iterator[None]:
    """While the block runs, SIGINT, SIGTERM and SIGHUP stop this process as the module
    docstring says. Only signals whose disposition is the default are taken (a signal ignored
    by ``nohup`` or a background shell stays ignored; a handler a command sets itself inside
    wins). Outside the main thread, or nested, it does nothing. On the way out the handlers and
    the state are restored (a later library call in this process sees no stop)."""
    if threading.current_thread() is not threading.main_thread() or armed():
        yield
        return
    previous = {}
    for sig in STOP_SIGNALS:
        if _is_default(sig):
            previous[sig] = signal.signal(sig, _handler)
    _state.owner, _state.requested, _state.deferring = os.getpid(), None, 0
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
        _state.owner, _state.requested = None, None
