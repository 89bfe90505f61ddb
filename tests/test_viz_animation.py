"""Animations: frame counts and durations of MP4/WebM/GIF, robots drawn where they are, the
visibility half-edges, options and their errors, the CLI."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from circform.cli.main import main  # noqa: E402
from circform.errors import ConfigError  # noqa: E402
from circform.viz.animation import (  # noqa: E402
    FrameRenderer,
    animate,
    check_output,
    frame_times,
    iter_frames,
    parse_size,
)
from circform.viz.run_view import robot_colors, view_of  # noqa: E402
from tests.viz_support import balanced_circle, parked  # noqa: E402


def test_frame_times_follow_fps_speed_and_window():
    t = np.arange(0.0, 200.05, 0.1)
    times = frame_times(t, fps=30, speed=10, start=None, end=None)
    assert len(times) == 601  # 200 s at 10x is 20 s of video: 600 intervals + the first frame
    assert times[1] - times[0] == pytest.approx(1 / 3)
    assert times[-1] == pytest.approx(200.0)
    window = frame_times(t, fps=10, speed=1, start=10.0, end=20.0)
    assert len(window) == 101 and window[0] == 10.0 and window[-1] == pytest.approx(20.0)
    with pytest.raises(ConfigError, match="fps"):
        frame_times(t, fps=0, speed=1, start=None, end=None)
    with pytest.raises(ConfigError, match="end"):
        frame_times(t, fps=10, speed=1, start=50.0, end=40.0)
    with pytest.raises(ConfigError, match="start"):
        frame_times(t, fps=10, speed=1, start=300.0, end=None)


def test_sizes_and_outputs_are_checked(tmp_path):
    assert parse_size("720p") == (1280, 720)
    assert parse_size("641x361") == (640, 360)  # even sides for yuv420
    with pytest.raises(ConfigError, match="size"):
        parse_size("big")
    with pytest.raises(ConfigError, match="allowed suffixes: .mp4, .webm, .gif"):
        check_output(tmp_path / "run.avi")
    with pytest.raises(ConfigError, match="is a folder"):
        check_output(tmp_path)
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError, match="is a file, not a folder"):
        check_output(tmp_path / "file" / "run.mp4")


def _pixel(renderer, frame, xy):
    px, py = renderer.ax.transData.transform(xy)
    return frame[int(round(renderer.height - py)), int(round(px)), :3].astype(float) / 255


def _darkest(renderer, frame, xy, radius=3):
    """The darkest pixel within ``radius`` pixels of ``xy`` (a line is one or two pixels wide)."""
    px, py = renderer.ax.transData.transform(xy)
    r, c = int(round(renderer.height - py)), int(round(px))
    patch = frame[r - radius : r + radius + 1, c - radius : c + radius + 1, :3].reshape(-1, 3)
    return patch[np.argmin(patch.astype(int).sum(axis=1))].astype(float) / 255


def test_frames_draw_each_robot_at_its_position_in_its_colour():
    pos = np.array([[-1.0, -0.5], [0.8, 0.6], [0.2, -0.9]])
    heads = np.array([0.0, np.pi / 2, -np.pi])
    view = view_of(parked(pos, heads))
    renderer = FrameRenderer(view, size=(640, 360))
    frame = renderer.render(5.0, view.x[5]).copy()
    colors = robot_colors(3)
    for i, (px, py) in enumerate(pos):
        inside = (px - 0.3 * renderer.robot_size * np.cos(heads[i]),
                  py - 0.3 * renderer.robot_size * np.sin(heads[i]))  # fmt: skip
        assert np.allclose(_pixel(renderer, frame, inside), colors[i][:3], atol=0.03)
    # a point far from every robot, trail and edge stays background white
    assert np.allclose(_pixel(renderer, frame, (-0.6, -1.6)), 1.0, atol=0.01)
    # moving the robots moves the pixels: the old place of robot 1 is no longer its colour
    moved = view.x[5].copy()
    moved[1, :2] = [-0.5, 0.8]
    frame2 = renderer.render(6.0, moved)
    assert not np.allclose(_pixel(renderer, frame2, pos[1]), colors[1][:3], atol=0.1)
    renderer.close()


def test_visibility_half_edges_are_drawn_from_the_observer():
    pos = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.2]])
    view = view_of(parked(pos, np.zeros(3)))
    neighbors = np.array([[1, 2], [0, 2], [0, 1]])
    visible = np.zeros((len(view.t), 3, 2), dtype=bool)
    visible[:, 0, 0] = True  # robot 0 sees robot 1; nobody sees anybody else
    renderer = FrameRenderer(view, size=(640, 360), visible=visible, neighbors=neighbors)
    frame = renderer.render(3.0, view.x[3])
    colors = robot_colors(3)
    # on the half of the segment 0 -> 1 nearest robot 0: its colour; on the other half: nothing
    near0 = _darkest(renderer, frame, (-0.5, 0.0))
    near1 = _darkest(renderer, frame, (0.5, 0.0))
    # robot 0's colour over white (the line is drawn at 80 % opacity, antialiased)
    colour = np.array(colors[0][:3])
    share = float(np.dot(1.0 - near0, 1.0 - colour) / np.dot(1.0 - colour, 1.0 - colour))
    assert share > 0.5
    assert np.allclose(near0, 1.0 - share * (1.0 - colour), atol=0.04)
    assert np.allclose(near1, 1.0, atol=0.02)
    assert np.allclose(_pixel(renderer, frame, (-0.5, 0.6)), 1.0, atol=0.02)  # no 0 -> 2 edge
    renderer.close()


@pytest.mark.parametrize("suffix", [".mp4", ".webm"])
def test_video_has_the_frames_and_duration_asked_for(tmp_path, suffix):
    ffmpeg = pytest.importorskip("imageio_ffmpeg")
    traj = balanced_circle(4, t_final=10.0)
    out = tmp_path / f"run{suffix}"
    result = animate(traj, out, fps=10, speed=5, size=(320, 240))
    assert result.frames == 21 and result.duration_s == pytest.approx(2.1)
    frames, seconds = ffmpeg.count_frames_and_secs(str(out))
    assert frames == 21 and seconds == pytest.approx(2.1, abs=0.05)
    reader = ffmpeg.read_frames(str(out))
    meta = next(reader)
    assert tuple(meta["size"]) == (320, 240)
    first = np.frombuffer(next(reader), dtype=np.uint8).reshape(240, 320, 3)
    assert first.std() > 10  # not a blank frame
    reader.close()
    assert not list(tmp_path.glob(".*partial*"))  # the temporary file was renamed into place


def test_gif_frames_and_durations(tmp_path):
    from PIL import Image

    traj = balanced_circle(3, t_final=4.0)
    out = tmp_path / "run.gif"
    result = animate(traj, out, fps=10, speed=2, size="320x180")
    assert result.frames == 21
    with Image.open(out) as gif:
        assert gif.n_frames == 21 and gif.size == (320, 180)
        total = 0
        for k in range(gif.n_frames):
            gif.seek(k)
            total += gif.info["duration"]
    assert total == pytest.approx(2100, abs=21)  # 21 frames of 100 ms


def test_cli_animate_and_errors(tmp_path, capsys):
    traj = balanced_circle(3, t_final=6.0)
    run_dir = tmp_path / "run"
    traj.save(run_dir / "trajectory.npz")
    gif = tmp_path / "out.gif"
    code = main(["animate", str(run_dir), "--out", str(gif), "--fps", "5", "--speed", "3",
                 "--size", "160x120", "--start", "1", "--end", "4", "--quiet"])  # fmt: skip
    assert code == 0
    assert "6 frames at 5 fps (1.20 s), t = 1..4 s" in capsys.readouterr().out
    assert main(["animate", str(tmp_path / "missing"), "--out", str(gif)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not found" in err
    assert main(["animate", str(run_dir), "--out", str(gif), "--trial", "3"]) == 2
    assert "trial: got 3" in capsys.readouterr().err


def test_run_animate_checks_its_file_before_simulating(tmp_path, capsys):
    from tests.conftest import PAPER

    out = tmp_path / "out"
    code = main(["run", str(PAPER / "fig6.toml"), "--out", str(out), "--animate",
                 str(tmp_path / "x.avi"), "--quiet"])  # fmt: skip
    assert code == 2
    assert "x.avi" in capsys.readouterr().err
    assert not (out / "trajectory.npz").exists()


def test_run_animate_writes_the_video_of_the_run(tmp_path, capsys):
    from PIL import Image

    from tests.conftest import PAPER

    gif = tmp_path / "fig6.gif"
    code = main(["run", str(PAPER / "fig6.toml"), "--out", str(tmp_path / "out"), "--set",
                 "sim.t_final=20", "--no-plots", "--quiet", "--animate", str(gif)])  # fmt: skip
    assert code == 0
    assert f"animation: {gif} (61 frames, 2.0 s)" in capsys.readouterr().out  # 20 s at 10x, 30 fps
    with Image.open(gif) as image:
        assert image.n_frames == 61 and image.size == (1280, 720)


def test_mp4_without_the_video_extra_names_it(tmp_path, monkeypatch, capsys):
    import sys

    from circform.errors import MissingExtraError

    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # as if not installed
    with pytest.raises(MissingExtraError, match=r'pip install "circform\[video\]"'):
        check_output(tmp_path / "run.mp4")
    check_output(tmp_path / "run.gif")  # GIF needs only Pillow
    traj = balanced_circle(3, t_final=2.0)
    traj.save(tmp_path / "run" / "trajectory.npz")
    assert main(["animate", str(tmp_path / "run"), "--out", str(tmp_path / "a.mp4")]) == 2
    assert "circform[video]" in capsys.readouterr().err


def test_result_plays_inline_in_a_notebook(tmp_path):
    import base64

    result = animate(balanced_circle(3, t_final=2.0), tmp_path / "a.gif", size="160x120")
    markup = result._repr_html_()
    assert markup.startswith('<img src="data:image/gif;base64,')
    payload = base64.b64decode(markup.split(",", 1)[1].rstrip('">'))
    assert payload == (tmp_path / "a.gif").read_bytes()


def test_metric_curves_grow_to_the_frame_time_and_stay_thin():
    traj = balanced_circle(4, t_final=200.0)  # 2001 samples
    view = view_of(traj)
    renderer = FrameRenderer(view, size=(640, 360))
    renderer.render(123.45, view.states_at([123.45])[0])
    xs = renderer.p_line.get_xdata()
    assert xs[-1] == pytest.approx(123.4)  # the last sample at or before the frame
    assert np.all(np.diff(xs) > 0) and len(xs) < 2 * 640
    assert renderer.s_line.get_xdata()[-1] == xs[-1]
    renderer.close()


def test_run_animate_takes_the_options_of_animate(tmp_path, capsys):
    """`run --animate` with `--animate-*` options writes the same file as `circform animate` with
    the same options on the saved run: one implementation of the options."""
    from tests.conftest import PAPER

    run_gif, saved_gif = tmp_path / "run.gif", tmp_path / "saved.gif"
    options = ["fps", "5", "speed", "4", "size", "160x120", "start", "2", "end", "10",
               "trail", "3", "trial", "1"]  # fmt: skip
    prefixed = [f"--animate-{a}" if k % 2 == 0 else a for k, a in enumerate(options)]
    plain = [f"--{a}" if k % 2 == 0 else a for k, a in enumerate(options)]
    code = main(["run", str(PAPER / "fig6.toml"), "--out", str(tmp_path / "out"), "--set",
                 "sim.t_final=12", "--set", "init.batch=2", "--no-plots", "--quiet",
                 "--animate", str(run_gif), *prefixed])  # fmt: skip
    assert code == 0
    assert f"animation: {run_gif} (11 frames, 2.2 s)" in capsys.readouterr().out  # 8 s at 0.8 s
    code = main(["animate", str(tmp_path / "out"), "--out", str(saved_gif), "--quiet", *plain])
    assert code == 0
    assert run_gif.read_bytes() == saved_gif.read_bytes()
    code = main(["animate", str(tmp_path / "out"), "--out", str(saved_gif), "--quiet",
                 *plain[:-2], "--trial", "0"])  # fmt: skip
    assert code == 0 and run_gif.read_bytes() != saved_gif.read_bytes()  # trial 1 was drawn


@pytest.mark.parametrize(
    "option, value, named",
    [
        ("--animate-fps", "0", "--animate-fps: got 0"),
        ("--animate-size", "12x9000", "--animate-size: got '12x9000'"),
        ("--animate-end", "50", "--animate-end: got 50"),
        ("--animate-start", "-1", "--animate-start: got -1"),
        ("--animate-trail", "nan", "--animate-trail: got nan"),
        ("--animate-trial", "2", "--animate-trial: got 2"),
    ],
)
def test_run_animate_options_are_checked_before_simulating(tmp_path, capsys, option, value, named):
    from tests.conftest import PAPER

    out = tmp_path / "out"
    code = main(["run", str(PAPER / "fig6.toml"), "--out", str(out), "--set", "sim.t_final=12",
                 "--quiet", "--animate", str(tmp_path / "a.gif"), option, value])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and named in err, err
    assert not out.exists() and not (tmp_path / "a.gif").exists()


def test_run_animate_trial_defaults_to_the_scene_trial(tmp_path, capsys):
    from tests.conftest import PAPER

    code = main(["run", str(PAPER / "fig6.toml"), "--set", "sim.t_final=12", "--quiet",
                 "--animate", str(tmp_path / "a.gif"), "--trial", "1"])  # fmt: skip
    assert code == 2 and "--trial: got 1" in capsys.readouterr().err


@pytest.mark.parametrize("suffix", [".mp4", ".webm"])
def test_two_processes_draw_the_same_video(tmp_path, suffix):
    """A video drawn by two processes (each a contiguous part, joined without re-encoding) has
    the frames, duration and pictures of the one drawn by one process."""
    ffmpeg = pytest.importorskip("imageio_ffmpeg")
    traj = balanced_circle(4, t_final=20.0)
    one, two = tmp_path / f"one{suffix}", tmp_path / f"two{suffix}"
    kw = dict(fps=10, speed=5, size=(160, 120))
    a = animate(traj, one, workers=1, **kw)
    b = animate(traj, two, workers=2, **kw)
    assert a.frames == b.frames == 41
    assert ffmpeg.count_frames_and_secs(str(one)) == ffmpeg.count_frames_and_secs(str(two))

    def frames(path):
        reader = ffmpeg.read_frames(str(path))
        next(reader)
        return np.array([np.frombuffer(f, np.uint8).reshape(120, 160, 3) for f in reader])

    pictures_one, pictures_two = frames(one), frames(two)
    assert pictures_one.shape == pictures_two.shape == (41, 120, 160, 3)
    # against the frames as drawn: the same drawings, the same (lossy) encoding error
    view = view_of(traj)
    times = frame_times(view.t, fps=10, speed=5, start=None, end=None)
    renderer = FrameRenderer(view, size=(160, 120))
    drawn = np.array([f[..., :3].copy() for f in iter_frames(renderer, view, times)]).astype(int)
    renderer.close()
    error_one = np.abs(pictures_one - drawn).mean(axis=(1, 2, 3))
    error_two = np.abs(pictures_two - drawn).mean(axis=(1, 2, 3))
    assert error_two.max() < 1.5 * error_one.max() + 0.5 and error_one.max() < 8.0
    assert sorted(p.name for p in tmp_path.iterdir()) == [one.name, two.name]  # no parts left
