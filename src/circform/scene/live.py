"""A run's scene streamed to Foxglove over its WebSocket protocol (``circform run --live``).

The foxglove-sdk server listens on ``host:port`` (loopback by default) and advertises the scene's
channels (:mod:`circform.scene.encode`) and the server time (simulated time). Frames go out paced
to real time times ``speed``; at most ``max_rate_hz`` frames per wall-clock second are sent (a
frame due less than ``1/max_rate_hz`` after the last one sent is skipped, the last frame always
goes), so a fast run does not flood the client. ``speed = inf`` sends as fast as that rate allows.
The server stops when the stream ends or is interrupted; nothing is left running.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from circform.errors import ConfigError
from circform.scene.encode import SCENE_TOPIC, SceneChannels, sdk
from circform.scene.model import SceneBuilder, SceneFrame, SceneStyle, trajectory_frames

DEFAULT_PORT = 8765
DEFAULT_MAX_RATE_HZ = 30.0
DEFAULT_LINGER_S = 1.0


@dataclass(frozen=True)
class LiveStats:
    """What a stream did."""

    frames: int
    """Frames of the run."""
    sent: int
    """Frames sent (the others were skipped by the rate limit)."""
    wall_s: float
    subscribed: bool
    """Whether a client was subscribed to the scene when the stream ended."""


def check_port(port: Any) -> int:
    """A TCP port ``0..65535`` (0: any free port)."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ConfigError("port", port, "allowed: an integer in 0..65535 (0 picks a free port)")
    return port


def check_speed(speed: Any) -> float:
    """A speed-up ``> 0`` (``inf``: as fast as the rate limit allows)."""
    try:
        value = float(speed)
    except (TypeError, ValueError):
        raise ConfigError("speed", speed, "expected a number > 0 (inf: fastest)") from None
    if not value > 0:
        raise ConfigError("speed", speed, "must be > 0 (inf: as fast as possible)")
    return value


class _Subscriptions:
    """Server listener: counts the clients subscribed to the scene topic."""

    def __init__(self) -> None:
        self.count = 0
        self.changed = threading.Condition()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        if channel.topic == SCENE_TOPIC:
            with self.changed:
                self.count += 1
                self.changed.notify_all()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        if channel.topic == SCENE_TOPIC:
            with self.changed:
                self.count = max(0, self.count - 1)
                self.changed.notify_all()


