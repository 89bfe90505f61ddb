"""The identity-error record ``Trajectory.mislabeled``: which seen neighbour slots held another
robot's detection, recorded alike by the reference camera and the compiled kernel.

Closed forms (every read wrong, none wrong, a false detection only), the record's absence where
no identity can be wrong (identified, anonymous, the ideal sensor), the delay wrapper, the file
schema, ``summary.json``'s fractions and the compiled path over seeds (marker misreads, false
detections, both associators)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from circform.analysis.identities import mislabel_counts, slot_counts
from circform.errors import TrajectoryFileError
from circform.graphs import complete, ring
from circform.laws import BearingOnlyLaw
from circform.sensing.camera import CameraSensor
from circform.sensing.camera_model import CameraModel
from circform.sensing.delay import DelayedSensor
from circform.sim import random_initial_states, simulate
from circform.trajectory import Trajectory

N = 5
OMNI = {"fov_deg": 360.0, "lens": "omni", "noise_deg": 1.0}
X0 = random_initial_states(np.random.default_rng(21), 4, N, arena=2.5, min_separation=0.4)


def _run(sensor, backend="numpy", *, graph=None, x0=X0, t_final=10.0, seed=2, sensing=None):
    return simulate(
        x0, graph=ring(N) if graph is None else graph, law=BearingOnlyLaw(0.2, 0.08), v=0.2,
        dt=0.1, t_final=t_final, integrator="sampled", control_dt=0.1, omega_max=1.5,
        sensor=sensor if sensing is None else sensing, record_every=2,
        rng=np.random.default_rng(seed), backend=backend,
    )  # fmt: skip


def _bits(packed: np.ndarray) -> np.ndarray:
    return np.unpackbits(packed, axis=-1, count=2).astype(bool)  # the ring: two slots


@pytest.mark.parametrize("backend", ["numpy", "camera"])
def test_every_misread_marker_mislabels_every_seen_slot_and_none_mislabels_none(backend):
    """``misid_rate -> 1`` (``1 - 1e-12``, a probability must be below 1; a read is right with
    probability 1e-12): every code is read as another robot's, so every seen slot holds another
    robot's marker (fraction exactly 1); ``misid_rate = 0`` and no false detections: none
    (exactly 0), the record present (a camera that could err)."""
    cam = CameraModel(**OMNI, occlusion=False)
    wrong = _run(CameraSensor(cam, identity="marker", misid_rate=1.0 - 1e-12), backend)
    seen = _bits(wrong.seen)
    assert seen.sum() > 100
    np.testing.assert_array_equal(_bits(wrong.mislabeled), seen)
    right = _run(CameraSensor(cam, identity="marker"), backend)
    assert _bits(right.seen).sum() > 100 and not _bits(right.mislabeled).any()
    summary = wrong.summary()["mislabeled"]
    assert summary["fraction"] == summary["first_half"] == summary["second_half"] == 1.0
    assert summary["seen_slots"] == summary["mislabeled_slots"] == _bits(wrong.seen[0]).sum()
    assert right.summary()["mislabeled"]["fraction"] == 0.0


@pytest.mark.parametrize("backend", ["numpy", "camera"])
def test_a_false_detection_read_as_a_neighbour_is_a_mislabel(backend):
    """Robot 1 far out of view of robot 0 (a 90 deg lens facing away): any slot of robot 0 for
    robot 1 that is seen is a false detection read as robot 1's code."""
    cam = CameraModel(fov_deg=90.0, yaw_deg=0.0, occlusion=False, false_rate=3.0, max_false=3)
    x0 = np.zeros((1, N, 3))
    x0[0, :, 0] = [0.0, -3.0, -3.0, -3.0, -3.0]  # everybody behind robot 0 ...
    x0[0, :, 1] = [0.0, -1.0, -0.3, 0.3, 1.0]
    x0[0, 1:, 2] = np.pi  # ... facing away too
    traj = _run(CameraSensor(cam, identity="marker"), backend, x0=x0, t_final=1.0)
    seen, wrong = _bits(traj.seen[0]), _bits(traj.mislabeled[0])
    table = ring(N).neighbor_table()
    assert set(table[0]) == {1, 4}
    assert seen[:, 0].any()  # false detections were read as robot 0's neighbours ...
    np.testing.assert_array_equal(wrong[:, 0], seen[:, 0])  # ... every one a mislabel


@pytest.mark.parametrize("backend", ["numpy", "camera"])
def test_identities_that_cannot_be_wrong_record_nothing(backend):
    """The truth and anonymous detections (the complete graph) claim no identity to get wrong:
    no record, and ``summary.json`` says null."""
    cam = CameraModel(**OMNI, false_rate=0.5, max_false=2)
    identified = _run(CameraSensor(cam, identity="identified"), backend)
    anonymous = _run(CameraSensor(cam), backend, graph=complete(N))
    for traj in (identified, anonymous):
        assert traj.seen is not None and traj.mislabeled is None
        assert traj.summary()["mislabeled"] is None and traj.mislabels() is None
    ideal = simulate(X0, graph=ring(N), law=BearingOnlyLaw(0.2, 0.08), v=0.2, dt=0.1, t_final=2.0)
    assert ideal.seen is None and ideal.mislabeled is None


