"""Where a sweep's tasks run: this machine's cores (processes) or a Dask cluster.

An executor is a function ``(fn, tasks) -> iterator of (task, result)`` that yields each task's
result as soon as it is done, in any order; the sweep writes it at once. ``fn`` must be a
module-level function (it is pickled to the workers).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

from circform.errors import ConfigError

Task = tuple[Any, ...]
Executor = Callable[[Callable[..., Any], Sequence[Task]], Iterator[tuple[Task, Any]]]


def default_workers() -> int:
    """This machine's cores available to the process."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def serial_executor(fn: Callable[..., Any], tasks: Sequence[Task]) -> Iterator[tuple[Task, Any]]:
    """Run the tasks one after the other in this process."""
    for task in tasks:
        yield task, fn(*task)


def process_executor(workers: int | None = None) -> Executor:
    """Run the tasks on ``workers`` processes (default: every core); 1 means in this process."""
    if workers is None:
        workers = default_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError("--workers", workers, "expected an integer >= 1")
    if workers == 1:
        return serial_executor

    def run(fn: Callable[..., Any], tasks: Sequence[Task]) -> Iterator[tuple[Task, Any]]:
        pending_tasks = list(tasks)
        with ProcessPoolExecutor(max_workers=workers) as pool:
            # keep 2 tasks per worker in flight so that finished results are written promptly
            running: dict[Any, Task] = {}
            while pending_tasks or running:
                while pending_tasks and len(running) < 2 * workers:
                    task = pending_tasks.pop(0)
                    running[pool.submit(fn, *task)] = task
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in finished:
                    yield running.pop(future), future.result()

    return run


def make_executor(*, dask: str | None = None, workers: int | None = None) -> Executor:
    """The local process executor, or the Dask one for ``dask = ADDRESS`` or ``"local"``."""
    if dask is None:
        return process_executor(workers)
    from circform.sweep.dask_executor import dask_executor

    return dask_executor(dask, workers=workers)
