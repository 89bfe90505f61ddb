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
from circform.scene.model import SceneFrame, SceneStyle, trajectory_frames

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
        speed = check_speed(speed)
        if not (max_rate_hz > 0 and math.isfinite(max_rate_hz)):
            raise ConfigError("max_rate_hz", max_rate_hz, "must be a finite number > 0")
        min_gap = 1.0 / max_rate_hz
        started = time.monotonic()
        last_sent = -math.inf
        t0: float | None = None
        count = sent = 0
        last: SceneFrame | None = None
        last_published = False
        for frame in frames:
            count += 1
            t0 = frame.t if t0 is None else t0
            if math.isfinite(speed):
                wait = started + (frame.t - t0) / speed - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            last = frame
            now = time.monotonic()
            if now - last_sent < min_gap:
                last_published = False
                continue
            self.publish(frame)
            sent, last_sent, last_published = sent + 1, now, True
        if last is not None and not last_published:
            self.publish(last)
            sent += 1
        return LiveStats(
            frames=count,
            sent=sent,
            wall_s=time.monotonic() - started,
            subscribed=self.subscriptions.count > 0,
        )

    def close(self) -> None:
        """Stop the server (clients see the connection close)."""
        self.channels.close()
        self.server.stop()

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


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
