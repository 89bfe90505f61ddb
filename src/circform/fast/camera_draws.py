"""Counter-based random draws of the camera model, one definition for NumPy and for Numba.

Every random number of :class:`~circform.sensing.camera.CameraSensor` is a pure function of
``(key of the stream, evaluation e, trial b, observer i, target j, slot)``, so the reference
(NumPy, whole arrays) and the compiled kernels (Numba, trials in SIMD lanes, chunks in parallel)
compute the same numbers, in any order, without drawing them in sequence::

    base(s, e, b)        = mix64(key_s ^ mix64((e * 2^32 + b + 1) * G))     per stream, trial
    bits(s, e, b, i, j, k) = mix64(base(s, e, b) + mix64((w + 1) * G)),
                           w = (i * 2^12 + j) * 2^4 + k                     per draw

with ``G = 0x9E3779B97F4A7C15`` and ``mix64`` SplitMix64's finaliser (Stafford's Mix13), all
arithmetic modulo ``2^64``: for one ``(stream, evaluation, trial)`` the draws are SplitMix64
outputs, and different trials and evaluations start from hashed, unrelated points. The keys
``key_s`` are 64 bits drawn from the sensor's child generators (spawned from the run's seed), so
the same seed gives the same run and the streams are independent of each other.
Limits: ``e < 2^32``, ``b < 2^32``, ``i, j < 2^12``, ``k < 2^4``.

From the bits (every operation exact or one IEEE rounding, the same in both forms):

- uniform on ``[0, 1)``: the top 52 bits as the mantissa of a double in ``[1, 2)``, minus 1;
- a pair of independent standard normals by Box-Muller from two slots ``k, k + 1``:
  ``r = sqrt(-2 ln u1)`` with ``u1`` in ``(0, 1]`` (at most 8.5 sigma) and the angle ``2 pi u2``;
  ``ln`` and ``sin``/``cos`` are polynomials written here (``ln``: exponent from the bits, an
  ``atanh`` series to ``s^13`` on ``[sqrt(1/2), sqrt(2))``, relative error below ``1.5e-12``;
  ``sin``/``cos``: exact reduction by quarter turns, Taylor series of degree 11 and 12 on
  ``[-pi/4, pi/4]``, error below ``1e-11``); ``sqrt`` is IEEE in both. So a deviate is within
  ``1e-11`` (relative, and absolute in sigma) of the exact Box-Muller value of its bits: far below
  anything a noise model resolves, and a third cheaper than polynomials to a few ulp. (Before
  2026-12-15 the series went to ``s^25`` and degree 17/18, a few ulp: a deviate then and now
  differs by at most ``1e-11``, so a noisy run then and now differs at round-off level, which a
  closed loop may grow; figures measured before use the earlier draws.)
- an integer uniform on ``0 .. m - 1``: ``((bits >> 32) * m) >> 32`` (bias below ``m / 2^32``).

The functions below are written once: NumPy runs them on arrays, Numba compiles the same source
(``register_jitable``) without fast-math flags (no FMA contraction, no reassociation), so the
bits agree (tested in ``tests/test_camera_draws.py``, along with uniformity, normality and
independence across streams, trials and evaluations). The ``*_lanes`` kernels fill one value per
SIMD lane for the compiled camera loop.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic, overload, register_jitable

from circform.fast.trig import double_from_bits

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_ONE = np.uint64(1)
_S4, _S12, _S27, _S30, _S31, _S32, _S52 = (np.uint64(k) for k in (4, 12, 27, 30, 31, 32, 52))
_ONE_BITS = np.uint64(0x3FF0000000000000)
_MANTISSA = np.uint64(0x000FFFFFFFFFFFFF)
_MAGIC_BITS = np.uint64(0x4330000000000000)  # the double 2^52
_MAGIC_BIAS = 4503599627370496.0 + 1023.0
_SQRT2 = math.sqrt(2.0)
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_TWO_PI = 2.0 * math.pi
MAX_TARGETS = 1 << 12
MAX_SLOTS = 1 << 4

STREAMS = ("detection", "pixel", "width", "false", "marker")
"""The camera's streams, in the order of the sensor's child generators: ``detection`` (slot 0:
the detection uniform), ``pixel`` (slots 0, 1: one Box-Muller pair, the centroid noise and the
extra bearing noise), ``width`` (slots 0, 1: Box-Muller, the blob width noise), ``false`` (target
0 slot 0: the count; false detection ``f`` slots 1, 2: its pixel and its width), ``marker``
(detection ``d`` slot 0: misread or not, slot 1: which other code)."""
DETECTION, PIXEL, WIDTH, FALSE, MARKER = range(len(STREAMS))
FALSE_WIDTH_SPAN_PX = 10.0
"""A false detection's blob width is uniform on ``[detect_half_px, detect_half_px + 10)`` px."""
DRAW_OPTS = {"cache": True, "fastmath": False, "error_model": "numpy", "forceinline": True}
"""No fast-math flags (the bits of NumPy's), and inlined into every calling kernel by LLVM (no
call across compiled libraries: the same bits whatever Numba's cache holds,
``tests/test_cache_bits.py``)."""


