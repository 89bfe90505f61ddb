"""Vectorisable sine and cosine, and the angle wrap of :func:`circform.angles.wrap`, for kernels.

A call to libm's ``sin``/``cos`` stops LLVM from vectorising the loop around it. The kernels
instead use a Cody-Waite reduction by ``pi/2`` (three-part constant, exact for ``|x| < 1e5``) and
Taylor polynomials on ``[-pi/4, pi/4]`` (degree 17 for sine, 18 for cosine: truncation below
``1e-19``), accurate to about one ulp of float64; ``|x| >= 1e5`` falls back to libm in a second,
scalar pass. Tested against NumPy in ``tests/test_fast_trig.py``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.extending import register_jitable

FASTMATH = {"contract", "reassoc", "nsz", "arcp"}
"""LLVM flags of the kernels: reassociation (vectorised sums) and FMA contraction; NaN and inf
keep their meaning."""
EXACT_MATH = {"contract", "nsz", "arcp"}
"""Flags of this module's array functions: no reassociation, which would fold the three-part
``pi/2`` of the reduction back into one constant (and ``(a + pi) - pi`` into ``a``). The scalar
helpers are inlined (so that loops vectorise) and take the flags of the function they are
inlined into: call them only from functions with these flags, i.e. from this module."""
KERNEL = {"cache": True, "fastmath": FASTMATH, "error_model": "numpy"}
"""``njit`` options of a kernel that only Python calls (the entry points, parallel kernels)."""
INLINED = {**KERNEL, "forceinline": True}
"""``njit`` options of a kernel that other kernels call: LLVM inlines it into every caller, so
that no call crosses from one compiled library into another and the bits of a run do not depend
on what the process loaded before. Without it, a callee existed twice in a process (its own
body, and the copy linked into and optimised again inside its caller) under one weak symbol; a
call bound to whichever was loaded first (a fresh compile loads the callee's own body first, a
cached caller brings its copy), and under ``reassoc``/``contract``/``arcp`` the two copies
rounded differently: the same seed gave other bits after a cold compile than from the cache
(``tests/test_cache_bits.py``; cost: ``bench/cache_bits.py``)."""
_EXACT_INLINED = {"cache": True, "fastmath": EXACT_MATH, "forceinline": True}

_TWO_OVER_PI = 0.6366197723675814
_PIO2_1 = 1.570796325802803
_PIO2_2 = 9.920935791635221e-10
_PIO2_3 = 5.170182981794105e-19
REDUCTION_LIMIT = 1e5
_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI


@register_jitable(inline="always")
def taylor_sincos(r):
    """``(sin(r), cos(r))`` for ``|r| <= pi/4`` by Taylor polynomials (degree 17 and 18), on
    floats or arrays (:mod:`~circform.fast.camera_draws` evaluates it in NumPy too)."""
    z = r * r
    sp = 1.0 / 355687428096000.0 - z * (1.0 / 121645100408832000.0)
    sp = 1.0 / 1307674368000.0 - z * sp
    sp = 1.0 / 6227020800.0 - z * sp
    sp = 1.0 / 39916800.0 - z * sp
    sp = 1.0 / 362880.0 - z * sp
    sp = 1.0 / 5040.0 - z * sp
    sp = 1.0 / 120.0 - z * sp
    sp = 1.0 / 6.0 - z * sp
    cp = 1.0 / 6402373705728000.0 - z * (1.0 / 6402373705728000.0 / 306.0)
    cp = 1.0 / 20922789888000.0 - z * cp
    cp = 1.0 / 87178291200.0 - z * cp
    cp = 1.0 / 479001600.0 - z * cp
    cp = 1.0 / 3628800.0 - z * cp
    cp = 1.0 / 40320.0 - z * cp
    cp = 1.0 / 720.0 - z * cp
    cp = 1.0 / 24.0 - z * cp
    return r - r * z * sp, 1.0 - 0.5 * z + z * z * cp


@njit(cache=True, fastmath=EXACT_MATH, inline="always")
def sincos(x: float) -> tuple[float, float]:
    """``(sin(x), cos(x))`` for ``|x| < REDUCTION_LIMIT``, about 1 ulp, branch-free."""
    k = math.floor(x * _TWO_OVER_PI + 0.5)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    sin_r, cos_r = taylor_sincos(r)
    q = int(k) & 3
    swap = (q & 1) == 1
    s = cos_r if swap else sin_r
    c = sin_r if swap else cos_r
    s = -s if q >= 2 else s
    c = -c if (q == 1 or q == 2) else c
    return s, c


@njit(**_EXACT_INLINED)
def sincos_array(theta: np.ndarray, s: np.ndarray, c: np.ndarray) -> None:
    """``s[:] = sin(theta)``, ``c[:] = cos(theta)`` over flat arrays (vectorised, then fix-up)."""
    n = theta.shape[0]
    far = False
    for i in range(n):
        si, ci = sincos(theta[i])
        s[i] = si
        c[i] = ci
        far |= abs(theta[i]) >= REDUCTION_LIMIT
    if far:
        for i in range(n):
            if not abs(theta[i]) < REDUCTION_LIMIT:
                s[i] = math.sin(theta[i])
                c[i] = math.cos(theta[i])


@njit(**_EXACT_INLINED)
def sincos_scalar(x: float) -> tuple[float, float]:
    """:func:`sincos` with the libm fall-back for large or non-finite ``x``."""
    if abs(x) < REDUCTION_LIMIT:
        return sincos(x)
    return math.sin(x), math.cos(x)


@njit(cache=True, fastmath=EXACT_MATH, inline="always")
def wrap_angle(a: float) -> float:
    """:func:`circform.angles.wrap`, ``mod(a + pi, 2 pi) - pi`` with ``-pi -> pi``, without fmod.

    For ``a + pi`` in ``[-2 pi, 4 pi)`` (every heading after one step) the subtraction of
    ``k * 2 pi`` is exact (``k = 0, 1``, Sterbenz) or the same rounded addition NumPy does
    (``k = -1``), so the result is NumPy's to the bit; farther out it is within an ulp of it.
    """
    y = a + math.pi
    k = math.floor(y * _INV_TWO_PI)
    w = y - k * _TWO_PI
    if w < 0.0:
        w += _TWO_PI
    elif w >= _TWO_PI:
        w -= _TWO_PI
    w -= math.pi
    return math.pi if w == -math.pi else w


@njit(**_EXACT_INLINED)
def wrap_array(a: np.ndarray) -> None:
    """``a[:] = wrap(a)`` in place (see :func:`wrap_angle`)."""
    for i in range(a.shape[0]):
        a[i] = wrap_angle(a[i])


_ATAN_EIGHTHS = np.arctan(np.arange(9) / 8.0)
"""``atan(k/8)``, ``k = 0..8``: the table of :func:`atan2_fast`'s reduction."""
_HALF_PI = 0.5 * math.pi


