"""A small progress line on stderr for long runs (no dependency, silent when not a terminal)."""

from __future__ import annotations

import sys
import time


class Progress:
    """Prints ``label: done/total (pct) rate/s ETA`` at most every ``interval`` seconds."""

    def __init__(
        self,
        total: int,
        *,
        enabled: bool = True,
        label: str = "",
        interval: float = 0.5,
        unit: str = "steps",
    ) -> None:
        self.total = max(int(total), 1)
        self.enabled = enabled
        self.label = label
        self.interval = interval
        self.unit = unit
        self.start = time.perf_counter()
        self._last = 0.0
        self._shown = False
        self._drawn: int | None = None  # the ``done`` of the line on screen

    def update(self, done: int) -> None:
        """Redraw the line for ``done`` units (throttled; the final count is always drawn once)."""
        if not self.enabled or done == self._drawn:
            return
        now = time.perf_counter()
        if now - self._last < self.interval and done < self.total:
            return
        self._drawn = done
        self._last = now
        elapsed = now - self.start
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - done) / rate if rate > 0 else float("inf")
        pct = 100.0 * done / self.total
        sys.stderr.write(
            f"\r{self.label}: {done}/{self.total} {self.unit} ({pct:5.1f}%) "
            f"{rate:,.0f}/s ETA {eta:5.1f} s   "
        )
        sys.stderr.flush()
        self._shown = True

    def close(self) -> None:
        """Draw the final count (unless it is already on screen) and end the line."""
        if self.enabled and self._shown:
            self.update(self.total)
            sys.stderr.write("\n")
            sys.stderr.flush()
