"""Reading MCAP recordings that were never finished (the writer was killed), and recovering them.

No ROS processes: a recording is written with the recorder's chunk settings, then cut at many
byte offsets, as a SIGKILL would leave it (the OS keeps every write that returned).
"""

from __future__ import annotations

import io

import numpy as np
import pytest

pytest.importorskip("mcap")

from mcap.reader import make_reader  # noqa: E402
from mcap.writer import Writer  # noqa: E402

from circform.errors import StateError  # noqa: E402
from circform.ros.recording import read_messages, recover, scan  # noqa: E402
from tests.ros_support import run_circform  # noqa: E402

N_MESSAGES = 400


def write_recording(chunk_size: int = 1500) -> tuple[bytes, list[int]]:
    """A finished MCAP file of N_MESSAGES raw messages on two topics; the file offset after
    each flushed chunk (the points at which a killed writer's file is complete)."""
    buf = io.BytesIO()
    writer = Writer(buf, chunk_size=chunk_size)
    writer.start(profile="ros2", library="test")
    schema = writer.register_schema("test/msg/Blob", "ros2msg", b"uint8[] data")
    channels = [writer.register_channel(f"/t{k}", "cdr", schema) for k in range(2)]
    flushed = []
    rng = np.random.default_rng(1)
    for k in range(N_MESSAGES):
        data = rng.bytes(int(rng.integers(10, 120)))
        writer.add_message(channels[k % 2], log_time=k, data=data, publish_time=k)
        if k % 37 == 36:
            writer.flush()  # what the launcher does every second
            flushed.append(buf.tell())
    writer.finish()
    return buf.getvalue(), flushed


def test_a_finished_file_reads_whole():
    data, _ = write_recording()
    path = io.BytesIO(data)
    assert sum(1 for _ in make_reader(path).iter_messages()) == N_MESSAGES


def test_a_cut_file_reads_up_to_its_last_complete_chunk(tmp_path):
    data, flushed = write_recording()
    full = [t for _, t, _ in read_messages(_write(tmp_path / "full.mcap", data), decode=False)]
    assert full == list(range(N_MESSAGES))
    previous = -1
    for cut in range(8, len(data), 331):
        path = _write(tmp_path / "cut.mcap", data[:cut])
        times = [t for _, t, _ in read_messages(path, decode=False)]
        # a prefix of the run, in order, and everything flushed before the cut is there
        assert times == list(range(len(times)))
        complete = sum(1 for f in flushed if f <= cut)
        assert len(times) >= 37 * complete, (cut, len(times), complete)
        assert len(times) >= previous  # a longer file never reads less
        previous = len(times)
        assert not scan(path).finished
        assert _seeking_reader_rejects(path), cut
        recovered = recover(path)
        assert recovered.messages == len(times) and not recovered.was_finished
        with open(path, "rb") as fh:
            again = [m.log_time for _, _, m in make_reader(fh).iter_messages()]
        assert again == times


def test_recover_leaves_a_finished_file_alone_and_refuses_non_mcap(tmp_path):
    data, _ = write_recording()
    path = _write(tmp_path / "full.mcap", data)
    result = recover(path)
    assert result.was_finished and result.messages == N_MESSAGES
    assert path.read_bytes() == data
    with pytest.raises(StateError, match="not an MCAP file"):
        recover(_write(tmp_path / "x.mcap", b"hello"))


def test_cli_recover_is_one_line(tmp_path):
    data, flushed = write_recording()
    path = _write(tmp_path / "rec.mcap", data[: flushed[3] + 50])
    done = run_circform("ros", "recover", str(path))
    assert done.returncode == 0, done.stderr
    assert (
        done.stdout.strip()
        == f"{path}: recovered, 50 bytes lost; 148 messages up to log time 0.0 s"
    )
    missing = run_circform("ros", "recover", str(tmp_path / "nope.mcap"))
    assert missing.returncode == 2
    assert missing.stderr.strip().splitlines() == [
        f"circform: error: MCAP: got '{tmp_path / 'nope.mcap'}'; no such file"
    ]


def _write(path, data: bytes):
    path.write_bytes(data)
    return path


def _seeking_reader_rejects(path) -> bool:
    try:
        with open(path, "rb") as fh:
            sum(1 for _ in make_reader(fh).iter_messages())
    except Exception:  # noqa: BLE001 (whatever the reader raises: it does not read the file)
        return True
    return False
