"""Benchmark: render the paper's Fig. 8 run (200 s) as an MP4 at 720p, 30 frames/s, 10x speed-up.

    python bench/animate.py              # 3 repeats after a warm-up
    python bench/animate.py --repeat 5 --out /tmp/fig8.mp4

Target (issue 11): under 20 s of wall time on 2 cores. Prints the wall time of each repeat with
the machine's load average, min / median / max, and where the time goes: drawing the frames
(matplotlib into the Agg buffer, measured alone without an encoder) against the whole render
(drawing + piping to ffmpeg, which encodes in its own process). The last line reads::

    animate_fig8_720p_s=<median> frames=601 target_s=20 load=<1-min load average>
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def load() -> str:
    return f"{os.getloadavg()[0]:.2f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None, help="keep the video here")
    parser.add_argument(
        "--workers", type=int, default=1, help="processes drawing the video (default 1)"
    )
    args = parser.parse_args(argv)

    from circform.config import RunConfig, run_config
    from circform.viz.animation import FrameRenderer, animate, frame_times, iter_frames
    from circform.viz.run_view import view_of

    traj = run_config(RunConfig.from_toml(ROOT / "examples" / "paper" / "fig8.toml"))
    workers = args.workers
    print(
        f"fig8: {traj.t[-1]:g} s simulated, {len(traj.t)} samples; load {load()} (2 cores); "
        f"{workers} drawing process(es)"
    )
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp) / "fig8.mp4"
        warm = animate(traj, out, fps=30, speed=10, size=(1280, 720), end=20.0)  # warm-up
        print(f"warm-up: {warm.frames} frames in {warm.wall_time_s:.2f} s")
        walls = []
        for k in range(args.repeat):
            before = load()
            result = animate(traj, out, fps=30, speed=10, size=(1280, 720), workers=args.workers)
            walls.append(result.wall_time_s)
            print(
                f"repeat {k + 1}: {result.frames} frames ({result.duration_s:.2f} s of video) in "
                f"{result.wall_time_s:.2f} s, {result.frames / result.wall_time_s:.1f} frames/s; "
                f"load {before} -> {load()}"
            )
        view = view_of(traj)
        times = frame_times(view.t, fps=30, speed=10, start=None, end=None)
        renderer = FrameRenderer(view, size=(1280, 720))
        draw_load = load()
        started = time.perf_counter()
        for _ in iter_frames(renderer, view, times):
            pass
        drawing = time.perf_counter() - started
        renderer.close()
        size_mb = out.stat().st_size / 1e6
    median = statistics.median(walls)
    rest = median - drawing
    share = (
        f"the encoder and the pipe add {rest:.2f} s to the median"
        if rest > 0
        else "encoding overlapped the drawing entirely"
    )
    print(
        f"wall s: min {min(walls):.2f} median {median:.2f} max {max(walls):.2f}; drawing alone "
        f"(no encoder, load {draw_load}) {drawing:.2f} s ({1000 * drawing / len(times):.1f} "
        f"ms/frame); {share}; video {size_mb:.1f} MB"
    )
    print(f"animate_fig8_720p_s={median:.2f} frames={len(times)} target_s=20 load={load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
