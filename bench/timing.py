"""What every benchmark here reports: min / median / max over repetitions after warm-up, and load.

This machine's cores may be shared (other processes, other helpers' builds and tests), so a
figure means little without the load beside it. :func:`load` is the 1, 5 and 15 minute load
averages and the core count; :func:`measure` runs ``fn`` ``warmup`` times untimed (compilation,
caches, page faults) and then ``repeat`` times timed, and returns a :class:`Timing` with all the
samples. Scripts print ``Timing.describe()`` or quote min / median / max.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass


def load_average() -> tuple[float, float, float]:
    return os.getloadavg()


def load() -> str:
    """``"load 1.52/1.31/0.98 on 2 cores"`` (1, 5 and 15 minute load averages)."""
    one, five, fifteen = load_average()
    return f"load {one:.2f}/{five:.2f}/{fifteen:.2f} on {os.cpu_count()} cores"


@dataclass(frozen=True)
class Timing:
    """Wall-clock seconds of ``repeat`` timed runs (after ``warmup`` untimed ones)."""

    samples: tuple[float, ...]
    warmup: int
    load_before: float
    load_after: float

    @property
    def min(self) -> float:
        return min(self.samples)

    @property
    def median(self) -> float:
        return statistics.median(self.samples)

    @property
    def max(self) -> float:
        return max(self.samples)

    def rate(self, work: float) -> tuple[float, float, float]:
        """``work / time`` for the slowest, median and fastest run: ``(min, median, max)``."""
        return work / self.max, work / self.median, work / self.min

    def describe(self, unit: str = "s", scale: float = 1.0) -> str:
        """``"min 1.2 / median 1.3 / max 1.9 ms over 7 runs (2 warm-up), load 1.5->1.6"``."""
        return (
            f"min {self.min * scale:.3g} / median {self.median * scale:.3g} / "
            f"max {self.max * scale:.3g} {unit} over {len(self.samples)} runs "
            f"({self.warmup} warm-up), load {self.load_before:.2f}->{self.load_after:.2f}"
        )


def measure(fn: Callable[[], object], *, repeat: int, warmup: int = 1) -> Timing:
    """Time ``fn()`` ``repeat`` times after ``warmup`` untimed calls."""
    if repeat < 1 or warmup < 0:
        raise ValueError(f"repeat must be >= 1 and warmup >= 0, got {repeat} and {warmup}")
    for _ in range(warmup):
        fn()
    before = load_average()[0]
    samples = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return Timing(tuple(samples), warmup, before, load_average()[0])


def spread(values: list[float], spec: str = ".3g") -> str:
    """``"min / median / max"`` of a list of figures (e.g. rates from several processes)."""
    return " / ".join(
        format(v, spec) for v in (min(values), statistics.median(values), max(values))
    )
