"""What each robot saw is recorded where sensing is limited (Trajectory.seen), equals the sensor's
own mask, survives save/load and trial(), and the animation draws it; ideal runs record nothing
on both paths (fast == reference)."""

from __future__ import annotations

import numpy as np
import pytest

import circform as cf
from circform.sensing import BearingSensor, IdealSensor
from circform.sensing.base import relative_geometry
from circform.sensing.visibility import visible_mask
from circform.sim.reference import records_visibility
from circform.trajectory import Trajectory


def _run(sensor, *, backend="numpy", batch=2, t_final=30.0):
    x0 = cf.random_initial_states(np.random.default_rng(3), batch, 5, arena=3.0, min_separation=0.4)
    return cf.simulate(
        x0, graph=cf.complete(5), law=cf.BearingOnlyLaw(omega0=0.2, kappa=0.08), v=0.2, dt=0.1,
        t_final=t_final, integrator="sampled", omega_max=1.5, sensor=sensor, backend=backend,
    )  # fmt: skip


def test_limited_view_records_exactly_what_the_sensor_saw():
    traj = _run(BearingSensor(fov_deg=120.0, max_range_m=2.0))
    assert traj.seen is not None and traj.seen.dtype == np.uint8
    assert traj.seen.shape == (2, len(traj.t), 5, 1)  # 4 slots packed in one byte
    for b in range(2):
        mask, table = traj.visibility(b)
        assert mask.shape == (len(traj.t), 5, 4) and table.shape == (5, 4)
        # the sensor is stateless here: its mask is a function of the recorded state
        bearing, dist, valid, _ = relative_geometry(traj.x[b], table)
        expected = visible_mask(bearing, dist, valid, fov_deg=120.0, max_range_m=2.0)
        np.testing.assert_array_equal(mask, expected)
        np.testing.assert_array_equal(mask.sum(axis=-1), traj.n_visible[b])
    # limited view: some neighbours are out of sight at some samples, others in sight
    assert 0 < traj.visibility(0)[0].mean() < 1


def test_dropouts_are_recorded_as_drawn(tmp_path):
    traj = _run(BearingSensor(dropout=0.3), batch=1, t_final=10.0)
    mask, _ = traj.visibility(0)
    np.testing.assert_array_equal(mask.sum(axis=-1), traj.n_visible[0])
    assert 0.6 < mask.mean() < 0.8  # 30 % of the measurements lost
    saved = Trajectory.load(traj.save(tmp_path / "t.npz"))
    assert saved.equals(traj)
    np.testing.assert_array_equal(saved.visibility(0)[0], mask)


def test_trial_slices_the_record():
    traj = _run(BearingSensor(fov_deg=90.0), batch=3, t_final=5.0)
    one = traj.trial(2)
    np.testing.assert_array_equal(one.visibility(0)[0], traj.visibility(2)[0])


def test_ideal_sensing_records_nothing_on_either_path():
    assert not records_visibility(IdealSensor())
    assert records_visibility(BearingSensor())
    ref = _run(None, backend="numpy", t_final=5.0)
    fast = _run(None, backend="auto", t_final=5.0)
    assert ref.seen is None and fast.seen is None
    assert ref.visibility() == (None, None)
    np.testing.assert_allclose(ref.x, fast.x, rtol=0, atol=1e-12)  # round-off, as fast_path


def test_animation_draws_the_recorded_visibility_graph():
    pytest.importorskip("matplotlib")
    from circform.viz.animation import FrameRenderer, visibility_of
    from circform.viz.run_view import view_of

    traj = _run(BearingSensor(fov_deg=60.0), batch=1, t_final=10.0)
    visible, neighbors = visibility_of(traj, 0)
    assert visible is not None
    view = view_of(traj)
    renderer = FrameRenderer(view, size=(320, 240), visible=visible, neighbors=neighbors)
    k = 50
    segments, _ = renderer._edge_segments(float(traj.t[k]), view.x[k])
    assert len(segments) == int(visible[k].sum())  # one half-edge per neighbour seen
    i, slot = np.nonzero(visible[k])
    j = neighbors[i, slot]
    midpoints = 0.5 * (view.x[k, i, :2] + view.x[k, j, :2])
    np.testing.assert_allclose(segments[:, 1], midpoints)
    renderer.close()