# -- the two leaf operations whose spelling differs between NumPy and Numba -------------------
def as_double(bits):
    """The doubles whose IEEE bits are the uint64 ``bits``."""
    return np.asarray(bits, dtype=np.uint64).view(np.float64)


def as_bits(x):
    """The uint64 IEEE bits of the doubles ``x``."""
    return np.asarray(x, dtype=np.float64).view(np.uint64)


def select(cond, a, b):
    """``a`` where ``cond``, else ``b``."""
    return np.where(cond, a, b)


@intrinsic
def _bitcast_bits(typingctx, x):
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.uint64(types.float64), codegen


def ieee_sqrt(x):
    """The correctly rounded square root (NumPy's; in Numba LLVM's ``sqrt``, not libm's)."""
    return np.sqrt(x)


@intrinsic
def _llvm_sqrt(typingctx, x):
    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.DoubleType(), [ir.DoubleType()])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.sqrt.f64")
        return builder.call(fn, args)

    return types.float64(types.float64), codegen


@intrinsic
def wide_vectors(typingctx):
    """Mark the enclosing compiled function for 512-bit vectors (LLVM's ``prefer-vector-width``
    and ``min-legal-vector-width``, which Numba does not set): on a CPU with AVX-512, LLVM
    otherwise vectorises at 256 bits, and its loops of lanes run at half the width. Vector width
    does not change a result here (element-wise IEEE operations, no reassociation), so the bits
    are the same on any CPU. Call it first in every kernel whose loops should be wide, the
    kernels that inline it included (an inlined 512-bit loop in a function without the mark is
    split into two 256-bit halves)."""

    def codegen(context, builder, signature, args):
        attributes = builder.function.attributes
        set.add(attributes, '"prefer-vector-width"="512"')  # llvmlite has no string attributes
        set.add(attributes, '"min-legal-vector-width"="512"')
        return context.get_dummy_value()

    return types.none(), codegen


@overload(ieee_sqrt, inline="always")
def _ieee_sqrt_scalar(x):
    return lambda x: _llvm_sqrt(x)


@overload(as_double, inline="always")
def _as_double_scalar(bits):
    return lambda bits: double_from_bits(bits)


@overload(as_bits, inline="always")
def _as_bits_scalar(x):
    return lambda x: _bitcast_bits(x)


@overload(select)
def _select_scalar(cond, a, b):
    return lambda cond, a, b: a if cond else b


