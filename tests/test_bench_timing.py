"""bench/timing.py: min / median / max of repeated runs after warm-up, and the load."""

import sys

import pytest

from .conftest import ROOT

sys.path.insert(0, str(ROOT / "bench"))
from timing import Timing, load, measure, spread  # noqa: E402


def test_measure_counts_warmup_and_timed_runs():
    calls = []
    timing = measure(lambda: calls.append(1), repeat=5, warmup=2)
    assert len(calls) == 7 and len(timing.samples) == 5 and timing.warmup == 2
    assert timing.min <= timing.median <= timing.max
    with pytest.raises(ValueError, match="repeat"):
        measure(lambda: None, repeat=0)


def test_rates_and_description():
    timing = Timing(samples=(2.0, 1.0, 4.0), warmup=1, load_before=1.5, load_after=2.0)
    assert (timing.min, timing.median, timing.max) == (1.0, 2.0, 4.0)
    assert timing.rate(8.0) == (2.0, 4.0, 8.0)  # slowest, median, fastest run
    text = timing.describe("ms", 1e3)
    assert text.startswith("min 1e+03 / median 2e+03 / max 4e+03 ms over 3 runs (1 warm-up)")
    assert "load 1.50->2.00" in text
    assert spread([3.0, 1.0, 2.0], ".1f") == "1.0 / 2.0 / 3.0"
    assert load().startswith("load ") and "cores" in load()
