"""Identity errors of a ROS 2 camera launch: the camera node knows the truth and says, for the
run's record, which slots each robot saw and which of those held another robot's detection
(``/circform_camera/identities``); the launch's ``trajectory.npz`` and ``summary.json`` carry the
same ``seen`` and ``mislabeled`` records as ``circform run`` of the config, a stopped launch keeps
those of the steps it ran, and a launcher killed by SIGKILL leaves them in the readable part of
its recording.

The launches run the ring with colour-coded markers (``ring_markers.toml``) at 30% misreads, so
that every second of a run holds mislabels. Faults are triggered on simulated time (the
``/clock`` an observer sees) or on the recording's content, never on wall time.
"""
# ruff: noqa: F811  (pytest fixtures imported from tests.ros_support)

from __future__ import annotations

import json
import math
import signal
from pathlib import Path

import numpy as np
import pytest

from circform.analysis.identities import slot_counts
from circform.cli.run import percent
from circform.config import RunConfig, run_config
from circform.ros.camera_node import (
    IDENTITIES_TOPIC,
    SLOT_MISLABELED,
    decode_slot_record,
    encode_slot_record,
)
from circform.ros.recorder import RunRecord
from circform.trajectory import Trajectory
from tests.ros_support import (  # noqa: F401
    HANG_S,
    ROOT,
    WALL_S,
    launch_killed_once_recorded,
    launch_report,
    observed_launch,
    processes,
    read_unfinished,
)

RING = ROOT / "examples" / "cameras" / "ring_markers.toml"
N, K = 5, 2  # the ring: each robot's two neighbour slots
MISREADS = ("--set", "sensing.misid_rate=0.3")


def test_slot_record_round_trip_and_refusals():
    valid = np.array([[True, False], [True, True], [False, False], [True, True], [False, True]])
    wrong = np.zeros_like(valid)
    wrong[1, 0] = wrong[3, 1] = True
    wrong[2, 0] = True  # not seen: a mislabel only counts in a seen slot
    data = encode_slot_record(12_300_000_000, valid, wrong)
    stamp, flags, identities = decode_slot_record(data, N)
    assert stamp == 12_300_000_000 and identities
    np.testing.assert_array_equal(flags > 0, valid)
    np.testing.assert_array_equal(flags == SLOT_MISLABELED, wrong & valid)
    # a camera that claims no identity it could get wrong: seen slots only
    stamp, flags, identities = decode_slot_record(encode_slot_record(0, valid, None), N)
    assert stamp == 0 and not identities and set(np.unique(flags)) == {0, 1}
    for bad, needle in [
        (data[:3], "header"),
        ([math.nan, *data[1:]], "header"),
        (data[:-1], "flags"),
        ([data[0], 4.0, *data[2:]], "N = 4"),
        ([*data[:4], 3.0, *data[5:]], "flag of robot 0, slot 0 is 3"),
        ([*data[:3], 0.0, *data[4:]], "is 2"),  # a mislabel from a camera claiming none
    ]:
        with pytest.raises(ValueError, match=needle):
            decode_slot_record(bad, N)


def test_run_record_packs_the_slots_of_complete_steps_and_refuses_broken_records():
    record = RunRecord(N)
    rng = np.random.default_rng(3)
    valid = rng.random((3, N, K)) < 0.7
    wrong = valid & (rng.random((3, N, K)) < 0.4)
    for k in range(3):
        for i in range(N):
            record.add_odom(i, k * 100_000_000, np.array([i, 0.0, 0.0]), 0.0, 0.0)
        if k != 1:  # step 1's record never came: nothing seen there
            record.add_slots(encode_slot_record(k * 100_000_000, valid[k], wrong[k]))
    record.add_slots([0.2, 5.0, 2.0, 1.0, 7.0])  # broken: refused, said
    assert len(record.refused) == 1 and "N * K flags" in record.refused[0]
    seen, mislabeled = record.slot_records()
    assert seen.shape == mislabeled.shape == (3, N, 1)
    got_seen = np.unpackbits(seen, axis=-1, count=K).astype(bool)
    got_wrong = np.unpackbits(mislabeled, axis=-1, count=K).astype(bool)
    np.testing.assert_array_equal(got_seen[[0, 2]], valid[[0, 2]])
    np.testing.assert_array_equal(got_wrong[[0, 2]], wrong[[0, 2]])
    assert not got_seen[1].any() and not got_wrong[1].any()
    _, _, _, n_visible = record.samples()
    np.testing.assert_array_equal(n_visible[[0, 2]], valid[[0, 2]].sum(axis=2))
    assert RunRecord(N).slot_records() == (None, None)  # no camera: no record


