"""Frames to a file: MP4 (H.264) and WebM (VP9) through the ffmpeg binary of the
``imageio-ffmpeg`` wheel, fed through a pipe; GIF through Pillow."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from circform.errors import ConfigError, MissingExtraError

FORMATS = {".mp4": "libx264", ".webm": "libvpx-vp9", ".gif": "gif"}
"""Output suffixes and their encoders."""
MIME = {".mp4": "video/mp4", ".webm": "video/webm", ".gif": "image/gif", ".png": "image/png"}
"""Media types of the outputs (for data URIs and notebooks)."""


class FrameWriter:
    """Frames to a file: ffmpeg (MP4 H.264, WebM VP9) through a pipe, or GIF through Pillow.

    ``compact``: H.264 at x264's ``veryfast`` preset (about a third of the size, the encoder
    about 2.5x slower) instead of ``ultrafast`` (the encoder never the bottleneck)."""

    def __init__(
        self, path: Path, size: tuple[int, int], fps: float, *, compact: bool = False
    ) -> None:
        self.path, self.size, self.fps = path, size, fps
        self.kind = path.suffix.lower()
        self._frames: list[Any] = []
        self._palette: Any = None
        self._gen: Any = None
        if self.kind in (".mp4", ".webm"):
            try:
                import imageio_ffmpeg
            except ImportError:
                raise MissingExtraError(
                    "animations as MP4/WebM (imageio-ffmpeg)", "video"
                ) from None
            params = (
                ["-preset", "veryfast" if compact else "ultrafast", "-crf", "23",
                 "-movflags", "+faststart"]
                if self.kind == ".mp4"
                else ["-deadline", "realtime", "-cpu-used", "8", "-b:v", "0", "-crf", "36",
                      "-row-mt", "1"]
            )  # fmt: skip
            self._gen = imageio_ffmpeg.write_frames(
                str(path), size, pix_fmt_in="rgba", fps=fps, codec=FORMATS[self.kind],
                quality=None, macro_block_size=2, output_params=params,
                ffmpeg_log_level="error",
            )  # fmt: skip
            self._gen.send(None)

    def write(self, rgba: np.ndarray) -> None:
        if self._gen is not None:
            self._gen.send(memoryview(rgba).cast("B"))  # no copy: the buffer goes to the pipe
            return
        from PIL import Image

        image = Image.fromarray(np.ascontiguousarray(rgba[..., :3]), "RGB")
        if self._palette is None:  # one adaptive palette from the first frame, reused
            self._palette = image.quantize(colors=255, method=Image.Quantize.MEDIANCUT)
        self._frames.append(image.quantize(palette=self._palette, dither=Image.Dither.NONE))

    def close(self) -> None:
        if self._gen is not None:
            self._gen.close()
            self._gen = None
            return
        if self._frames:
            first, rest = self._frames[0], self._frames[1:]
            first.save(
                self.path, save_all=True, append_images=rest, loop=0,
                duration=1000.0 / self.fps, optimize=False, disposal=1,
            )  # fmt: skip
            self._frames = []

    def abort(self) -> None:
        if self._gen is not None:
            try:
                self._gen.close()
            except Exception:  # noqa: BLE001 - the encoder may already be gone
                pass
            self._gen = None
        self._frames = []


def write_video(
    path: Path,
    frames: Iterable[np.ndarray],
    size: tuple[int, int],
    fps: float,
    *,
    count: int,
    compact: bool = False,
    progress: bool = False,
    label: str = "animate",
) -> None:
    """Write ``count`` RGBA ``frames`` to ``path`` through a :class:`FrameWriter`, atomically: into
    a hidden ``.NAME.partial`` file beside it, renamed to ``path`` once the encoder closed. On any
    failure (or Ctrl-C) the partial file is removed and ``path`` is left as it was. ``progress``:
    a progress line ``label`` on stderr."""
    from circform.progress import Progress

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.partial{path.suffix}")
    writer = FrameWriter(tmp, size, float(fps), compact=compact)
    bar = Progress(count, enabled=progress, label=label, unit="frames")
    try:
        for k, frame in enumerate(frames):
            writer.write(frame)
            bar.update(k + 1)
        writer.close()
    except BaseException:
        writer.abort()
        tmp.unlink(missing_ok=True)
        raise
    finally:
        bar.close()
    tmp.replace(path)


def check_output(path: str | Path) -> Path:
    """The output path, its suffix one of :data:`FORMATS` and its folder creatable."""
    from circform.outputs import check_file_target

    path = check_file_target(path)
    if path.suffix.lower() not in FORMATS:
        allowed = ", ".join(FORMATS)
        raise ConfigError("out", str(path), f"unknown video format; allowed suffixes: {allowed}")
    if path.suffix.lower() in (".mp4", ".webm"):
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise MissingExtraError("animations as MP4/WebM (imageio-ffmpeg)", "video") from None
    return path
