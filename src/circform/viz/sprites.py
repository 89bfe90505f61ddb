"""Text drawn once and pasted into frames: matplotlib's text layout costs milliseconds a call, a
paste of a small RGBA sprite microseconds."""

from __future__ import annotations

import numpy as np


def text_sprite(
    text: str, fontsize: float, *, dpi: float, family: str = "sans-serif", color: str = "black"
) -> np.ndarray:
    """``(h, w, 4)`` uint8 RGBA image of ``text`` on a transparent background, cropped to its ink
    (drawn once, then pasted into frames: matplotlib's text layout costs milliseconds a call)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    side = max(8, int(fontsize * dpi / 72 * (len(text) + 2)))
    fig = Figure(figsize=(side / dpi, 2.2 * fontsize / 72), dpi=dpi)
    fig.patch.set_alpha(0.0)
    canvas = FigureCanvasAgg(fig)
    fig.text(0.0, 0.25, text, fontsize=fontsize, family=family, color=color)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba()).copy()
    ink = np.nonzero(rgba[..., 3])
    if len(ink[0]) == 0:
        return np.zeros((1, 1, 4), dtype=np.uint8)
    return rgba[: ink[0].max() + 1, : ink[1].max() + 1]  # keep the baseline cell: top-left origin


def paste(frame: np.ndarray, sprite: np.ndarray, left: int, top: int) -> None:
    """Alpha-composite ``sprite`` (straight RGBA) onto ``frame`` at pixel ``(left, top)``,
    clipped to the frame."""
    h, w = sprite.shape[:2]
    fh, fw = frame.shape[:2]
    x0, y0 = max(left, 0), max(top, 0)
    x1, y1 = min(left + w, fw), min(top + h, fh)
    if x0 >= x1 or y0 >= y1:
        return
    src = sprite[y0 - top : y1 - top, x0 - left : x1 - left]
    dst = frame[y0:y1, x0:x1, :3]
    alpha = src[..., 3:4].astype(np.uint16)
    dst[:] = ((src[..., :3] * alpha + dst * (255 - alpha) + 127) // 255).astype(np.uint8)


class Clock:
    """Pastes ``t = 123.4 s`` from per-character sprites of a monospace font."""

    CHARS = "0123456789.-ts= "

    def __init__(self, fontsize: float, dpi: float) -> None:
        cells = {c: text_sprite(c if c != " " else "0", fontsize, dpi=dpi, family="monospace")
                 for c in self.CHARS}  # fmt: skip
        self.height = max(cell.shape[0] for cell in cells.values())
        self.advance = max(cell.shape[1] for cell in cells.values()) + 1
        self.cells = {}
        for c, cell in cells.items():
            full = np.zeros((self.height, self.advance, 4), dtype=np.uint8)
            if c != " ":
                full[: cell.shape[0], : cell.shape[1]] = cell
            self.cells[c] = full

    def paste(self, frame: np.ndarray, text: str, left: int, top: int) -> None:
        for k, c in enumerate(text):
            paste(frame, self.cells.get(c, self.cells[" "]), left + k * self.advance, top)
