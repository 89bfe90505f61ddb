"""Where a sweep's tasks run: this machine's cores (processes) or a Dask cluster.

An executor is a function ``(fn, tasks) -> iterator of (task, result)`` that yields each task's
result as soon as it is done, in any order; the sweep writes it at once. ``fn`` must be a
module-level function (it is pickled to the workers).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

from circform import stop
from circform.errors import ConfigError

Task = tuple[Any, ...]
Executor = Callable[[Callable[..., Any], Sequence[Task]], Iterator[tuple[Task, Any]]]


def default_workers() -> int:
    """This machine's cores available to the process."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


PR_SET_PDEATHSIG = 1
"""``prctl`` option (linux/prctl.h): the signal a process gets when its parent thread exits."""


def die_with_parent(parent_pid: int) -> None:
    """Make this process (a pool worker) get SIGKILL when its parent dies, whatever kills it.

    Linux's parent-death signal (``prctl(PR_SET_PDEATHSIG, SIGKILL)``); if the parent died before
    the call (then this process was already re-parented) the worker exits at once. Elsewhere a
    watchdog thread polls the parent's pid every second and exits when it is gone."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    armed = False
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):  # pragma: no cover - no libc prctl
            armed = False
    if os.getppid() != parent_pid:
        os._exit(1)
    if not armed:  # pragma: no cover - not Linux
        import threading

        def watch() -> None:
            while os.getppid() == parent_pid:
                threading.Event().wait(1.0)
            os._exit(1)

        threading.Thread(target=watch, daemon=True, name="circform-parent-watchdog").start()


MAX_WORKERS_PER_CORE = 8

STOP_POLL_S = 0.25
"""Longest wait for a pool result between two looks at the stop request (:mod:`circform.stop`):
a signal's exception can be lost, or land in another thread than the one waiting."""


def check_worker_count(workers: int, field: str = "--workers") -> int:
    """Refuse more worker processes than :data:`MAX_WORKERS_PER_CORE` per core of this machine
    (each is a Python process of some 100 MB; a thousand would exhaust memory)."""
    limit = MAX_WORKERS_PER_CORE * default_workers()
    if workers > limit:
        raise ConfigError(
            field, workers, f"at most {limit} on this machine ({default_workers()} cores)"
        )
    return workers


def stop_workers(pool: ProcessPoolExecutor) -> None:
    """Kill a pool's worker processes and drop its queued tasks."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for process in processes:
        if process.is_alive():
            process.kill()
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.join(timeout=5)


def serial_executor(fn: Callable[..., Any], tasks: Sequence[Task]) -> Iterator[tuple[Task, Any]]:
    """Run the tasks one after the other in this process."""
    for task in tasks:
        stop.check()
        yield task, fn(*task)


def process_executor(workers: int | None = None) -> Executor:
    """Run the tasks on ``workers`` processes (default: every core); 1 means in this process."""
    if workers is None:
        workers = default_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError("--workers", workers, "expected an integer >= 1")
    check_worker_count(workers)
    if workers == 1:
        return serial_executor

    def run(fn: Callable[..., Any], tasks: Sequence[Task]) -> Iterator[tuple[Task, Any]]:
        pending_tasks = list(tasks)
        # fork (the default on Linux): workers start from this process's imports, and a forked
        # worker runs the compiled kernels serially (see circform.fast.backend); each worker
        # dies with this process, even after SIGKILL (no orphan keeps computing)
        pool = ProcessPoolExecutor(
            max_workers=workers, initializer=die_with_parent, initargs=(os.getpid(),)
        )
        try:
            # keep 2 tasks per worker in flight so that finished results are written promptly
            running: dict[Any, Task] = {}
            while pending_tasks or running:
                while pending_tasks and len(running) < 2 * workers:
                    task = pending_tasks.pop(0)
                    running[pool.submit(fn, *task)] = task
                finished, _ = wait(running, timeout=STOP_POLL_S, return_when=FIRST_COMPLETED)
                stop.check()  # a stop request is seen within STOP_POLL_S, not at the next result
                for future in finished:
                    yield running.pop(future), future.result()
        except BaseException:
            # Ctrl-C, a failed task, or the consumer stopped: stop the workers now instead of
            # waiting for the chunks they are running (whole, even if a second signal comes)
            with stop.deferred():
                stop_workers(pool)
            raise
        pool.shutdown(wait=True)

    return run
