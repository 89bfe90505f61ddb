"""Numba's on-disk kernel cache, dropped when a source it was compiled from has changed.

Numba checks only the file of the cached function itself, not the files of the kernels it calls
nor the constants it froze in (``COINCIDENT_DISTANCE``, ``ARC_SMALL_TURN``); a stale caller would
run old code, or crash. A fingerprint of every such source is kept beside the cache and checked
once per process, by the entry points of :mod:`circform.fast` before their first kernel call (a
kernel's cache is read at its first call, not at import), never at import. A read-only install
(no writable ``__pycache__``) leaves Numba to its own cache.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_CHECKED = False


def kernel_sources() -> list[Path]:
    """Every source the compiled kernels depend on."""
    here = Path(__file__).resolve().parent
    package = here.parent
    return sorted(here.glob("*.py")) + [
        package / "sensing" / "base.py",
        package / "dynamics" / "unicycle.py",
    ]


def ensure_fresh_cache() -> None:
    """Delete the cached kernels if their sources changed since they were cached (once)."""
    global _CHECKED
    if _CHECKED:
        return
    _CHECKED = True
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in kernel_sources())).hexdigest()
    cache = here / "__pycache__"
    stamp = cache / "circform-fast-sources.sha256"
    try:
        if stamp.read_text() == digest:
            return
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for old in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
            old.unlink()
        stamp.write_text(digest)
    except OSError:
        pass
