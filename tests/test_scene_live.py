"""`circform run --live`: the scene over Foxglove's WebSocket protocol, read by a loopback client.

Every wait is bounded (an asyncio timeout, a process timeout); the client talks to 127.0.0.1 only.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import math
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import psutil
import pytest

pytest.importorskip("foxglove", reason="needs circform[foxglove]")
websockets = pytest.importorskip("websockets", reason="needs circform[foxglove]")

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # noqa: E402

from circform.scene.live import LiveServer  # noqa: E402
from circform.scene.model import trajectory_frames  # noqa: E402
from circform.trajectory import Trajectory  # noqa: E402
from tests.scene_support import angle_error, yaw  # noqa: E402

PAPER = Path(__file__).resolve().parents[1] / "examples" / "paper"
SUBPROTOCOL = "foxglove.sdk.v1"  # what foxglove-sdk 0.30 accepts (foxglove.websocket.v1: HTTP 400)
CLIENT_TIMEOUT_S = 300.0
"""Wall seconds that only bound a hang (a client, a live run): a loaded machine is 10-20 times
slower than an idle one; no verdict depends on it."""


def message_class(channel: dict):
    """The protobuf class of an advertised channel, built from its schema (FileDescriptorSet)."""
    assert channel["encoding"] == "protobuf" and channel["schemaEncoding"] == "protobuf"
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for proto in fds.file:
        pool.Add(proto)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


async def collect(
    url: str, topics: list[str], end: tuple[str, int] | None = None
) -> dict[str, list[tuple[int, object]]]:
    """Subscribe to ``topics`` (in one request, in that order) and read until the server closes,
    or until the message ``end = (topic, log_time)`` arrived (then the client leaves)."""
    received: dict[str, list[tuple[int, object]]] = {name: [] for name in topics}
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL]) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        channels: dict[str, dict] = {}
        while not set(topics) <= set(channels):
            msg = json.loads(await ws.recv())
            if msg["op"] == "serverInfo":
                assert "time" in msg["capabilities"]
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        subs = [{"id": k, "channelId": channels[name]["id"]} for k, name in enumerate(topics)]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        decoders = {}
        for k, name in enumerate(topics):
            if channels[name]["encoding"] == "json":
                decoders[k] = (name, lambda data: json.loads(data))
            else:
                decoders[k] = (name, message_class(channels[name]).FromString)
        try:
            async for msg in ws:
                if isinstance(msg, bytes) and msg[0] == 1:  # MessageData
                    sub = int.from_bytes(msg[1:5], "little")
                    log_time = int.from_bytes(msg[5:13], "little")
                    name, decode = decoders[sub]
                    received[name].append((log_time, decode(msg[13:])))
                    if (name, log_time) == end:
                        break
        except websockets.ConnectionClosed:
            pass
    return received


def read_url(proc: subprocess.Popen) -> str:
    for line in proc.stdout:
        if line.startswith("live: ws://"):
            return line.split()[1]
    raise AssertionError(f"no live line; stderr: {proc.stderr.read()}")


def check_poses(received, traj: Trajectory, trial: int = 0) -> None:
    stamps = {round(s * 1e9): k for k, s in enumerate(traj.t)}
    x = traj.x[trial]
    for log_time, update in received["/scene"]:
        k = stamps[log_time]  # every message is stamped with a sample's simulated time
        robots = {e.id: e for e in update.entities if e.id.startswith("robot")}
        for i in range(traj.n):
            pose = robots[f"robot{i}"].cylinders[0].pose
            assert abs(pose.position.x - x[k, i, 0]) < 1e-12
            assert abs(pose.position.y - x[k, i, 1]) < 1e-12
            assert angle_error(yaw(pose.orientation), x[k, i, 2]) < 1e-12
    for log_time, tf in received["/tf"]:
        k = stamps[log_time]
        for i, f in enumerate(tf.transforms):
            assert f.child_frame_id == f"robot{i}" and f.parent_frame_id == "world"
            assert abs(f.translation.x - x[k, i, 0]) < 1e-12


def port_closed(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex(("127.0.0.1", port)) != 0


@contextlib.contextmanager
def cli_live(*args: str):
    """``circform run ARGS --live --port 0`` as a process; yields ``(proc, url, port)``; the
    process is killed on the way out if it is still running."""
    cmd = [sys.executable, "-m", "circform.cli.main", "run", *args, "--live", "--port", "0"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = read_url(proc)
        yield proc, url, int(url.rsplit(":", 1)[1])
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def assert_interrupted_cleanly(proc, stderr: str, port: int, children: list, signum) -> None:
    """Exit status 128 + signal with the one line, the port closed, no process of the run
    left."""
    assert proc.returncode == 128 + signum, stderr
    assert f"interrupted ({signal.Signals(signum).name})" in stderr
    assert port_closed(port)
    assert not [c for c in children if c.is_running() and c.status() != psutil.STATUS_ZOMBIE]


def test_cli_live_streams_the_scene_and_stops(tmp_path):
    out = tmp_path / "run"
    args = (str(PAPER / "fig8.toml"), "--out", str(out), "--no-plots", "--quiet", "--set",
            "sim.t_final=8.0", "--wait", "30", "--speed", "40", "--linger", "30")  # fmt: skip
    with cli_live(*args) as (proc, url, port):
        # the stream starts once /scene is subscribed: subscribe to it last; a frame is logged
        # as /tf, /scene, /metrics, so the last frame's /metrics message is the last one
        topics = ["/tf", "/metrics", "/scene"]
        run = collect(url, topics, end=("/metrics", 8_000_000_000))
        received = asyncio.run(asyncio.wait_for(run, CLIENT_TIMEOUT_S))
        stdout, stderr = proc.communicate(timeout=CLIENT_TIMEOUT_S)
    assert proc.returncode == 0, stderr
    sent = next(line for line in stdout.splitlines() if line.startswith("live: sent"))
    n_sent = int(sent.split()[2])
    traj = Trajectory.load(out / "trajectory.npz")
    assert "still subscribed" not in sent  # the client left, the server did not wait it out
    for name in topics:  # the client saw every frame the server sent
        assert len(received[name]) == n_sent, name
    assert 2 <= n_sent <= len(traj.t)
    assert received["/scene"][-1][0] == round(traj.t[-1] * 1e9)  # the last frame always goes
    check_poses(received, traj)
    last = received["/metrics"][-1][1]
    assert last["t"] == pytest.approx(traj.t[-1])
    assert last["order_parameter"] == pytest.approx(
        float(np.abs(np.exp(1j * traj.x[0, -1, :, 2]).mean())), abs=1e-12
    )
    assert port_closed(port)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_cli_live_ends_on_a_signal_while_waiting(tmp_path, signum):
    args = (str(PAPER / "fig6.toml"), "--no-plots", "--quiet", "--set", "sim.t_final=2.0",
            "--wait", "120")  # fmt: skip
    with cli_live(*args) as (proc, url, port):
        children = psutil.Process(proc.pid).children(recursive=True)
        proc.send_signal(signum)
        _, stderr = proc.communicate(timeout=CLIENT_TIMEOUT_S)
    assert_interrupted_cleanly(proc, stderr, port, children, signum)


def test_stream_rate_limit_bounds_the_frames_sent():
    """As fast as possible: at most max_rate frames per wall second (plus the first and last)."""
    from circform.config import RunConfig, run_config

    cfg = RunConfig.from_toml(PAPER / "fig6.toml").with_overrides({"sim.t_final": 30.0})
    traj = run_config(cfg)
    with LiveServer(port=0) as server:
        stats = server.stream(trajectory_frames(traj), speed=math.inf, max_rate_hz=5.0)
    assert stats.frames == len(traj.t)
    assert 2 <= stats.sent <= 2 + 5.0 * stats.wall_s
    assert not stats.subscribed


class Client:
    """A loopback client in its own thread: subscribes to /scene and /tf and notes each
    message's log time and how many samples the simulator had handed out when it arrived."""

    def __init__(self, url: str, produced: list[int]) -> None:
        import threading

        self.url, self.produced = url, produced
        self.received: dict[str, list[tuple[int, object]]] = {"/scene": [], "/tf": []}
        self.arrived_after: list[int] = []  # per /scene message: samples produced by then
        self.changed = threading.Condition()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            asyncio.run(asyncio.wait_for(self._read(), CLIENT_TIMEOUT_S))
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            self.error = exc
        with self.changed:
            self.changed.notify_all()

    async def _read(self) -> None:
        async with websockets.connect(self.url, subprotocols=[SUBPROTOCOL]) as ws:
            channels: dict[str, dict] = {}
            while not {"/scene", "/tf"} <= set(channels):
                msg = json.loads(await ws.recv())
                if msg["op"] == "advertise":
                    channels.update({c["topic"]: c for c in msg["channels"]})
            topics = ["/tf", "/scene"]
            subs = [{"id": k, "channelId": channels[t]["id"]} for k, t in enumerate(topics)]
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            decode = [message_class(channels[t]).FromString for t in topics]
            try:
                async for msg in ws:
                    if isinstance(msg, bytes) and msg[0] == 1:
                        sub = int.from_bytes(msg[1:5], "little")
                        log_time = int.from_bytes(msg[5:13], "little")
                        with self.changed:
                            self.received[topics[sub]].append((log_time, decode[sub](msg[13:])))
                            if topics[sub] == "/scene":
                                self.arrived_after.append(len(self.produced))
                            self.changed.notify_all()
            except websockets.ConnectionClosed:
                pass

    def wait_for(self, log_time: int) -> None:
        """Block until the /scene message of ``log_time`` arrived (bounded)."""
        with self.changed:
            ok = self.changed.wait_for(
                lambda: (
                    self.error is not None or any(s == log_time for s, _ in self.received["/scene"])
                ),
                timeout=CLIENT_TIMEOUT_S,
            )
        assert ok and self.error is None, self.error


