"""The camera's counter-based draws: the NumPy and the Numba forms give the same bits, and the
draws are uniform, normal and independent across streams, trials, evaluations and pairs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from scipy import stats

from circform.fast import camera_draws as cd
from circform.fast.trig import EXACT_MATH, FASTMATH
from circform.graphs import complete
from circform.sensing.camera import CameraSensor
from circform.sensing.camera_model import CameraModel
from circform.sim import random_initial_states

KEYS = cd.stream_keys(np.random.default_rng(2024).spawn(len(cd.STREAMS)))
SHAPE = (200, 6, 9)  # trials, observers, targets


def _kernel(flags):
    """The lanes functions called from a kernel with ``flags`` (their own flags must win)."""

    def fill(key, evaluation, batch, observers, targets, m, u, z0, z1, ints):
        lane_b = np.arange(batch)
        base = np.empty(batch, dtype=np.uint64)
        cd.bases_lanes(key, evaluation, lane_b, base)
        a, b, c = np.empty(batch), np.empty(batch), np.empty(batch)
        k = np.empty(batch, dtype=np.int64)
        mm = np.full(batch, m, dtype=np.int64)
        for i in range(observers):
            for j in range(targets):
                cd.uniform_lanes(base, i, j, 2, a)
                cd.normal_lanes(base, i, j, b, c)
                cd.below_lanes(base, i, j, 3, mm, k)
                u[:, i, j] = a
                z0[:, i, j] = b
                z1[:, i, j] = c
                ints[:, i, j] = k

    return njit(fastmath=flags, error_model="numpy")(fill)


@pytest.mark.parametrize("flags", [False, EXACT_MATH, FASTMATH], ids=["plain", "exact", "fast"])
def test_numba_lanes_equal_numpy_arrays_to_the_bit(flags):
    u, z0, z1 = np.empty(SHAPE), np.empty(SHAPE), np.empty(SHAPE)
    ints = np.empty(SHAPE, dtype=np.int64)
    for evaluation in (0, 7, 2**31 + 5):
        _kernel(flags)(KEYS[1], evaluation, *SHAPE, 3, u, z0, z1, ints)
        want0, want1 = cd.normals(KEYS[1], evaluation, SHAPE)
        np.testing.assert_array_equal(u, cd.uniforms(KEYS[1], evaluation, SHAPE, 2))
        np.testing.assert_array_equal(z0, want0)
        np.testing.assert_array_equal(z1, want1)
        np.testing.assert_array_equal(ints, cd.integers_below(KEYS[1], evaluation, SHAPE, 3, 3))


def _image_kernel(flags):
    """The one-image functions called from a kernel with ``flags`` (their own flags must win)."""

    def fill(key, evaluation, batch, u, z0, z1):
        base = np.empty(batch, dtype=np.uint64)
        cd.bases_lanes(key, evaluation, np.arange(batch), base)
        cd.uniform_image(base, 2, u)
        cd.normal_image(base, z0, z1)

    return njit(fastmath=flags, error_model="numpy")(fill)


@pytest.mark.parametrize("flags", [False, EXACT_MATH, FASTMATH], ids=["plain", "exact", "fast"])
def test_image_kernels_equal_numpy_arrays_to_the_bit(flags):
    """``(N, D, L)`` images: every pair ``j != i`` is the NumPy draw; the diagonal untouched."""
    b, n, d = SHAPE
    u, z0, z1 = (np.full((n, d, b), np.nan) for _ in range(3))
    for evaluation in (0, 7, 2**31 + 5):
        _image_kernel(flags)(KEYS[1], evaluation, b, u, z0, z1)
        want = (cd.uniforms(KEYS[1], evaluation, SHAPE, 2), *cd.normals(KEYS[1], evaluation, SHAPE))
        off = ~np.eye(n, d, dtype=bool)
        for got, w in zip((u, z0, z1), want, strict=True):
            np.testing.assert_array_equal(got.transpose(2, 0, 1)[:, off], w[:, off])
            assert np.isnan(got[~off]).all()


def test_log_and_turn_trig_within_their_truncation_bounds_of_libm():
    """``ln``: the atanh series' truncation ``s^14 / 15 < 1.3e-12`` relative (``|s| <= 0.1716``);
    ``sin``/``cos`` of a turn: degree 11 and 12 on ``[-pi/4, pi/4]``, truncation below ``7e-12``."""
    rng = np.random.default_rng(1)
    u = np.concatenate([rng.random(100_000), [1.0, 2.0**-52, 0.5, 0.75, math.sqrt(0.5)]])
    u = u[u > 0]
    got = cd.log_unit(u)
    want = np.log(u)
    assert np.max(np.abs(got - want) / np.abs(np.where(want == 0, 1.0, want))) <= 1.5e-12
    assert got[-5] == 0.0
    t = rng.random(100_000)
    s, c = cd.sincos_turn(t)
    assert np.max(np.abs(s - np.sin(2 * np.pi * t))) <= 1e-11
    assert np.max(np.abs(c - np.cos(2 * np.pi * t))) <= 1e-11
    quarter = cd.sincos_turn(np.array([0.0, 0.25, 0.5, 0.75]))
    np.testing.assert_allclose(quarter[0], [0, 1, 0, -1], atol=1e-16)
    np.testing.assert_allclose(quarter[1], [1, 0, -1, 0], atol=1e-16)


def test_uniforms_are_uniform_and_integers_unbiased():
    u = cd.uniforms(KEYS[0], 3, (2000, 10, 10)).ravel()  # 2e5 draws
    assert 0.0 <= u.min() and u.max() < 1.0
    assert stats.kstest(u, "uniform").pvalue > 1e-3
    counts = np.histogram(u, bins=64, range=(0, 1))[0]
    assert stats.chisquare(counts).pvalue > 1e-3
    ints = cd.integers_below(KEYS[4], 3, (2000, 10, 10), 1, 7).ravel()
    assert set(np.unique(ints)) == set(range(7))
    assert stats.chisquare(np.bincount(ints, minlength=7)).pvalue > 1e-3


def test_normals_are_standard_normal_and_the_pair_independent():
    z0, z1 = cd.normals(KEYS[1], 11, (2000, 10, 10))
    for z in (z0.ravel(), z1.ravel()):
        assert abs(z.mean()) < 4.0 / math.sqrt(z.size)
        assert abs(z.var() - 1.0) < 4.0 * math.sqrt(2.0 / z.size)
        assert stats.kstest(z, "norm").pvalue > 1e-3
        assert abs(stats.kurtosis(z)) < 0.05
        assert np.mean(np.abs(z) > 3.0) == pytest.approx(2 * stats.norm.sf(3.0), rel=0.15)
    assert abs(np.corrcoef(z0.ravel(), z1.ravel())[0, 1]) < 4.0 / math.sqrt(z0.size)
    assert abs(np.corrcoef(z0.ravel() ** 2, z1.ravel() ** 2)[0, 1]) < 4.0 / math.sqrt(z0.size)


def test_independent_across_streams_trials_evaluations_and_pairs():
    shape = (4000, 5, 5)
    limit = 4.0 / math.sqrt(np.prod(shape))
    a = cd.uniforms(KEYS[0], 5, shape)
    others = {
        "stream": cd.uniforms(KEYS[2], 5, shape),
        "evaluation": cd.uniforms(KEYS[0], 6, shape),
        "slot": cd.uniforms(KEYS[0], 5, shape, 1),
        "trial": np.roll(a, 1, axis=0),
        "observer": np.roll(a, 1, axis=1),
        "target": np.roll(a, 1, axis=2),
    }
    for name, b in others.items():
        r = np.corrcoef(a.ravel(), b.ravel())[0, 1]
        assert abs(r) < limit, (name, r)
    # a trial's draws do not depend on how many trials share the batch
    np.testing.assert_array_equal(cd.uniforms(KEYS[0], 5, (7, 5, 5)), a[:7])


def test_capped_poisson_has_the_capped_distribution():
    rate, cap = 0.8, 2
    u = cd.uniforms(KEYS[3], 0, (20_000, 5, 1))[..., 0].ravel()
    count = cd.capped_poisson(u, cd.poisson_thresholds(rate, cap))
    want = [stats.poisson.pmf(0, rate), stats.poisson.pmf(1, rate), stats.poisson.sf(1, rate)]
    got = np.bincount(count, minlength=3) / count.size
    np.testing.assert_allclose(got, want, atol=4 * math.sqrt(0.25 / count.size))


def test_same_seed_same_keys_and_the_sensor_draws_per_evaluation():
    x = random_initial_states(np.random.default_rng(0), 3, 5, arena=3.0)
    cam = CameraModel(fov_deg=360.0, lens="omni", noise_deg=1.0)

    def images(seed, count=3):
        sensor = CameraSensor(cam)
        sensor.reset(x, complete(5), np.random.default_rng(seed), with_range=False)
        return sensor.draw_keys(), [sensor.measure(0.0, x).bearing for _ in range(count)]

    keys, first = images(4)
    again_keys, again = images(4)
    other_keys, other = images(5)
    np.testing.assert_array_equal(keys, again_keys)
    assert len(set(keys.tolist())) == len(cd.STREAMS)
    assert not np.any(np.isin(keys, other_keys))
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first[0], first[1])  # a new image, new noise on the same state
    assert not np.array_equal(first[0], other[0])


def test_out_of_range_counters_are_refused():
    with pytest.raises(ValueError, match="evaluation"):
        cd.uniforms(KEYS[0], 2**32, (1, 2, 2))
    with pytest.raises(ValueError, match="slot"):
        cd.uniforms(KEYS[0], 0, (1, 2, 2), 16)
