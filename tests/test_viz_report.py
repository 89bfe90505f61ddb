"""The HTML report: one self-contained file (figures and video as data URIs), the numbers it
shows, and the page in a real headless browser (no console errors, figures visible)."""

from __future__ import annotations

import base64
import io
import re

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from circform.cli.main import main  # noqa: E402
from circform.studies.roa import wilson_interval  # noqa: E402
from circform.viz.report import write_report  # noqa: E402
from circform.viz.run_view import robot_colors  # noqa: E402
from tests import browser_support as browser  # noqa: E402
from tests.viz_support import balanced_circle  # noqa: E402


@pytest.fixture(scope="module")
def run_page(tmp_path_factory):
    pytest.importorskip("imageio_ffmpeg")
    run_dir = tmp_path_factory.mktemp("run")
    traj = balanced_circle(5, t_final=40.0)
    traj.config["user_config"] = {"name": "synthetic", "law": {"kind": "bearing_only"}}
    traj.save(run_dir / "trajectory.npz")
    page = write_report(run_dir, size=(640, 360), fps=10, speed=10)
    return run_dir, page


def _sources(text: str) -> list[str]:
    return re.findall(r'(?:src|href)="([^"]*)"', text)


def test_run_page_is_self_contained_with_its_numbers(run_page, tmp_path):
    from PIL import Image

    run_dir, page = run_page
    assert page == run_dir / "report.html"
    text = page.read_text()
    sources = _sources(text)
    assert sources and all(s.startswith("data:") for s in sources)  # nothing fetched
    assert "http://" not in text and "https://" not in text
    images = [s for s in sources if s.startswith("data:image/png;base64,")]
    assert len(images) == 3
    for uri in images:
        with Image.open(io.BytesIO(base64.b64decode(uri.split(",", 1)[1]))) as img:
            assert img.width >= 600 and img.height >= 300
    (video,) = [s for s in sources if s.startswith("data:video/mp4;base64,")]
    clip = tmp_path / "clip.mp4"
    clip.write_bytes(base64.b64decode(video.split(",", 1)[1]))
    import imageio_ffmpeg

    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(clip))
    assert frames == 41 and seconds == pytest.approx(4.1, abs=0.05)  # 40 s at 10x, 10 fps
    assert "41 frames at 10 frames/s" in text
    # the summary table: balanced from the start, pentagon sides 2 sin(pi/5)
    assert re.search(r"<td>convergence_time_s</td><td class=\"num\">0</td>", text)
    assert f'<td class="num">{2 * np.sin(np.pi / 5):.6g}</td>' in text
    assert "<h3>As given</h3>" in text and "name = &quot;synthetic&quot;" in text


def test_run_page_in_a_headless_browser(run_page, tmp_path):
    _, page = run_page
    dom, console = browser.dump_dom(page, tmp_path / "profile1")
    assert console == []  # no error, no uncaught exception, nothing logged
    assert 'data-images="3/3"' in dom
    match = re.search(r'data-video="ok ([0-9.]+) s (\d+)x(\d+)"', dom)
    assert match, "the browser could not load the embedded video"
    assert float(match.group(1)) == pytest.approx(4.1, abs=0.06)
    assert (int(match.group(2)), int(match.group(3))) == (640, 360)
    shot = browser.screenshot(page, tmp_path / "profile2", tmp_path / "page.png")
    from PIL import Image

    rgb = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert rgb.shape[:2] == (3200, 1280)
    ink = float((rgb.sum(axis=-1) < 600).mean())
    assert ink > 0.01  # figures, not a blank page (the text alone inks ~0.5 %)
    # the robots' colours are on screen: they only occur in the figures and the video
    for colour in robot_colors(5)[:3]:
        target = np.array(colour[:3]) * 255
        close = np.abs(rgb - target).max(axis=-1) < 12
        assert close.sum() > 100, f"colour {target} not in the screenshot"


