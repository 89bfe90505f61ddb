"""Shared fixtures: seeded generators and paths."""

from __future__ import annotations

import signal
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "paper"

# The commands the tests start behave as a user's foreground command: a signal that this test
# process inherited as ignored (a suite run in the background of a non-interactive shell ignores
# SIGINT; one under `nohup` ignores SIGHUP) would be ignored by every child too, since an ignored
# disposition survives exec. circform honours an inherited "ignore" on purpose (nohup), so reset
# them here; the tests that send these signals then test circform, not how the suite was started.
for _sig in (signal.SIGINT, signal.SIGHUP, signal.SIGTERM):
    if signal.getsignal(_sig) is signal.SIG_IGN:
        signal.signal(_sig, signal.default_int_handler if _sig == signal.SIGINT else signal.SIG_DFL)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
