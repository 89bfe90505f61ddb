"""A headless Chromium for tests of the HTML report (Debian's `chromium`; `make test` installs it
where it can). Flags for root on a machine without network or display."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    "--virtual-time-budget=15000",  # let load events and the video's metadata arrive
]


def chromium() -> str:
    """Path of a headless-capable Chromium, or skip the test with one line."""
    for name in ("chromium", "chromium-headless-shell", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    pytest.skip("no headless Chromium installed (apt-get install chromium; make test tries)")


def run_browser(page: Path, profile: Path, *extra: str) -> subprocess.CompletedProcess:
    """Open ``page`` (a file) with a fresh profile folder; stderr carries the console log."""
    cmd = [chromium(), *FLAGS, f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0"]
    return subprocess.run(
        [*cmd, *extra, page.resolve().as_uri()], capture_output=True, text=True, timeout=120
    )


def console_lines(stderr: str) -> list[str]:
    """The page's console messages (errors, uncaught exceptions, logs) in Chromium's log."""
    return [line for line in stderr.splitlines() if ":CONSOLE" in line]


def dump_dom(page: Path, profile: Path) -> tuple[str, list[str]]:
    """The DOM after load (with what the page's scripts wrote) and the console messages."""
    done = run_browser(page, profile, "--dump-dom")
    return done.stdout, console_lines(done.stderr)


def screenshot(page: Path, profile: Path, out: Path, *, size=(1280, 3200)) -> Path:
    run_browser(page, profile, f"--window-size={size[0]},{size[1]}", f"--screenshot={out}")
    return out