def test_the_console_check_catches_a_broken_page(tmp_path):
    bad = tmp_path / "bad.html"
    bad.write_text("<html><body><script>missingFunction();</script></body></html>")
    _, console = browser.dump_dom(bad, tmp_path / "profile")
    assert any("Uncaught ReferenceError" in line for line in console)


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    pytest.importorskip("pyarrow")
    from circform.sweep import run_sweep, sweep_from_dict
    from tests.test_sweep import spec_dict

    out = tmp_path_factory.mktemp("sweep")
    run_sweep(sweep_from_dict(spec_dict()), out, workers=1)
    return out


def test_sweep_page_shows_counts_with_wilson_intervals(sweep_dir, tmp_path, capsys):
    import json

    out = tmp_path / "sweep.html"
    assert main(["report", str(sweep_dir), "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    text = out.read_text()
    assert all(s.startswith("data:") for s in _sources(text))
    assert len(re.findall(r'src="data:image/png;base64,', text)) == 1  # one swept axis
    summary = json.loads((sweep_dir / "summary.json").read_text())
    for point in summary["points"]:
        for label, count in point["counts"].items():
            lo, hi = wilson_interval(count, point["trials"])
            cell = f"{count} ({count / point['trials']:.3f} [{lo:.3f}, {hi:.3f}])"
            assert cell in text and f"<th>{label}</th>" in text
    dom, console = browser.dump_dom(out, tmp_path / "profile")
    assert console == [] and 'data-images="1/1"' in dom


def test_report_of_a_folder_that_is_neither(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "expected a run folder" in err


def test_batched_run_page_lists_every_trial(tmp_path, capsys):
    from tests.viz_support import make_trajectory

    one = balanced_circle(4, t_final=20.0)
    x = np.concatenate([one.x, one.x, one.x], axis=0)
    x[1, :, 0, 2] += 0.5  # trial 1: robot 0 off its heading, |p| > 0.05, not converged
    traj = make_trajectory(one.t, x, one.config)
    traj.save(tmp_path / "trajectory.npz")
    assert main(["report", str(tmp_path), "--no-animation"]) == 0
    assert re.search(r"report\.html \(\d+ kB\)", capsys.readouterr().out)
    text = (tmp_path / "report.html").read_text()
    assert "<h3>All 3 trials</h3>" in text and "<video" not in text
    rows = re.findall(r"<tr><td class=\"num\">(\d)</td><td class=\"num\">4</td>", text)
    assert rows == ["0", "1", "2"]  # trial, n
    assert len(re.findall(r"<td>False</td>", text)) >= 1  # trial 1 did not converge


def test_folder_of_runs_gets_one_page(tmp_path, capsys):
    import json

    import matplotlib.pyplot as plt

    for name, n in (("fig_a", 3), ("fig_b", 4)):
        balanced_circle(n, t_final=10.0).save(tmp_path / name / "trajectory.npz")
    rows = [{"experiment": "fig_a", "converged": True}, {"experiment": "fig_b", "converged": True}]
    (tmp_path / "table.json").write_text(json.dumps(rows))
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    fig.savefig(tmp_path / "fig7_energy.png")
    plt.close(fig)
    assert main(["report", str(tmp_path), "--no-animation"]) == 0
    text = (tmp_path / "report.html").read_text()
    assert "<h2>Table</h2>" in text and "<td>fig_b</td>" in text
    assert "<figcaption>fig7_energy.png</figcaption>" in text
    assert "fig_a: synthetic: complete graph, N = 3" in text
    assert "fig_b: synthetic: complete graph, N = 4" in text
    # one Fig. 7 PNG + three figures per run
    assert len(re.findall(r'src="data:image/png;base64,', text)) == 1 + 3 * 2
    dom, console = browser.dump_dom(tmp_path / "report.html", tmp_path / "profile")
    assert console == [] and 'data-images="7/7"' in dom


def test_unknown_report_option_is_a_type_error(tmp_path):
    balanced_circle(3, t_final=2.0).save(tmp_path / "trajectory.npz")
    with pytest.raises(TypeError, match="fsp"):
        write_report(tmp_path, fsp=10)
    assert not (tmp_path / "report.html").exists()
