"""Which matplotlib backend the command-line tools use (the library itself never chooses)."""

from __future__ import annotations

import os
import sys


def has_display() -> bool:
    """Whether a window can open: X11 or Wayland on Linux; always on macOS and Windows."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def headless_backend() -> str | None:
    """For command-line tools: choose matplotlib's non-interactive ``Agg`` backend when no display
    is set and the user chose none (``MPLBACKEND``). Returns the backend chosen, or None when the
    choice was left to matplotlib and the user. Never called on import of circform."""
    if has_display() or os.environ.get("MPLBACKEND"):
        return None
    if "matplotlib" in sys.modules:
        import matplotlib

        matplotlib.use("Agg")
    else:
        os.environ["MPLBACKEND"] = "Agg"  # read by matplotlib when it is imported
    return "Agg"