def _config(tmp_path: Path, t_final: float) -> Path:
    text = RING.read_text().replace("t_final = 400.0", f"t_final = {t_final}")
    config = tmp_path / "ring_markers_short.toml"
    config.write_text(text)
    return config


def _reference(config: Path) -> Trajectory:
    """``circform run`` of the config at 30% misreads, every step recorded (in process)."""
    cfg = RunConfig.from_toml(config).with_overrides(
        {"sensing.misid_rate": 0.3, "sim.record_every": 1}
    )
    return run_config(cfg)


def _check_against_reference(got: Trajectory, want: Trajectory) -> int:
    """The launch's samples are steps of the reference run; at each, the same states (round-off
    of the quaternion heading), the same seen and mislabelled slots and neighbour counts, bit
    for bit. Returns how many samples were compared."""
    assert got.seen is not None and got.mislabeled is not None
    steps_got, steps_want = np.rint(got.t * 10).astype(int), np.rint(want.t * 10).astype(int)
    common, i_got, i_want = np.intersect1d(steps_got, steps_want, return_indices=True)
    assert len(common) == len(steps_got)  # every sample of the launch is a step of the run
    np.testing.assert_allclose(got.x[0, i_got], want.x[0, i_want], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(got.seen[0, i_got], want.seen[0, i_want])
    np.testing.assert_array_equal(got.mislabeled[0, i_got], want.mislabeled[0, i_want])
    np.testing.assert_array_equal(got.n_visible[0, i_got], want.n_visible[0, i_want])
    return len(common)


def test_a_stopped_camera_launch_records_the_mislabels_of_circform_run(tmp_path):
    """Stopped by SIGINT once simulated time passed 6 s of a 30 s run: the launch writes the
    run so far, whose ``seen`` and ``mislabeled`` equal ``circform run``'s at every step, whose
    ``summary.json`` counts them, and whose printed line shows the fraction; the recording holds
    one camera record per step, agreeing with the detections the robots were sent."""
    config = _config(tmp_path, 30.0)
    out = tmp_path / "ros"
    with observed_launch(
        tmp_path,
        *(str(config), "--out", str(out), "--no-stop-on-convergence", *MISREADS),
        *("--lockstep-timeout", "60", "--measurement-timeout", "60"),
        *("--wall-timeout", str(WALL_S)),
    ) as launch:
        ros = launch.proc
        launch.observer.wait_clock(6.0)
        launch.observer.close()  # before the launch ends (Observer)
        ros.send_signal(signal.SIGINT)  # the event: simulated time passed 6 s
        stdout, stderr = ros.communicate(timeout=WALL_S + HANG_S)
    summary = json.loads((out / "summary.json").read_text())
    assert ros.returncode == 1, launch_report(ros, stderr, out)  # stopped early: not complete
    assert summary["ros"]["stopped_because"] == "interrupted", launch_report(ros, stderr, out)
    assert summary["ros"]["lockstep_misses"] == 0 and summary["ros"]["measured_misses"] == 0
    assert summary["ros"]["camera_records_refused"] == []
    rates = summary["ros"]["message_rates"]  # one image set per step, a message per robot
    for kind in ("odom", "detections", "identities"):
        assert rates[kind]["per_robot_sim_hz"] == pytest.approx(10.0, rel=0.05), kind
    got = Trajectory.load(out / "trajectory.npz")
    # the recorder may lag the clock (by at most the fleet simulator's recorder_lag, 2 s)
    assert 4.0 <= got.t[-1] < 30.0
    compared = _check_against_reference(got, _reference(config))
    assert compared == len(got.t) >= 41
    seen, wrong = int(slot_counts(got.seen).sum()), int(slot_counts(got.mislabeled).sum())
    record = summary["mislabeled"]
    assert record["seen_slots"] == seen and record["mislabeled_slots"] == wrong
    assert 0.15 < wrong / seen < 0.45  # 30% misreads
    assert f" mislabeled={percent(record['fraction'])} " in stdout
    # the recording: one camera record per step, its seen slots the detections each robot got
    messages = read_unfinished(out / "recording.mcap")
    records = {}
    for _, msg in messages[IDENTITIES_TOPIC]:
        stamp, flags, identities = decode_slot_record(list(msg.data), N)
        assert identities
        records[stamp] = flags
    stamps = np.rint(got.t * 1e9).astype(np.int64)
    assert set(stamps.tolist()) <= set(records)
    _check_detections(messages, records)


def _check_detections(messages: dict, records: dict[int, np.ndarray]) -> int:
    """Every detections message a robot was sent has a detection exactly in the slots its
    camera record says it saw. Returns how many image sets were compared."""
    compared = 0
    for i in range(N):
        for _, msg in messages[f"/robot{i}/detections"]:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if stamp not in records:  # the newest image set: its record may be in flight
                continue
            detected = [p.position.z == 1.0 for p in msg.poses]
            assert detected == (records[stamp][i] > 0).tolist(), (i, stamp)
            compared += 1
    assert compared >= N
    return compared


def records_reached(path: Path) -> float:
    """Simulated time (s) of the newest image set whose camera record is in the readable part
    of the recording ``path`` (its stamp: the recorder logs a message at its own clock, which
    may run ahead of a record still queued)."""
    from circform.ros.recording import read_messages

    try:
        stamps = [
            decode_slot_record(list(msg.data), N)[0]
            for name, _, msg in read_messages(path)
            if name == IDENTITIES_TOPIC
        ]
    except (OSError, ValueError):
        return -1.0
    return 1e-9 * max(stamps, default=-1_000_000_000)


def test_a_killed_camera_launch_leaves_its_mislabels_in_the_recording(processes, tmp_path):
    """SIGKILL of the launcher once its recording on disk holds camera records past 3 s: the
    readable part of the file keeps every step's record up to its last complete chunk (30% of
    seen slots mislabelled, as the run would have counted), agreeing with the detections."""
    out = tmp_path / "ros"
    recording = launch_killed_once_recorded(
        processes, out, records_reached, 3.0,
        *(str(_config(tmp_path, 120.0)), "--no-stop-on-convergence", *MISREADS),
    )  # fmt: skip
    assert not (out / "summary.json").exists()  # killed: only the recording is left
    killed = read_unfinished(recording)
    records = {}
    for _, msg in killed[IDENTITIES_TOPIC]:
        stamp, flags, _ = decode_slot_record(list(msg.data), N)
        records[stamp] = flags
    stamps = sorted(records)
    assert stamps[-1] >= 3_000_000_000 and stamps == list(range(0, stamps[-1] + 1, 100_000_000))
    flags = np.stack([records[s] for s in stamps])
    seen, wrong = int((flags > 0).sum()), int((flags == SLOT_MISLABELED).sum())
    assert seen > 100 and 0.1 < wrong / seen < 0.5
    _check_detections(killed, records)


def test_the_drain_waits_for_the_camera_record_of_the_newest_step():
    record = RunRecord(N)
    assert not record.slots_due()  # no camera record yet: nothing to wait for
    for k in range(2):
        for i in range(N):
            record.add_odom(i, k * 100_000_000, np.array([i, 0.0, 0.0]), 0.0, 0.0)
    record.add_slots(encode_slot_record(0, np.ones((N, K), bool), None))
    assert record.slots_due()  # step 0.1 s is complete, its record not in
    record.add_slots(encode_slot_record(100_000_000, np.ones((N, K), bool), None))
    assert not record.slots_due()
    record.add_odom(0, 200_000_000, np.zeros(3), 0.0, 0.0)  # an incomplete step: not due
    assert not record.slots_due()
