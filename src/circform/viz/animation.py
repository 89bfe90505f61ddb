"""Animations of a run: MP4 or WebM through the ffmpeg of the ``imageio-ffmpeg`` wheel, GIF through
Pillow.

Each frame shows the robots (triangles along their headings, with their index), fading trails,
the graph edges (or, where the run recorded what each robot saw, the visibility graph of that
instant: a half-edge from ``i`` towards ``j`` when ``i`` sees ``j``), every robot's circle centre
``c_i``, the design circle of radius ``v/|omega0|`` about the mean centre, the simulated time, and
beside them ``|p|`` and the centre spread up to that time.

Speed: the figure is drawn once (axes, ticks, the full metric curves in grey); every frame then
restores that background and draws only the moving artists into the same Agg buffer (blitting),
whose bytes go straight to the encoder. ffmpeg encodes in its own process while the next frame
is drawn. matplotlib's ``pyplot`` is not used (no backend, no window).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from circform.analysis.metrics import circle_centers
from circform.errors import ConfigError, require_positive
from circform.viz.encoding import MIME, FrameWriter, check_output
from circform.viz.figures import robot_triangle
from circform.viz.run_view import RunView, robot_colors, view_of
from circform.viz.sprites import Clock, paste, text_sprite

MAX_TRAIL_POINTS = 160
"""Trails are thinned to at most this many points per robot (a trail of 20 s at 100 Hz would be
2000 segments per robot per frame)."""
MAX_SIDE_PX = 3840
INLINE_MAX_BYTES = 20_000_000
"""Largest video a notebook embeds inline (larger ones are shown as a link)."""
TRAIL_SHADES = 10
"""A trail fades in this many steps of opacity."""


@dataclass(frozen=True)
class AnimationResult:
    """What :func:`animate` wrote: ``frames`` frames at ``fps``, ``duration_s = frames / fps``."""

    path: Path
    frames: int
    fps: float
    duration_s: float
    sim_start_s: float
    sim_end_s: float
    wall_time_s: float

    def _repr_html_(self) -> str:
        """In Jupyter the result plays inline (embedded up to :data:`INLINE_MAX_BYTES`)."""
        import base64
        import html

        mime = MIME[self.path.suffix.lower()]
        if not self.path.is_file() or self.path.stat().st_size > INLINE_MAX_BYTES:
            return f"<a href={html.escape(str(self.path))!r}>{html.escape(str(self.path))}</a>"
        uri = f"data:{mime};base64,{base64.b64encode(self.path.read_bytes()).decode('ascii')}"
        if mime.startswith("image/"):
            return f'<img src="{uri}">'
        return f'<video src="{uri}" controls loop muted playsinline></video>'


def frame_times(
    t: np.ndarray, *, fps: float, speed: float, start: float | None, end: float | None
) -> np.ndarray:
    """Simulated time of every frame: ``start + k * speed / fps`` up to ``end`` (both clipped to
    the recorded span; default the whole run)."""
    fps = _positive("fps", fps)
    speed = _positive("speed", speed)
    t0 = float(t[0]) if start is None else float(start)
    t1 = float(t[-1]) if end is None else float(end)
    if not t[0] - 1e-9 <= t0 <= t[-1] + 1e-9:
        raise ConfigError("start", start, f"must be within the run, {t[0]:g}..{t[-1]:g} s")
    if not t0 < t1 <= t[-1] + 1e-9 and not (t0 == t1 == t[-1]):
        raise ConfigError("end", end, f"must be after start ({t0:g} s) and at most {t[-1]:g} s")
    step = speed / fps
    frames = math.floor((t1 - t0) / step + 1e-9) + 1
    if frames > MAX_FRAMES:  # every frame is drawn and encoded: refuse before the first one
        raise ConfigError(
            "fps",
            fps,
            f"the video would have {frames:,} frames ({t1 - t0:g} s of run at speed {speed:g}), "
            f"at most {MAX_FRAMES:,}: lower --fps, raise --speed or shorten --start..--end",
        )
    return t0 + step * np.arange(int(frames))


MAX_FRAMES = 200_000
"""The most frames one video may have (about 1.9 h at 30 fps)."""


def check_options(
    options: dict[str, Any], *, t_final: float | None = None, batch: int | None = None
) -> None:
    """Reject bad :func:`animate` keywords (``trial``, ``fps``, ``speed``, ``size``, ``start``,
    ``end``, ``trail_s``) before anything is computed (``circform run --animate``): a
    ConfigError naming the option, its value and what is allowed. ``t_final`` and ``batch``,
    when given, are the run's length (s) and trial count to check the window and trial by."""
    get = {"trial": 0, "fps": 30.0, "speed": 10.0, "start": None, "end": None, **options}.get
    parse_size(get("size", (1280, 720)))
    _positive("trail_s", get("trail_s", 20.0))
    if t_final is not None:
        frame_times(
            np.array([0.0, float(t_final)]),
            fps=get("fps"), speed=get("speed"), start=get("start"), end=get("end"),
        )  # fmt: skip
    else:
        _positive("fps", get("fps"))
        _positive("speed", get("speed"))
    trial = get("trial")
    if batch is not None and (
        isinstance(trial, bool) or not isinstance(trial, int) or not 0 <= trial < batch
    ):
        raise ConfigError("trial", trial, f"must be in 0..{batch - 1} (the run has {batch})")


