"""Compiled fast path (Numba) of :func:`circform.sim.simulate`, registered as backend ``"numba"``.

``simulate(..., backend="auto")`` (the default) runs here whenever the problem is one this path
handles (ideal sensing, laws (17) and (21), any graph kind, ``rk4`` or ``sampled``, the omega
limit) and on the NumPy reference path otherwise; ``backend="numpy"`` forces the reference,
``backend="numba"`` forces this path. The two agree to 1e-12 (``tests/test_fast_path.py``).

Kernels are compiled on first use and cached on disk next to their modules
(``src/circform/fast/__pycache__`` in an editable install; Numba's user cache directory when that
is not writable), so a second process starts without compiling (about 1 s to load instead of
about 30-60 s to compile). Modules: :mod:`~circform.fast.trig` (vectorisable sine
and cosine), :mod:`~circform.fast.kernels_complete` (tiled unordered pairs),
:mod:`~circform.fast.kernels_sparse` (neighbour tables), :mod:`~circform.fast.kernels_lanes`
(small trials side by side in SIMD lanes), :mod:`~circform.fast.loops` (the fused time loop),
:mod:`~circform.fast.drive_parallel` (one large swarm over all cores),
:mod:`~circform.fast.backend` (dispatch by size), :mod:`~circform.fast.rotating` (eq. 3).
"""

from __future__ import annotations

import hashlib
from pathlib import Path


def _drop_stale_cache() -> None:
    """Delete Numba's cached kernels when any source they were compiled from has changed.

    Numba checks only the file of the cached function itself, not the files of the kernels it
    calls nor the constants it froze in (``COINCIDENT_DISTANCE``, ``ARC_SMALL_TURN``); a stale
    caller would run old code, or crash. A fingerprint of every such source is kept beside the
    cache. A read-only install (no writable ``__pycache__``) leaves Numba to its own cache.
    """
    here = Path(__file__).resolve().parent
    sources = sorted(here.glob("*.py")) + [here.parent / "sensing.py", here.parent / "dynamics.py"]
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in sources)).hexdigest()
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


_drop_stale_cache()

from circform.fast.backend import run, unsupported  # noqa: E402
from circform.fast.camera_loop import run_camera  # noqa: E402
from circform.sim import BACKENDS  # noqa: E402

BACKENDS["numba"] = run
BACKENDS["camera"] = run_camera  # the camera sensor fused with its laws (issue 13)

__all__ = ["run", "unsupported"]
