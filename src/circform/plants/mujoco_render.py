"""A run as a MuJoCo scene on video: ``circform run CONFIG --render out.mp4``.

The robots of the run's MuJoCo model (rebuilt from the trajectory's ``plant`` record: the same
bodies) are placed at the recorded poses, interpolated at each frame's time, and drawn by
MuJoCo's offscreen renderer from an overhead camera that holds every robot of the run. Offscreen
rendering needs an OpenGL context without a window: EGL (``MUJOCO_GL=egl``, the default set
here before MuJoCo is first imported). Where it is missing, :func:`offscreen_available` says why
and the CLI skips the video with one line.

Frames go to the video writer of :mod:`circform.viz.encoding` (ffmpeg from ``imageio-ffmpeg``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from circform.errors import ConfigError
from circform.plants.mujoco_model import (
    MujocoSettings,
    RobotBody,
    build_model,
    import_mujoco,
    overhead_camera,
)


@dataclass(frozen=True)
class RenderResult:
    """What :func:`render_run` wrote."""

    path: Path
    frames: int
    fps: float
    wall_time_s: float


def offscreen_available() -> str | None:
    """None where MuJoCo can render offscreen here, else the reason it cannot (one line)."""
    mujoco = import_mujoco()
    try:
        model = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
        with mujoco.Renderer(model, 16, 16) as renderer:
            renderer.render()
    except Exception as exc:  # noqa: BLE001 - any GL failure means: no offscreen rendering
        text = " ".join(str(exc).split()) or type(exc).__name__
        return f"offscreen rendering unavailable (MUJOCO_GL=egl): {text}"
    return None


def body_of(traj: Any) -> tuple[RobotBody, MujocoSettings]:
    """The robot and simulator settings a trajectory's MuJoCo plant ran with."""
    plant = dict(traj.config.get("plant", {}))
    if plant.get("kind") != "mujoco":
        raise ConfigError(
            "plant.kind", plant.get("kind"), "--render draws MuJoCo bodies: needs 'mujoco'"
        )
    body = dict(plant.pop("body"))
    body["inertia_kgm2"] = tuple(body["inertia_kgm2"])
    plant.pop("kind")
    return RobotBody(**body), MujocoSettings(**plant)


def render_run(
    traj: Any,
    out: str | Path,
    *,
    trial: int = 0,
    fps: float = 30.0,
    speed: float = 10.0,
    size: tuple[int, int] = (960, 720),
    progress: bool = False,
) -> RenderResult:
    """Render trial ``trial`` of a MuJoCo run to ``out`` (``.mp4`` or ``.webm``).

    Args:
        fps: frames per second of the video.
        speed: simulated seconds per second of video.
        size: ``(width, height)`` in pixels (at most 1920 each).
    """
    from circform.viz.animation import frame_times
    from circform.viz.encoding import check_output, write_video
    from circform.viz.run_view import view_of

    started = time.perf_counter()
    path = check_output(out)
    if path.suffix.lower() == ".gif":
        raise ConfigError("render", str(path), "a MuJoCo video is .mp4 or .webm")
    width, height = (int(v) for v in size)
    if not (16 <= width <= 1920 and 16 <= height <= 1920):
        raise ConfigError("render.size", size, "each side in 16..1920 pixels")
    mujoco = import_mujoco()
    body, settings = body_of(traj)
    view = view_of(traj, trial)
    times = frame_times(view.t, fps=fps, speed=speed, start=None, end=None)
    states = view.states_at(times)
    model = build_model(traj.n, body, settings)
    data = mujoco.MjData(model)
    free = [
        model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"robot{i}")]
        for i in range(traj.n)
    ]
    xy = view.x[..., :2].reshape(-1, 2)
    low, high = xy.min(axis=0), xy.max(axis=0)
    extent = float(max(high - low) + 4 * body.footprint_radius_m) * max(1.0, width / height)
    camera = overhead_camera(mujoco, tuple((low + high) / 2), extent)
    rgba = np.full((height, width, 4), 255, dtype=np.uint8)

    def frames(renderer: Any) -> Iterator[np.ndarray]:
        for state in states:
            for i, adr in enumerate(free):
                px, py, th = state[i]
                data.qpos[adr : adr + 7] = (
                    px, py, body.wheel_radius_m, math.cos(th / 2), 0, 0, math.sin(th / 2)
                )  # fmt: skip
            mujoco.mj_kinematics(model, data)
            renderer.update_scene(data, camera=camera)
            rgba[..., :3] = renderer.render()
            yield rgba

    with mujoco.Renderer(model, height, width) as renderer:
        write_video(
            path, frames(renderer), (width, height), fps, count=len(times),
            progress=progress, label="render",
        )  # fmt: skip
    return RenderResult(path, len(times), float(fps), time.perf_counter() - started)