@njit(cache=True, fastmath=EXACT_MATH, inline="always")
def atan2_fast(y: float, x: float) -> float:
    """``atan2(y, x)`` to about one ulp, branch-free (so that a loop around it vectorises).

    ``t = min(|x|, |y|) / max(|x|, |y|)`` in ``[0, 1]``; ``atan(t) = atan(c) + atan(s)`` with
    ``c = round(8 t)/8`` (a table of nine values) and ``s = (t - c)/(1 + t c)``, ``|s| <= 1/16``,
    whose odd Taylor series to ``s^13`` truncates below ``1e-18`` relative; then the octant.
    Zero or non-finite input gives a finite angle (a masked lane never indexes out of the table).
    """
    ax = abs(x)
    ay = abs(y)
    big = max(ax, ay)
    small = min(ax, ay)
    t = small / big if big > 0.0 else 0.0
    t = t if t <= 1.0 else 0.0  # NaN (inf/inf) too
    k = math.floor(t * 8.0 + 0.5)
    c = k * 0.125
    s = (t - c) / (1.0 + t * c)
    z = s * s
    p = 1.0 / 13.0 - z * (1.0 / 15.0)
    p = 1.0 / 11.0 - z * p
    p = 1.0 / 9.0 - z * p
    p = 1.0 / 7.0 - z * p
    p = 1.0 / 5.0 - z * p
    p = 1.0 / 3.0 - z * p
    r = _ATAN_EIGHTHS[int(k)] + (s - s * z * p)
    r = _HALF_PI - r if ay > ax else r
    r = math.pi - r if math.copysign(1.0, x) < 0.0 else r  # signed zeros as atan2 has them
    return -r if math.copysign(1.0, y) < 0.0 else r


@njit(cache=True, fastmath=EXACT_MATH, inline="always")
def atan_fast(t: float) -> float:
    """``atan(t)`` (see :func:`atan2_fast`)."""
    return atan2_fast(t, 1.0)


@njit(cache=True, fastmath=EXACT_MATH, inline="always")
def asin_fast(x: float) -> float:
    """``asin(x)`` for ``x`` in ``[-1, 1]``, as ``atan2(x, sqrt((1 - x)(1 + x)))``."""
    return atan2_fast(x, math.sqrt((1.0 - x) * (1.0 + x)))


_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
EXP_LIMIT = 708.0
""":func:`exp_array` clips its argument to ``[-EXP_LIMIT, EXP_LIMIT]`` (normal results)."""


@njit(**_EXACT_INLINED)
def exp_array(x: np.ndarray, bits: np.ndarray, out: np.ndarray) -> None:
    """``out[:] = exp(clip(x, -708, 708))`` to about one ulp, vectorised (``bits``: int64 scratch
    of the same length).

    ``x = k ln 2 + r`` (Cody-Waite, two-part ``ln 2``), ``|r| <= ln(2)/2``; ``exp(r)`` by its
    Taylor series to ``r^13`` (truncation below ``5e-18`` relative); ``2^k`` built in the
    exponent bits of a double (``k`` is within the normal range after the clip).
    """
    scale = bits.view(np.float64)
    for i in range(x.shape[0]):
        xx = min(max(x[i], -EXP_LIMIT), EXP_LIMIT)
        k = math.floor(xx * _LOG2E + 0.5)
        r = (xx - k * _LN2_HI) - k * _LN2_LO
        p = 1.0 / 6227020800.0
        p = 1.0 / 479001600.0 + r * p
        p = 1.0 / 39916800.0 + r * p
        p = 1.0 / 3628800.0 + r * p
        p = 1.0 / 362880.0 + r * p
        p = 1.0 / 40320.0 + r * p
        p = 1.0 / 5040.0 + r * p
        p = 1.0 / 720.0 + r * p
        p = 1.0 / 120.0 + r * p
        p = 1.0 / 24.0 + r * p
        p = 1.0 / 6.0 + r * p
        p = 0.5 + r * p
        p = 1.0 + r * p
        out[i] = 1.0 + r * p
        bits[i] = (np.int64(k) + 1023) << 52
    for i in range(x.shape[0]):
        out[i] = out[i] * scale[i]
