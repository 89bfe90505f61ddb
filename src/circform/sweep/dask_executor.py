"""Sweeps on a Dask distributed cluster (install extra ``circform[sweep]``).

``dask_executor("tcp://host:8786")`` connects to a running scheduler; ``dask_executor("local")``
starts a :class:`distributed.LocalCluster` of worker *processes* on this machine. The workers
need circform installed (same version). Results do not depend on the executor: every trial's
seed comes from its coordinates.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any

from circform import stop
from circform.errors import ConfigError, MissingExtraError

try:
    import distributed
except ImportError:  # pragma: no cover - exercised by the missing-extra test
    raise MissingExtraError("Dask sweeps", "sweep") from None

from circform.sweep.executors import (
    STOP_POLL_S,
    Executor,
    Task,
    check_worker_count,
    default_workers,
)

CONNECT_TIMEOUT_S = 10.0
"""How long to wait for a scheduler given by address."""


def dask_executor(address: str, *, workers: int | None = None) -> Executor:
    """An executor submitting every task to Dask and yielding results as they complete."""
    if not isinstance(address, str) or not address:
        raise ConfigError("--dask", address, "expected a scheduler address or 'local'")
    if address == "local" and workers is not None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ConfigError("--workers", workers, "expected an integer >= 1")
        check_worker_count(workers)

    def run(fn: Callable[..., Any], tasks: Sequence[Task]) -> Iterator[tuple[Task, Any]]:
        if not tasks:
            return
        cluster = None
        if address == "local":
            cluster = distributed.LocalCluster(
                n_workers=workers or default_workers(),
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
            )
            client = distributed.Client(cluster)
        else:
            try:
                client = distributed.Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
            except (OSError, TimeoutError) as exc:
                raise ConfigError(
                    "--dask", address, f"cannot reach the scheduler ({exc})"
                ) from None
        try:
            pending = {client.submit(fn, *task, pure=False): task for task in tasks}
            while pending:  # as they complete, looking at the stop request between waits
                try:
                    done, _ = distributed.wait(
                        list(pending), timeout=STOP_POLL_S, return_when="FIRST_COMPLETED"
                    )
                except TimeoutError:
                    done = set()
                stop.check()
                for future in done:
                    yield pending.pop(future), future.result()
        finally:
            with stop.deferred():  # a second stop signal does not leave the cluster running
                client.close()
                if cluster is not None:
                    cluster.close()

    return run