def test_a_delayed_camera_records_the_identities_of_the_measurement_it_hands_on():
    """With ``delay_s`` the law gets an older image: the record is that image's, and nothing is
    mislabelled while nothing is seen yet."""
    cam = CameraModel(**OMNI, occlusion=False)
    now = _run(CameraSensor(cam, identity="marker", misid_rate=0.3))
    delayed = DelayedSensor(CameraSensor(cam, identity="marker", misid_rate=0.3), 0.4)
    late = _run(None, sensing=delayed)
    assert late.mislabeled is not None
    assert not _bits(late.seen[:, 0]).any() and not _bits(late.mislabeled[:, 0]).any()
    assert _bits(late.mislabeled).sum() > 0
    assert not (_bits(late.mislabeled) & ~_bits(late.seen)).any()
    assert not np.array_equal(late.mislabeled, now.mislabeled)


def test_compiled_association_records_the_reference_mislabels_over_seeds():
    """Both associators with false detections in crowded starts: the compiled record equals the
    reference's bit for bit, and it is not empty (tracks took false detections and swapped)."""
    cam = CameraModel(**OMNI, false_rate=0.8, max_false=2)
    total = 0
    for association in ("kalman", "greedy"):
        for seed in (0, 1):
            x0 = random_initial_states(np.random.default_rng(40 + seed), 6, N, arena=2.0)
            runs = [
                _run(
                    CameraSensor(cam, identity="associate", association=association),
                    backend, x0=x0, t_final=20.0, seed=seed,
                )
                for backend in ("numpy", "camera")
            ]  # fmt: skip
            ref, fast = runs
            np.testing.assert_array_equal(fast.seen, ref.seen)
            np.testing.assert_array_equal(fast.mislabeled, ref.mislabeled)
            assert not (_bits(ref.mislabeled) & ~_bits(ref.seen)).any()
            total += int(_bits(ref.mislabeled).sum())
    assert total > 0


def test_mislabel_record_saves_loads_and_slices(tmp_path):
    cam = CameraModel(**OMNI)
    traj = _run(CameraSensor(cam, identity="marker", misid_rate=0.2))
    loaded = Trajectory.load(traj.save(tmp_path / "run.npz"))
    assert loaded.equals(traj)
    np.testing.assert_array_equal(loaded.mislabeled, traj.mislabeled)
    one = traj.trial(2)
    np.testing.assert_array_equal(one.mislabeled[0], traj.mislabeled[2])
    np.testing.assert_array_equal(traj.mislabels(2), _bits(traj.mislabeled[2]))
    # a trajectory without the record is another trajectory
    plain = Trajectory(**{**vars(traj), "mislabeled": None})
    assert not plain.equals(traj)


def test_mislabel_record_in_a_file_is_checked_against_the_schema(tmp_path):
    cam = CameraModel(**OMNI)
    traj = _run(CameraSensor(cam, identity="marker", misid_rate=0.2))
    path = traj.save(tmp_path / "good.npz")
    with np.load(path) as data:
        good = dict(data)

    def bad(name: str, **change) -> str:
        arrays = {k: v for k, v in {**good, **change}.items() if v is not None}
        out = tmp_path / f"{name}.npz"
        np.savez(out, **arrays)
        with pytest.raises(TrajectoryFileError) as info:
            Trajectory.load(out)
        return str(info.value)

    assert "packed bits" in bad("float", mislabeled=good["mislabeled"].astype(float))
    assert "packed bits" in bad("shape", mislabeled=good["mislabeled"][:, :-1])
    assert "needs 'seen'" in bad("alone", seen=None)
    unseen = good["mislabeled"] | ~good["seen"]
    message = bad("unseen", mislabeled=unseen)
    assert "not seen" in message and "trial 0" in message
    wide = np.zeros((*good["seen"].shape[:3], 2), dtype=np.uint8)
    assert "'seen' has" in bad("wide", mislabeled=wide)


def test_summary_fractions_count_seen_and_mislabelled_slots_by_half():
    cam = CameraModel(**OMNI)
    traj = _run(CameraSensor(cam, identity="marker", misid_rate=0.2), t_final=20.0)
    counts = mislabel_counts(traj)
    seen, wrong = _bits(traj.seen), _bits(traj.mislabeled)  # (B, T, N, 2)
    first = traj.t < 10.0
    for b in range(traj.batch):
        got = traj.trial(b).summary()["mislabeled"]
        assert got["seen_slots"] == seen[b].sum() == counts["seen"][b]
        assert got["mislabeled_slots"] == wrong[b].sum()
        assert got["first_half"] == pytest.approx(wrong[b, first].sum() / seen[b, first].sum())
        assert got["second_half"] == pytest.approx(wrong[b, ~first].sum() / seen[b, ~first].sum())
        assert 0.0 < got["fraction"] < 1.0
    np.testing.assert_array_equal(slot_counts(traj.seen), seen.sum(axis=(2, 3)))
    json.dumps(traj.summary())  # plain JSON (null where nothing was seen)