def _positive(name: str, value: Any) -> float:
    return require_positive(name, value)


def parse_size(text: str | tuple[int, int]) -> tuple[int, int]:
    """``"1280x720"``, ``"720p"`` (16:9) or ``(w, h)`` -> ``(w, h)``, even and at least 64 px."""
    if isinstance(text, tuple | list):
        w, h = (int(v) for v in text)
    else:
        s = str(text).strip().lower()
        try:
            if s.endswith("p"):
                h = int(s[:-1])
                w = int(round(h * 16 / 9))
            else:
                w, h = (int(v) for v in s.split("x"))
        except ValueError:
            raise ConfigError("size", text, "expected WIDTHxHEIGHT (1280x720) or 720p") from None
    if not (64 <= w <= MAX_SIDE_PX and 64 <= h <= MAX_SIDE_PX):
        raise ConfigError("size", text, f"each side must be 64..{MAX_SIDE_PX} pixels")
    return w - w % 2, h - h % 2


class FrameRenderer:
    """Draws frames of one trial into an RGBA buffer ``(height, width, 4)``.

    Args:
        view: the trial (:func:`circform.viz.view_of`).
        size: ``(width, height)`` in pixels.
        trail_s: how far back a robot's trail reaches, simulated seconds.
        window: ``(t0, t1)`` the frames span (fixes the axes' limits and the metric axes).
        visible: optional ``(T, N, K)`` bool, which neighbour slots each robot saw at each sample
            (with ``neighbors`` ``(N, K)``): drawn as the visibility graph instead of the graph.
    """

    def __init__(
        self,
        view: RunView,
        *,
        size: tuple[int, int] = (1280, 720),
        trail_s: float = 20.0,
        window: tuple[float, float] | None = None,
        visible: np.ndarray | None = None,
        neighbors: np.ndarray | None = None,
        dpi: float = 100.0,
    ) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection, PolyCollection
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D
        from matplotlib.patches import Circle

        self.view = view
        self.width, self.height = size
        self.trail_s = _positive("trail_s", trail_s)
        t0, t1 = window if window is not None else (float(view.t[0]), float(view.t[-1]))
        self.visible = visible
        self.neighbors = neighbors
        n = view.n
        self.colors = np.array(robot_colors(n))
        scale = self.height / 720.0
        fig = Figure(figsize=(self.width / dpi, self.height / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(fig)
        self.fig = fig
        fs = max(6.0, 9.0 * scale)
        # layout: the arena as large a square as fits on the left, metrics on the right
        left = 0.09 * self.height / self.width
        arena_w = min(0.62, (self.height / self.width) * 0.86)
        ax = fig.add_axes((left, 0.07, arena_w, 0.86))
        side_left = left + arena_w + 0.08
        side_w = max(0.1, 0.96 - side_left)
        ax_p = fig.add_axes((side_left, 0.56, side_w, 0.30))
        ax_s = fig.add_axes((side_left, 0.17, side_w, 0.30), sharex=ax_p)
        self.ax, self.ax_p, self.ax_s = ax, ax_p, ax_s
        fig.suptitle(view.title, fontsize=fs * 1.1)

        k0, k1 = view.index_at(t0), view.index_at(t1)
        span = view.x[k0 : k1 + 1, :, :2]
        centers = view.centers()[k0 : k1 + 1]
        lo = np.minimum(span.min(axis=(0, 1)), centers.min(axis=(0, 1)))
        hi = np.maximum(span.max(axis=(0, 1)), centers.max(axis=(0, 1)))
        mid, half = (lo + hi) / 2, float(np.max(hi - lo)) / 2 * 1.08 + 0.2
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x (m)", fontsize=fs)
        ax.set_ylabel("y (m)", fontsize=fs)
        ax.tick_params(labelsize=fs * 0.9)
        self.robot_size = 0.045 * half

        p = view.order_parameter()
        spread = view.center_spread()
        from matplotlib.ticker import NullFormatter

        tol = view.config.get("convergence", {})
        for a, series, label, key in (
            (ax_p, p, "|p|", "order_parameter_tol"),
            (ax_s, spread, "centre spread (m)", "center_spread_tol_m"),
        ):
            a.semilogy(view.t, np.maximum(series, 1e-12), color="0.82", lw=1.0)
            shown = np.maximum(series[k0 : k1 + 1], 1e-12)
            low = min(float(shown.min()), float(tol.get(key, shown.min())))
            high = max(float(shown.max()), float(tol.get(key, shown.max())))
            a.set_ylim(low / 2, max(high * 2, low * 10))  # at least a decade
            a.yaxis.set_minor_formatter(NullFormatter())
            a.set_ylabel(label, fontsize=fs)
            a.tick_params(labelsize=fs * 0.9)
            a.set_xlim(t0, t1 if t1 > t0 else t0 + 1.0)
            a.grid(alpha=0.3, which="major")
        ax_s.set_xlabel("t (s)", fontsize=fs)
        if "order_parameter_tol" in tol:
            ax_p.axhline(tol["order_parameter_tol"], color="0.5", ls=":", lw=0.8)
        if "center_spread_tol_m" in tol:
            ax_s.axhline(tol["center_spread_tol_m"], color="0.5", ls=":", lw=0.8)
        if view.convergence_time_s is not None:
            for a in (ax_p, ax_s):
                a.axvline(view.convergence_time_s, color="tab:green", lw=0.8, ls="--")
            ax_p.text(
                view.convergence_time_s, 1.02, " converged", transform=ax_p.get_xaxis_transform(),
                color="tab:green", fontsize=fs * 0.85,
            )  # fmt: skip
        self._p, self._spread = np.maximum(p, 1e-12), np.maximum(spread, 1e-12)
        # the growing curves: at most about two points per pixel column of their axes
        columns = max(50, int(2 * side_w * self.width))
        self._curve_idx = np.unique(np.linspace(0, len(view.t) - 1, columns).round().astype(int))

        # moving artists, drawn by hand each frame
        lw = max(0.6, 1.3 * scale)
        self.trails = LineCollection([], linewidths=lw, zorder=2, animated=True)
        self.edges = LineCollection(
            [], linewidths=(0.8 if visible is None else 1.2) * lw, zorder=1, animated=True
        )
        self.edges.set_linestyle((0, (4, 2)) if visible is None else (0, (2, 1.5)))
        self.robots = PolyCollection([], facecolors=self.colors, edgecolors="k", zorder=5)
        self.robots.set_linewidth(0.4)
        self.robots.set_animated(True)
        self.centres = ax.scatter(
            np.zeros(n), np.zeros(n), marker="x", s=30 * scale, c=self.colors, zorder=4,
            lw=lw, animated=True,
        )  # fmt: skip
        self.design = Circle((0, 0), view.radius, fill=False, color="0.25", lw=lw, ls=":")
        self.design.set_animated(True)
        (self.mean,) = ax.plot([], [], "+", color="k", ms=12 * scale, mew=1.6, animated=True)
        self.clock = Clock(fs * 1.2, dpi)
        self.ids = [text_sprite(str(i), fs * 0.9, dpi=dpi) for i in range(n)] if n <= 30 else []
        for artist in (self.trails, self.edges, self.robots):
            ax.add_collection(artist)
        ax.add_patch(self.design)
        (self.p_line,) = ax_p.plot([], [], color="tab:blue", lw=lw, animated=True)
        (self.s_line,) = ax_s.plot([], [], color="tab:orange", lw=lw, animated=True)
        self.p_dot = ax_p.axvline(t0, color="k", lw=0.6, animated=True)
        self.s_dot = ax_s.axvline(t0, color="k", lw=0.6, animated=True)
        legend = [
            Line2D([], [], color="0.4", ls="--" if visible is None else ":", label=(
                "graph edge" if visible is None else "i sees j (half-edge from i)")),
            Line2D([], [], color="0.3", marker="x", ls="none", label="circle centre $c_i$"),
            Line2D([], [], color="k", marker="+", ls="none", label="mean centre"),
            Line2D([], [], color="0.25", ls=":", label=f"design circle r = {view.radius:g} m"),
        ]  # fmt: skip
        fig.legend(
            handles=legend, loc="lower left", bbox_to_anchor=(side_left, 0.0), ncol=2,
            fontsize=fs * 0.85, frameon=False,
        )  # fmt: skip
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(fig.bbox)
        self._sample_dt = float(np.median(np.diff(view.t))) if len(view.t) > 1 else 1.0

    # -- one frame ---------------------------------------------------------------------------

    def _trail_segments(self, when: float, state: np.ndarray) -> tuple[list, np.ndarray]:
        """Each robot's trail over the last ``trail_s`` as :data:`TRAIL_SHADES` polylines whose
        opacity falls with age (one path per shade: fast to build and to draw)."""
        view = self.view
        k1 = int(np.searchsorted(view.t, when, side="right"))
        k0 = int(np.searchsorted(view.t, when - self.trail_s, side="left"))
        stride = max(1, -(-(k1 - k0) // MAX_TRAIL_POINTS))
        idx = np.arange(k0, k1, stride)
        pts = np.concatenate([view.x[idx, :, :2], state[None, :, :2]], axis=0)  # (L, N, 2)
        if len(pts) < 2:
            return [], np.zeros((0, 4))
        ages = np.concatenate([when - view.t[idx], [0.0]])
        cuts = np.unique(np.linspace(0, len(pts) - 1, TRAIL_SHADES + 1).round().astype(int))
        segs, rgba = [], []
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            alpha = 0.9 * float(np.clip(1.0 - ages[(a + b) // 2] / self.trail_s, 0.06, 1.0))
            for i in range(self.view.n):
                segs.append(pts[a : b + 1, i])
                rgba.append((*self.colors[i][:3], alpha))
        return segs, np.array(rgba)

    def _edge_segments(self, when: float, state: np.ndarray) -> tuple[np.ndarray, Any]:
        """Graph edges, or half-edges ``i -> j`` (in ``i``'s colour) of what ``i`` saw at the
        last sample at or before ``when``."""
        if self.visible is None:
            return state[self.view.edges][..., :2], "0.55"
        k = int(np.searchsorted(self.view.t, when + 1e-9, side="right")) - 1
        seen = self.visible[min(max(k, 0), len(self.visible) - 1)]  # (N, K)
        i, slot = np.nonzero(seen)
        j = self.neighbors[i, slot]
        start = state[i, :2]
        end = start + 0.5 * (state[j, :2] - start)  # mutual sight: a full line in two colours
        rgba = self.colors[i].copy()
        rgba[:, 3] = 0.8
        return np.stack([start, end], axis=1), rgba

    def render(self, when: float, state: np.ndarray) -> np.ndarray:
        """Draw the frame at simulated time ``when`` with robot states ``state`` ``(N, 3)``;
        returns the canvas's RGBA buffer ``(height, width, 4)`` (a view, valid until the next
        call)."""
        view, ax = self.view, self.ax
        self.canvas.restore_region(self.background)
        segs, rgba = self._trail_segments(when, state)
        self.trails.set_segments(segs)
        self.trails.set_color(rgba)
        edges, edge_colors = self._edge_segments(when, state)
        self.edges.set_segments(edges)
        self.edges.set_color(edge_colors)
        size = self.robot_size
        self.robots.set_verts([robot_triangle(px, py, th, size) for px, py, th in state])
        centres = circle_centers(state, view.v, view.omega0)
        mean = centres.mean(axis=0)
        self.centres.set_offsets(centres)
        self.design.set_center(mean)
        self.mean.set_data([mean[0]], [mean[1]])
        k = int(np.searchsorted(view.t, when, side="right"))
        idx = self._curve_idx[self._curve_idx < k]
        if k > 0 and (len(idx) == 0 or idx[-1] != k - 1):
            idx = np.append(idx, k - 1)  # the curve reaches the current sample
        self.p_line.set_data(view.t[idx], self._p[idx])
        self.s_line.set_data(view.t[idx], self._spread[idx])
        self.p_dot.set_xdata([when, when])
        self.s_dot.set_xdata([when, when])
        for artist in (self.edges, self.trails, self.design, self.centres, self.mean,
                       self.robots):  # fmt: skip
            ax.draw_artist(artist)
        for a, line, cursor in ((self.ax_p, self.p_line, self.p_dot),
                                (self.ax_s, self.s_line, self.s_dot)):  # fmt: skip
            a.draw_artist(line)
            a.draw_artist(cursor)
        frame = np.asarray(self.canvas.buffer_rgba())
        box = self.ax.bbox
        self.clock.paste(frame, f"t = {when:.1f} s", int(box.x0) + 8, int(self.height - box.y1) + 8)
        if self.ids:
            pix = self.ax.transData.transform(state[:, :2] + 0.7 * size)
            for sprite, (px, py) in zip(self.ids, pix, strict=True):
                paste(frame, sprite, int(px), int(self.height - py) - sprite.shape[0])
        return frame

    def close(self) -> None:
        self.fig.clear()


def iter_frames(renderer: FrameRenderer, view: RunView, times: np.ndarray) -> Iterator[np.ndarray]:
    """The RGBA frames at ``times`` (each a view of the renderer's buffer)."""
    states = view.states_at(times)
    for when, state in zip(times, states, strict=True):
        yield renderer.render(float(when), state)


def animate(
    traj: Any,
    out: str | Path,
    *,
    trial: int = 0,
    fps: float = 30.0,
    speed: float = 10.0,
    size: str | tuple[int, int] = (1280, 720),
    start: float | None = None,
    end: float | None = None,
    trail_s: float = 20.0,
    compact: bool = False,
    progress: bool = False,
    workers: int = 1,
) -> AnimationResult:
    """Render trial ``trial`` of ``traj`` to ``out`` (``.mp4``, ``.webm`` or ``.gif``).

    Args:
        fps: frames per second of the video.
        speed: simulated seconds per second of video (10: a 200 s run lasts 20 s).
        size: ``(width, height)``, ``"1280x720"`` or ``"720p"``.
        start, end: the simulated time window, s (default: the whole run).
        trail_s: trail length, simulated seconds.
        compact: a smaller MP4 (x264 ``veryfast`` instead of ``ultrafast``; about a third of the
            size, slower to encode), as the report embeds.
        progress: a progress line on stderr.
        workers: processes drawing the frames (MP4/WebM; default 1): each draws and encodes a
            contiguous part, and the parts are joined without re-encoding. Measured on this
            shared 2-core machine two were slower than one (docs/VIZ.md), hence the default.

    Returns:
        An :class:`AnimationResult` (frames written, duration).
    """
    from circform.progress import Progress

    started = time.perf_counter()
    path = check_output(out)
    size = parse_size(size)
    times = frame_times(view_of(traj, trial).t, fps=fps, speed=speed, start=start, end=end)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.partial{path.suffix}")
    if path.suffix.lower() == ".gif":  # Pillow writes a GIF in one process
        workers = 1
    parts = np.array_split(np.arange(len(times)), max(1, min(int(workers), len(times))))
    job = _Part(traj, trial, times, size, trail_s, float(fps), compact, parts[0])
    renderer, view = job.renderer()
    segments = [tmp] if len(parts) == 1 else [_segment(tmp, k) for k in range(len(parts))]
    bar = Progress(len(times), enabled=progress, label="animate", unit="frames")
    helpers: list[Any] = []
    try:
        for part, seg in zip(parts[1:], segments[1:], strict=True):
            helpers.append(_start_part(job.other(part), seg))
        job.render(segments[0], renderer, view, bar, scale=len(parts))
        for proc, seg in zip(helpers, segments[1:], strict=True):
            proc.join()
            if proc.exitcode != 0:
                raise RuntimeError(f"animate: the process drawing {seg.name} failed")
        if len(parts) > 1:
            join_segments(segments, tmp)
    except BaseException:
        for proc in helpers:
            if proc.is_alive():
                proc.kill()
                proc.join()
        tmp.unlink(missing_ok=True)
        raise
    finally:
        bar.close()
        renderer.close()
        for seg in segments if len(parts) > 1 else []:
            seg.unlink(missing_ok=True)
    tmp.replace(path)
    return AnimationResult(
        path=path,
        frames=len(times),
        fps=float(fps),
        duration_s=len(times) / float(fps),
        sim_start_s=float(times[0]),
        sim_end_s=float(times[-1]),
        wall_time_s=time.perf_counter() - started,
    )


@dataclass(frozen=True, eq=False)
class _Part:
    """Frames ``indices`` of a video, drawn and encoded by one process into a segment."""

    traj: Any
    trial: int
    times: np.ndarray
    size: tuple[int, int]
    trail_s: float
    fps: float
    compact: bool
    indices: np.ndarray

    def other(self, indices: np.ndarray) -> _Part:
        return _Part(self.traj, self.trial, self.times, self.size, self.trail_s, self.fps,
                     self.compact, indices)  # fmt: skip

    def renderer(self) -> tuple[FrameRenderer, RunView]:
        view = view_of(self.traj, self.trial)
        visible, neighbors = visibility_of(self.traj, self.trial)
        window = (float(self.times[0]), float(self.times[-1]))  # the whole video's axes
        renderer = FrameRenderer(
            view, size=self.size, trail_s=self.trail_s, window=window, visible=visible,
            neighbors=neighbors,
        )  # fmt: skip
        return renderer, view

    def render(self, out: Path, renderer: Any, view: Any, bar: Any = None, scale: int = 1) -> None:
        writer = FrameWriter(out, self.size, self.fps, compact=self.compact)
        try:
            frames = iter_frames(renderer, view, self.times[self.indices])
            for k, frame in enumerate(frames):
                writer.write(frame)
                if bar is not None:
                    bar.update(min(len(self.times), (k + 1) * scale))
            writer.close()
        except BaseException:
            writer.abort()
            out.unlink(missing_ok=True)
            raise


def _draw_part(part: _Part, out: Path, parent: int) -> None:
    """A helper process: draw and encode ``part`` into ``out`` (it dies with its parent)."""
    from circform.sweep.executors import die_with_parent

    die_with_parent(parent)
    renderer, view = part.renderer()
    try:
        part.render(out, renderer, view)
    finally:
        renderer.close()


def _start_part(part: _Part, out: Path) -> Any:
    """Start the process drawing ``part``: forked when this process has one thread (cheap),
    else spawned (a fork of a process with other threads, e.g. a live server's, may deadlock)."""
    import multiprocessing

    try:
        single = len(os.listdir("/proc/self/task")) == 1
    except OSError:  # pragma: no cover - no /proc
        single = False
    ctx = multiprocessing.get_context("fork" if single else "spawn")
    proc = ctx.Process(target=_draw_part, args=(part, out, os.getpid()), daemon=True)
    proc.start()
    return proc


def _segment(tmp: Path, k: int) -> Path:
    return tmp.with_name(f"{tmp.stem}.seg{k}{tmp.suffix}")


def join_segments(segments: list[Path], out: Path) -> None:
    """Concatenate video segments of one encoding into ``out`` without re-encoding (ffmpeg's
    concat demuxer, stream copy)."""
    import subprocess

    import imageio_ffmpeg

    listing = out.with_name(f"{out.name}.segments.txt")
    quoted = [str(seg.resolve()).replace("'", "'\\''") for seg in segments]
    listing.write_text("".join(f"file '{q}'\n" for q in quoted))
    cmd = [
        imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", "-f", "concat", "-safe", "0",
        "-i", str(listing), "-c", "copy",
        *(["-movflags", "+faststart"] if out.suffix.lower() == ".mp4" else []), str(out),
    ]  # fmt: skip
    try:
        done = subprocess.run(cmd, capture_output=True, text=True)
    finally:
        listing.unlink(missing_ok=True)
    if done.returncode != 0:
        raise RuntimeError(f"animate: joining the video parts failed: {done.stderr.strip()}")


def visibility_of(traj: Any, trial: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``(visible (T, N, K) bool, neighbours (N, K))`` when the run recorded what each robot saw
    (limited sensing), else ``(None, None)``: then the graph is drawn."""
    reader = getattr(traj, "visibility", None)
    if reader is None:
        return None, None
    return reader(trial)
