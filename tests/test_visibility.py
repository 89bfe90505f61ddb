"""Field of view and range: hand-made configurations with known, directed visibility."""

from __future__ import annotations

import math

import numpy as np
import pytest

from circform.errors import ConfigError
from circform.graphs import complete, from_edges
from circform.sensing import BearingSensor, relative_geometry
from circform.sensing.visibility import BOUNDARY_TOL, dropout_mask, visible_mask

# robot 0 at the origin heading along +x; the others around it at known bearings and ranges
STAR = np.array(
    [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, math.pi],  # bearing 0, range 1
        [1.0, 1.0, 0.0],  # bearing +45 deg, range sqrt 2
        [0.0, 1.0, 0.0],  # bearing +90 deg, range 1
        [-1.0, 0.0, 0.0],  # bearing 180 deg, range 1
        [0.0, -2.0, 0.0],  # bearing -90 deg, range 2
        [1.0, -1.0, 0.0],  # bearing -45 deg, range sqrt 2
    ]
)


def seen_by_robot0(fov_deg: float, max_range_m: float = math.inf, state=STAR) -> set[int]:
    graph = complete(len(state))
    sensor = BearingSensor(fov_deg=fov_deg, max_range_m=max_range_m)
    sensor.reset(state[None], graph, np.random.default_rng(0), with_range=True)
    meas = sensor.measure(0.0, state[None])
    table = graph.neighbor_table()
    return set(table[0][meas.valid[0, 0]].tolist())


@pytest.mark.parametrize(
    ("fov", "expected"),
    [
        (360.0, {1, 2, 3, 4, 5, 6}),
        (90.0, {1, 2, 6}),  # +-45 deg: robots 2 and 6 lie exactly on the boundary
        (180.0, {1, 2, 3, 5, 6}),  # +-90 deg: robots 3 and 5 on the boundary, 4 behind
        (60.0, {1}),
        (300.0, {1, 2, 3, 5, 6}),  # +-150: the robot straight behind stays hidden
    ],
)
def test_field_of_view_sets_including_boundary(fov, expected):
    assert seen_by_robot0(fov) == expected


@pytest.mark.parametrize(
    ("max_range", "expected"),
    [
        (1.0, {1, 3, 4}),  # exactly at 1 m: on the boundary, seen
        (1.5, {1, 2, 3, 4, 6}),
        (0.999, set()),
        (2.0, {1, 2, 3, 4, 5, 6}),
    ],
)
def test_range_sets_including_boundary(max_range, expected):
    assert seen_by_robot0(360.0, max_range) == expected


def test_fov_and_range_combine():
    assert seen_by_robot0(90.0, 1.0) == {1}
    assert seen_by_robot0(180.0, 1.5) == {1, 2, 3, 6}


def test_boundary_holds_for_any_heading():
    """Rotate the whole scene: the boundary robots stay visible, a hair beyond does not."""
    for angle in np.linspace(-math.pi, math.pi, 13):
        c, s = math.cos(angle), math.sin(angle)
        rotated = STAR.copy()
        rotated[:, 0] = c * STAR[:, 0] - s * STAR[:, 1] + 0.3
        rotated[:, 1] = s * STAR[:, 0] + c * STAR[:, 1] - 0.7
        rotated[:, 2] = STAR[:, 2] + angle
        assert seen_by_robot0(90.0, state=rotated) == {1, 2, 6}
        assert seen_by_robot0(90.0 - 1e-6, state=rotated) == {1}


def test_visibility_is_directed():
    """Robot 0 sees robot 1 ahead of it; robot 1 faces away and does not see robot 0."""
    state = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])[None]
    graph = complete(2)
    sensor = BearingSensor(fov_deg=120.0)
    sensor.reset(state, graph, np.random.default_rng(0), with_range=False)
    meas = sensor.measure(0.0, state)
    assert meas.valid[0, :, 0].tolist() == [True, False]
    assert meas.n_visible[0].tolist() == [1, 0]
    assert meas.bearing[0, 1, 0] == 0.0  # invalid slots hold 0


def test_padding_slots_stay_invalid_and_ranges_inf():
    graph = from_edges(3, [(0, 1), (0, 2)], directed=True)  # robots 1, 2 see nobody
    state = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])[None]
    sensor = BearingSensor(fov_deg=180.0)
    sensor.reset(state, graph, np.random.default_rng(0), with_range=True)
    meas = sensor.measure(0.0, state)
    table = graph.neighbor_table()
    assert not meas.valid[0][table < 0].any()
    assert np.all(np.isinf(meas.range[~meas.valid]))
    assert meas.n_visible[0].tolist() == [1, 0, 0]


def test_visible_mask_matches_formula_on_random_states():
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(-2, 2, (4, 9, 2)), rng.uniform(-3, 3, (4, 9, 1))], axis=-1)
    table = complete(9).neighbor_table()
    bearing, dist, valid, _ = relative_geometry(x, table)
    mask = visible_mask(bearing, dist, valid, fov_deg=140.0, max_range_m=1.7)
    expected = (np.abs(bearing) <= math.radians(70.0) + BOUNDARY_TOL) & (dist <= 1.7)
    np.testing.assert_array_equal(mask, expected & valid)
    assert 0 < mask.sum() < mask.size


def test_dropout_rate_and_zero_dropout_draws_nothing():
    rng = np.random.default_rng(11)
    kept = dropout_mask(rng, (200, 50), 0.3)
    # binomial: 10000 slots, sd of the kept fraction ~0.0046
    assert abs(kept.mean() - 0.7) < 0.02
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    assert dropout_mask(rng_a, (3, 3), 0.0).all()
    assert rng_a.random() == rng_b.random()


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"fov_deg": 0.0}, "sensing.fov_deg"),
        ({"fov_deg": 400.0}, "sensing.fov_deg"),
        ({"max_range_m": -1.0}, "sensing.max_range_m"),
        ({"dropout": 1.0}, "sensing.dropout"),
        ({"noise_deg": -2.0}, "sensing.noise_deg"),
        ({"noise_deg": float("nan")}, "sensing.noise_deg"),
    ],
)
def test_bad_parameters_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        BearingSensor(**kwargs)