# -- the generator, written once ---------------------------------------------------------------
@register_jitable(inline="always")
def mix64(z):
    """SplitMix64's finaliser (a bijection of 64-bit words)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@register_jitable(inline="always")
def trial_base(key, evaluation, trial):
    """``base(s, e, b)`` of the module docstring (uint64 arguments)."""
    return mix64(key ^ mix64(((evaluation << _S32) + trial + _ONE) * GOLDEN))


@register_jitable(inline="always")
def word_offset(word):
    """``mix64((w + 1) G)``: the hashed offset of draw word ``w``."""
    return mix64((word + _ONE) * GOLDEN)


@register_jitable(inline="always")
def draw_word(observer, target, slot):
    """``w = (i * 2^12 + j) * 2^4 + k`` (uint64 arguments)."""
    return (((observer << _S12) + target) << _S4) + slot


@register_jitable(inline="always")
def unit(bits):
    """Uniform on ``[0, 1)`` from 64 random bits (52 of them)."""
    return as_double((bits >> _S12) | _ONE_BITS) - 1.0


@register_jitable(inline="always")
def unit_open(bits):
    """Uniform on ``(0, 1]`` from 64 random bits (52 of them)."""
    return 2.0 - as_double((bits >> _S12) | _ONE_BITS)


@register_jitable(inline="always")
def below(bits, m):
    """Integer uniform on ``0 .. m - 1`` (uint64 ``m < 2^32``), ``((bits >> 32) m) >> 32``."""
    return ((bits >> _S32) * m) >> _S32


@register_jitable(inline="always")
def log_unit(u):
    """``ln(u)`` for positive normal doubles ``u`` (here ``u`` in ``(0, 1]``), relative error below
    ``1.5e-12``: ``u = 2^e m``, ``m`` in ``[sqrt(1/2), sqrt(2))``, ``ln m = 2 atanh(s)``,
    ``s = (m - 1)/(m + 1)``, ``|s| <= 0.1716``, by the series to ``s^13`` (truncation below
    ``s^14 / 15 < 1.3e-12`` relative); a normal deviate needs no more (module docstring)."""
    bits = as_bits(u)
    ex = as_double((bits >> _S52) | _MAGIC_BITS) - _MAGIC_BIAS
    m = as_double((bits & _MANTISSA) | _ONE_BITS)
    big = m > _SQRT2
    m = select(big, 0.5 * m, m)
    ex = select(big, ex + 1.0, ex)
    s = (m - 1.0) / (m + 1.0)
    z = s * s
    p = 1.0 / 13.0
    p = 1.0 / 11.0 + z * p
    p = 1.0 / 9.0 + z * p
    p = 1.0 / 7.0 + z * p
    p = 1.0 / 5.0 + z * p
    p = 1.0 / 3.0 + z * p
    log_m = 2.0 * s + 2.0 * s * (z * p)
    return ex * _LN2_HI + (ex * _LN2_LO + log_m)


@register_jitable(inline="always")
def turn_sincos(r):
    """``(sin(r), cos(r))`` for ``|r| <= pi/4`` by Taylor polynomials of degree 11 and 12
    (truncation below ``7e-12`` and ``4e-13``; the kernels' ``taylor_sincos`` keeps 17 and 18)."""
    z = r * r
    sp = 1.0 / 362880.0 - z * (1.0 / 39916800.0)
    sp = 1.0 / 5040.0 - z * sp
    sp = 1.0 / 120.0 - z * sp
    sp = 1.0 / 6.0 - z * sp
    cp = 1.0 / 3628800.0 - z * (1.0 / 479001600.0)
    cp = 1.0 / 40320.0 - z * cp
    cp = 1.0 / 720.0 - z * cp
    cp = 1.0 / 24.0 - z * cp
    return r - r * z * sp, 1.0 - 0.5 * z + z * z * cp


@register_jitable(inline="always")
def sincos_turn(t):
    """``(sin(2 pi t), cos(2 pi t))`` for ``t`` in ``[0, 1)`` (exact quarter-turn reduction, then
    :func:`turn_sincos`: absolute error below ``1e-11``)."""
    k = np.floor(4.0 * t + 0.5)
    r = (t - 0.25 * k) * _TWO_PI
    sin_r, cos_r = turn_sincos(r)
    swap = (k == 1.0) | (k == 3.0)
    s = select(swap, cos_r, sin_r)
    c = select(swap, sin_r, cos_r)
    s = select((k == 2.0) | (k == 3.0), -s, s)
    c = select((k == 1.0) | (k == 2.0), -c, c)
    return s, c


@register_jitable(inline="always")
def normal_pair(bits0, bits1):
    """Two independent standard normals (Box-Muller) from two words of random bits."""
    r = ieee_sqrt(-2.0 * log_unit(unit_open(bits0)))
    s, c = sincos_turn(unit(bits1))
    return r * c, r * s


# -- NumPy form: whole arrays for the reference ------------------------------------------------
def stream_keys(rngs) -> np.ndarray:
    """``(S,)`` uint64 keys, one 64-bit draw from each of the sensor's child generators."""
    return np.array([g.integers(0, 2**64, dtype=np.uint64) for g in rngs], dtype=np.uint64)


def bits_array(key, evaluation: int, batch: int, observers: int, targets: int, slot: int):
    """``bits(s, e, b, i, j, slot)`` as a ``(batch, observers, targets)`` uint64 array."""
    if not (0 <= evaluation < 2**32 and batch <= 2**32):
        raise ValueError(f"camera draws: evaluation {evaluation}, batch {batch} beyond 2^32")
    if targets > MAX_TARGETS or observers > MAX_TARGETS or not 0 <= slot < MAX_SLOTS:
        raise ValueError(f"camera draws: {observers} x {targets} x slot {slot} beyond 2^12, 2^4")
    base = trial_base(
        np.full(batch, key, dtype=np.uint64),
        np.full(batch, evaluation, dtype=np.uint64),
        np.arange(batch, dtype=np.uint64),
    )
    i = np.arange(observers, dtype=np.uint64)[:, None]
    j = np.arange(targets, dtype=np.uint64)[None, :]
    offset = word_offset(draw_word(i, j, np.full_like(j, slot)))
    return mix64(base[:, None, None] + offset[None])


def uniforms(key, evaluation: int, shape: tuple[int, int, int], slot: int = 0) -> np.ndarray:
    """Uniforms on ``[0, 1)``, ``(B, N, D)`` (trial, observer, target) at ``slot``."""
    return unit(bits_array(key, evaluation, *shape, slot))


def normals(key, evaluation: int, shape: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The Box-Muller pair from slots 0 and 1, two ``(B, N, D)`` standard normal arrays."""
    first, second = (bits_array(key, evaluation, *shape, slot) for slot in (0, 1))
    return normal_pair(first, second)


def integers_below(key, evaluation: int, shape: tuple[int, int, int], slot: int, m) -> np.ndarray:
    """Integers uniform on ``0 .. m - 1`` (``m`` broadcastable to ``shape``), int64."""
    m = np.asarray(m, dtype=np.uint64)
    return below(bits_array(key, evaluation, *shape, slot), m).astype(np.int64)


def poisson_thresholds(rate: float, cap: int) -> np.ndarray:
    """``P(X <= k)``, ``k = 0 .. cap - 1``, of ``X ~ Poisson(rate)``: ``min(X, cap)`` is the
    number of thresholds a uniform reaches (:func:`capped_poisson`)."""
    out = np.empty(cap)
    term = math.exp(-rate)
    total = 0.0
    for k in range(cap):
        total += term
        out[k] = total
        term *= rate / (k + 1)
    return out


def capped_poisson(u: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """``min(Poisson, cap)`` by inversion: how many thresholds ``u`` reaches (int64)."""
    return (u[..., None] >= thresholds).sum(axis=-1)


# -- Numba form: one value per SIMD lane, for the compiled camera loop -------------------------
@njit(**DRAW_OPTS)
def bases_lanes(key, evaluation, lane_b, out):
    """``out[lane] = base(s, e, lane_b[lane])`` (``key`` uint64, ``evaluation`` int)."""
    wide_vectors()
    e = np.uint64(evaluation)
    for lane in range(out.shape[0]):
        out[lane] = trial_base(key, e, np.uint64(lane_b[lane]))


@njit(**DRAW_OPTS)
def uniform_lanes(base, observer, target, slot, out):
    """``out[lane]`` uniform on ``[0, 1)`` of draw ``(observer, target, slot)``."""
    wide_vectors()
    offset = word_offset(draw_word(np.uint64(observer), np.uint64(target), np.uint64(slot)))
    for lane in range(out.shape[0]):
        out[lane] = unit(mix64(base[lane] + offset))


@njit(**DRAW_OPTS)
def normal_lanes(base, observer, target, z0, z1):
    """``z0[lane], z1[lane]``: the Box-Muller pair of slots 0, 1 of ``(observer, target)``."""
    wide_vectors()
    i, j = np.uint64(observer), np.uint64(target)
    off0 = word_offset(draw_word(i, j, np.uint64(0)))
    off1 = word_offset(draw_word(i, j, np.uint64(1)))
    for lane in range(z0.shape[0]):
        a, b = normal_pair(mix64(base[lane] + off0), mix64(base[lane] + off1))
        z0[lane] = a
        z1[lane] = b


@njit(**DRAW_OPTS)
def below_lanes(base, observer, target, slot, m, out):
    """``out[lane]``: integer uniform on ``0 .. m[lane] - 1``, draw ``(observer, target, slot)``."""
    wide_vectors()
    offset = word_offset(draw_word(np.uint64(observer), np.uint64(target), np.uint64(slot)))
    for lane in range(out.shape[0]):
        out[lane] = np.int64(below(mix64(base[lane] + offset), np.uint64(m[lane])))


# -- Numba form, one image: every (observer, target) pair of an evaluation in one call ---------
@njit(**DRAW_OPTS)
def uniform_image(base, slot, out):
    """``out[i, j, lane]`` uniform on ``[0, 1)`` of draw ``(i, j, slot)`` for every observer ``i``
    and target ``j != i`` of one image (``out (N, D, L)``, ``base (L,)`` of the stream)."""
    wide_vectors()
    observers, targets, lanes = out.shape
    for i in range(observers):
        for j in range(targets):
            if j == i:
                continue
            offset = word_offset(draw_word(np.uint64(i), np.uint64(j), np.uint64(slot)))
            for lane in range(lanes):
                out[i, j, lane] = unit(mix64(base[lane] + offset))


@njit(**DRAW_OPTS)
def normal_image(base, z0, z1):
    """``z0[i, j, lane], z1[i, j, lane]``: the Box-Muller pair of slots 0, 1 of ``(i, j)`` for
    every observer ``i`` and target ``j != i`` of one image (``(N, D, L)``, ``base (L,)``)."""
    wide_vectors()
    observers, targets, lanes = z0.shape
    for i in range(observers):
        for j in range(targets):
            if j == i:
                continue
            ii, jj = np.uint64(i), np.uint64(j)
            off0 = word_offset(draw_word(ii, jj, np.uint64(0)))
            off1 = word_offset(draw_word(ii, jj, np.uint64(1)))
            for lane in range(lanes):
                a, b = normal_pair(mix64(base[lane] + off0), mix64(base[lane] + off1))
                z0[i, j, lane] = a
                z1[i, j, lane] = b
