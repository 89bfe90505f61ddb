"""Compiled fast path (Numba) of :func:`circform.sim.simulate`: backend ``"numba"`` for the
kinematic plant, registered by name in :data:`circform.sim.BACKENDS` (imported on first use).

``simulate(..., backend="auto")`` (the default) runs here whenever the problem is one this path
handles (ideal sensing, laws (17) and (21), any graph kind, ``rk4`` or ``sampled``, the omega
limit) and on the NumPy reference path otherwise; ``backend="numpy"`` forces the reference,
``backend="numba"`` forces this path. The two agree to 1e-12 (``tests/test_fast_path.py``).

Kernels are compiled on first use and cached on disk next to their modules
(``src/circform/fast/__pycache__`` in an editable install; Numba's user cache directory when that
is not writable), so a second process starts without compiling (about 1 s to load instead of
about 30-60 s to compile); :mod:`~circform.fast.cache` drops a stale cache at the first run,
never at import. Modules: :mod:`~circform.fast.trig` (vectorisable sine
and cosine), :mod:`~circform.fast.kernels_complete` (tiled unordered pairs),
:mod:`~circform.fast.kernels_sparse` (neighbour tables), :mod:`~circform.fast.kernels_lanes`
(small trials side by side in SIMD lanes), :mod:`~circform.fast.loops` (the fused time loop),
:mod:`~circform.fast.drive_parallel` (one large swarm over all cores),
:mod:`~circform.fast.backend` (dispatch by size), :mod:`~circform.fast.rotating` (eq. 3).
"""

from __future__ import annotations

from circform.fast.backend import run, unsupported
from circform.fast.cache import ensure_fresh_cache

__all__ = ["ensure_fresh_cache", "run", "unsupported"]