class LiveServer:
    """A Foxglove WebSocket server carrying one scene; a context manager that stops it on exit.

    Args:
        host: address to listen on (``127.0.0.1``: this machine only).
        port: TCP port (0: any free one; read :attr:`port`).
        name: server name shown in Foxglove.
    """

    def __init__(
        self, *, host: str = "127.0.0.1", port: int = DEFAULT_PORT, name: str = "circform"
    ) -> None:
        foxglove = sdk()
        from foxglove.websocket import Capability

        self.subscriptions = _Subscriptions()
        self.context = foxglove.Context()
        self.channels = SceneChannels(self.context)
        try:
            self.server = foxglove.start_server(
                name=name,
                host=host,
                port=check_port(port),
                capabilities=[Capability.Time],
                server_listener=self.subscriptions,
                context=self.context,
            )
        except RuntimeError as exc:
            raise ConfigError("port", port, f"cannot listen on {host}:{port} ({exc})") from None
        self.host = host
        self.port = int(self.server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def wait_for_subscriber(self, timeout_s: float) -> bool:
        """Block until a client subscribes to the scene or ``timeout_s`` passes; True if one did."""
        with self.subscriptions.changed:
            return self.subscriptions.changed.wait_for(
                lambda: self.subscriptions.count > 0, timeout=max(0.0, timeout_s)
            )

    def linger(self, timeout_s: float) -> bool:
        """Keep serving until no client is subscribed to the scene, at most ``timeout_s`` seconds.

        The server sends from its own queue; stopping right after the last frame could drop the
        tail of that queue, so the stream ends with a linger. True if every client left.
        """
        with self.subscriptions.changed:
            return self.subscriptions.changed.wait_for(
                lambda: self.subscriptions.count == 0, timeout=max(0.0, timeout_s)
            )

    def publish(self, frame: SceneFrame) -> None:
        """Send one frame now (server time = the frame's simulated time)."""
        self.server.broadcast_time(frame.stamp_ns)
        self.channels.log(frame)

    def stream(
        self,
        frames: Iterable[SceneFrame],
        *,
        speed: float = 1.0,
        max_rate_hz: float = DEFAULT_MAX_RATE_HZ,
    ) -> LiveStats:
        """Send ``frames`` paced to ``speed`` x real time, at most ``max_rate_hz`` per second."""
        pacer = Pacer(self, speed=speed, max_rate_hz=max_rate_hz)
        for frame in frames:
            if pacer.due(frame.t):
                pacer.send(frame)
            else:
                pacer.skip(frame)
        return pacer.finish()

    def close(self) -> None:
        """Stop the server (clients see the connection close)."""
        self.channels.close()
        self.server.stop()

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class Pacer:
    """Paces frames to ``speed`` x real time and at most ``max_rate_hz`` per wall second.

    For each frame in simulated-time order: :meth:`due` sleeps until the frame's wall-clock
    time and says whether it is to be sent (False: less than ``1/max_rate_hz`` after the last
    one sent); then :meth:`send` or :meth:`skip` it. :meth:`finish` sends the last frame if it
    was skipped and returns the :class:`LiveStats`.
    """

    def __init__(
        self, server: LiveServer, *, speed: float = 1.0, max_rate_hz: float = DEFAULT_MAX_RATE_HZ
    ) -> None:
        self.speed = check_speed(speed)
        if not (max_rate_hz > 0 and math.isfinite(max_rate_hz)):
            raise ConfigError("max_rate_hz", max_rate_hz, "must be a finite number > 0")
        self.server = server
        self.min_gap = 1.0 / max_rate_hz
        self.started = time.monotonic()
        self.last_sent = -math.inf
        self.t0: float | None = None
        self.count = self.sent = 0
        self.pending: SceneFrame | None = None

    def due(self, t: float) -> bool:
        """Wait until simulated time ``t`` is due; whether its frame is to be sent."""
        self.count += 1
        self.t0 = t if self.t0 is None else self.t0
        if math.isfinite(self.speed):
            wait = self.started + (t - self.t0) / self.speed - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        return time.monotonic() - self.last_sent >= self.min_gap

    def send(self, frame: SceneFrame) -> None:
        self.server.publish(frame)
        self.sent, self.last_sent, self.pending = self.sent + 1, time.monotonic(), None

    def skip(self, frame: SceneFrame | None) -> None:
        """Not sent now; ``frame`` goes at :meth:`finish` if no later one is sent (None: the
        frame is built only if it is needed, see :class:`LiveObserver`)."""
        self.pending = frame

    def finish(self, last: SceneFrame | None = None) -> LiveStats:
        """Send the last frame if it was skipped (``last``: it, when it was not built)."""
        frame = self.pending if self.pending is not None else last
        if frame is not None:
            self.send(frame)
        return LiveStats(
            frames=self.count,
            sent=self.sent,
            wall_s=time.monotonic() - self.started,
            subscribed=self.server.subscriptions.count > 0,
        )


class LiveObserver:
    """Streams a run to Foxglove while it is computed: an observer of
    :func:`circform.sim.simulate` (:mod:`circform.sim.observe`).

    Each recorded sample of trial ``trial`` becomes a scene frame, paced by a :class:`Pacer`
    (the simulator waits while the frame is not due). A frame the rate limit skips is not built
    (the trails are still extended); the last sample always goes, at :meth:`finish`.

    Args:
        server: the :class:`LiveServer`.
        trial: the trial of a batch to show.
        speed, max_rate_hz: as :meth:`LiveServer.stream`.
        config: the run's description (default: the one :meth:`start` is handed by
            :func:`circform.sim.run_problem`).
    """

    def __init__(
        self,
        server: LiveServer,
        *,
        trial: int = 0,
        speed: float = 1.0,
        max_rate_hz: float = DEFAULT_MAX_RATE_HZ,
        config: dict | None = None,
        style: SceneStyle | None = None,
    ) -> None:
        self.server, self.trial, self.style = server, int(trial), style
        self.pacer = Pacer(server, speed=speed, max_rate_hz=max_rate_hz)
        self.builder: SceneBuilder | None = None
        self.config: dict = {}
        self.samples: list[Any] = []
        """Every sample shown (views of the simulator's records: no copy)."""
        self.sent_last = False
        self.stats: LiveStats | None = None
        if config is not None:
            self.start(config)

    def start(self, config: dict) -> None:
        """Begin a run described by ``config`` (a Trajectory's ``config``)."""
        self.builder = SceneBuilder.from_description(config, style=self.style)
        self.slots = self.builder.graph.neighbor_table().shape[1]
        self.config = config
        self.samples = []

    def __call__(self, sample: Any) -> None:
        if self.builder is None:
            raise ConfigError("config", None, "LiveObserver needs the run's description first")
        if not 0 <= self.trial < sample.x.shape[0]:
            batch = sample.x.shape[0]
            raise ConfigError("trial", self.trial, f"allowed: 0..{batch - 1} (B = {batch})")
        self.samples.append(sample)
        self.sent_last = self.pacer.due(sample.t)
        if self.sent_last:
            self.pacer.send(self._frame(sample))
        else:
            self.builder.advance(sample.t, sample.x[self.trial])
            self.pacer.skip(None)

    def _frame(self, sample: Any) -> SceneFrame:
        seen = sample.visible(self.trial, self.slots)
        wrong = sample.mislabels(self.trial, self.slots)
        return self.builder.step(sample.t, sample.x[self.trial], seen=seen, mislabeled=wrong)

    def run_so_far(self) -> Any:
        """The run up to the last sample shown, as a Trajectory (after Ctrl-C), or None."""
        if not self.samples:
            return None
        from circform.sim.observe import partial_trajectory

        t = self.samples[-1].t
        return partial_trajectory(self.samples, self.config, f"interrupted at t = {t:g} s")

    def finish(self) -> LiveStats:
        """After the run: send the last sample's frame if the rate limit skipped it (once; a
        second call returns the same stats)."""
        if self.stats is None:  # once
            skipped = bool(self.samples) and not self.sent_last
            self.stats = self.pacer.finish(self._frame(self.samples[-1]) if skipped else None)
        return self.stats


def stream_live(
    traj: Any,
    *,
    trial: int = 0,
    host: str = "127.0.0.1",
    port: int = DEFAULT_PORT,
    speed: float = 1.0,
    max_rate_hz: float = DEFAULT_MAX_RATE_HZ,
    wait_s: float = 0.0,
    linger_s: float = DEFAULT_LINGER_S,
    style: SceneStyle | None = None,
) -> LiveStats:
    """Stream trial ``trial`` of a recorded run to Foxglove; returns when the stream ends.

    ``wait_s``: first wait up to this many seconds for a client to subscribe to the scene;
    ``linger_s``: after the last frame, serve until the clients leave, at most this long.
    """
    frames = trajectory_frames(traj, trial=trial, style=style)
    with LiveServer(host=host, port=port) as server:
        server.wait_for_subscriber(wait_s)
        stats = server.stream(frames, speed=speed, max_rate_hz=max_rate_hz)
        server.linger(linger_s)
        return stats