@pytest.mark.parametrize("fixture", ["fig6", "limited"])
def test_live_frames_arrive_while_the_run_goes(fixture):
    """Frame k reaches the client before the simulator produces sample k + 1: the observer
    blocks after publishing sample k until the client has it (an event, not a clock). A view
    that simulated first and streamed after could not pass (the client would wait for frames
    of a run still blocked). The streamed poses are the trajectory's."""
    from circform.config import RunConfig, run_config
    from circform.scene.live import LiveObserver

    overrides = {"sim.t_final": 6.0}
    if fixture == "limited":  # the reference loop, with what each robot saw recorded
        overrides.update({"sensing.kind": "bearing", "sensing.fov_deg": 150.0})
    cfg = RunConfig.from_toml(PAPER / "fig6.toml").with_overrides(overrides)
    produced: list[int] = []
    with LiveServer(port=0) as server:
        client = Client(f"ws://127.0.0.1:{server.port}", produced)
        assert server.wait_for_subscriber(CLIENT_TIMEOUT_S)
        live = LiveObserver(server, speed=math.inf, max_rate_hz=1e9)

        def observer(sample) -> None:
            live(sample)  # publishes (the rate limit of 1e9 Hz skips nothing here)
            client.wait_for(round(sample.t * 1e9))
            produced.append(sample.index)

        observer.start = live.start  # the run's description reaches the view
        traj = run_config(cfg, observer=observer)
        stats = live.finish()
        assert server.linger(0.0) is False  # the client is still there: it saw the whole run
    client.thread.join(CLIENT_TIMEOUT_S)
    assert client.error is None, client.error
    assert stats.frames == stats.sent == len(traj.t)
    # /scene message k arrived when exactly k samples had been handed out: during the run
    assert client.arrived_after == list(range(len(traj.t)))
    assert [s for s, _ in client.received["/scene"]] == [round(t * 1e9) for t in traj.t]
    check_poses(client.received, traj)
    # every frame is the one the recorded run gives (trails, edges: what each robot saw)
    from circform.scene.encode import scene_update

    expected = [scene_update(f).encode() for f in trajectory_frames(traj)]
    got = [update.SerializeToString(deterministic=True) for _, update in client.received["/scene"]]
    assert got == expected
    if fixture == "limited":
        assert traj.seen is not None and not traj.visibility(0)[0].all()  # some unseen


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_cli_live_stopped_mid_run_keeps_the_run_so_far(tmp_path, signum):
    """Ctrl-C (SIGTERM) while the live run goes, sent once the client has the frame of t = 1 s:
    exit 128 + signal, the server closed, no process left, and --out holds the run up to the last
    sample streamed, whose frames the client saw."""
    out = tmp_path / "run"
    args = (str(PAPER / "fig6.toml"), "--out", str(out), "--no-plots", "--quiet", "--set",
            "sim.t_final=200.0", "--wait", "60", "--speed", "2", "--max-rate", "1e9")  # fmt: skip
    with cli_live(*args) as (proc, url, port):
        run = collect(url, ["/tf", "/scene"], end=("/scene", 1_000_000_000))
        received = asyncio.run(asyncio.wait_for(run, CLIENT_TIMEOUT_S))
        children = psutil.Process(proc.pid).children(recursive=True)
        proc.send_signal(signum)  # the event: frame t = 1 s arrived (the run is at 1..200 s)
        stdout, stderr = proc.communicate(timeout=CLIENT_TIMEOUT_S)
    assert_interrupted_cleanly(proc, stderr, port, children, signum)
    traj = Trajectory.load(out / "trajectory.npz")
    assert traj.status.startswith("interrupted at t = ")
    assert 1.0 <= traj.t[-1] < 200.0 and np.allclose(np.diff(traj.t), 0.1)
    assert f"live: {traj.status}; the run so far is in {out}" in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] is False and summary["steps"] == len(traj.t) - 1
    assert summary["status"] == "interrupted" and summary["status_reason"] == traj.status
    check_poses(received, traj)  # the frames streamed are the saved run's samples
    assert received["/scene"][-1][0] == 1_000_000_000


