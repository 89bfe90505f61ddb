"""Compiled fast path (Numba) of :func:`circform.sim.simulate`, registered as backend ``"numba"``.

``simulate(..., backend="auto")`` (the default) runs here whenever the problem is one this path
handles (ideal sensing, laws (17) and (21), any graph kind, ``rk4`` or ``sampled``, the omega
limit) and on the NumPy reference path otherwise; ``backend="numpy"`` forces the reference,
``backend="numba"`` forces this path. The two agree to 1e-12 (``tests/test_fast_path.py``).

Kernels are compiled on first use and cached on disk next to their modules (``__pycache__``), so
a second process starts without compiling. Modules: :mod:`~circform.fast.trig` (vectorisable sine
and cosine), :mod:`~circform.fast.kernels_complete` (tiled unordered pairs),
:mod:`~circform.fast.kernels_sparse` (neighbour tables), :mod:`~circform.fast.loops` (fused time
loops), :mod:`~circform.fast.backend` (dispatch), :mod:`~circform.fast.rotating` (eq. 3).
"""

from __future__ import annotations

from circform.fast.backend import run, unsupported
from circform.sim import BACKENDS

BACKENDS["numba"] = run

__all__ = ["run", "unsupported"]