def test_cli_live_of_a_marker_camera_stopped_mid_run_keeps_its_mislabels(tmp_path):
    """The ring with colour-coded markers (30% misreads), live, Ctrl-C once the client has the
    frame of t = 1 s: the run so far in --out keeps what each robot saw and which of it was
    another robot's marker, bit for bit the whole run's first samples; summary.json counts them
    and the stop line shows the fraction."""
    from circform.analysis.identities import slot_counts
    from circform.cli.run import percent
    from circform.config import RunConfig, run_config

    config = PAPER.parent / "cameras" / "ring_markers.toml"
    out = tmp_path / "run"
    sets = ("sensing.misid_rate=0.3", "sim.record_every=1", "sim.t_final=200.0")
    args = (str(config), "--out", str(out), "--no-plots", "--quiet",
            *(a for s in sets for a in ("--set", s)),
            "--wait", "60", "--speed", "2", "--max-rate", "1e9")  # fmt: skip
    with cli_live(*args) as (proc, url, port):
        run = collect(url, ["/tf", "/scene"], end=("/scene", 1_000_000_000))
        received = asyncio.run(asyncio.wait_for(run, CLIENT_TIMEOUT_S))
        children = psutil.Process(proc.pid).children(recursive=True)
        proc.send_signal(signal.SIGINT)  # the event: frame t = 1 s arrived
        stdout, stderr = proc.communicate(timeout=CLIENT_TIMEOUT_S)
    assert_interrupted_cleanly(proc, stderr, port, children, signal.SIGINT)
    traj = Trajectory.load(out / "trajectory.npz")
    assert traj.status.startswith("interrupted at t = ") and 1.0 <= traj.t[-1] < 200.0
    check_poses(received, traj)
    cfg = RunConfig.from_toml(config).with_overrides(
        {"sensing.misid_rate": 0.3, "sim.record_every": 1, "sim.t_final": 200.0}
    )
    whole = run_config(cfg)
    m = len(traj.t)
    assert traj.seen is not None and traj.mislabeled is not None
    np.testing.assert_array_equal(traj.seen, whole.seen[:, :m])
    np.testing.assert_array_equal(traj.mislabeled, whole.mislabeled[:, :m])
    record = json.loads((out / "summary.json").read_text())["mislabeled"]
    assert record["seen_slots"] == int(slot_counts(traj.seen).sum()) > 50
    assert record["mislabeled_slots"] == int(slot_counts(traj.mislabeled).sum()) > 0
    line = f"live: {traj.status} mislabeled={percent(record['fraction'])}; the run so far is in"
    assert line in stdout
