"""Foxglove scenes: frames from states, MCAP files read back with their schemas, CLI options."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from circform.cli.main import main
from circform.config import RunConfig, run_config
from circform.errors import ConfigError, MissingExtraError, StateError
from circform.graphs import make_graph
from circform.scene import SceneBuilder, SceneStyle, trajectory_frames
from tests.scene_support import analysis_metrics, angle_error, yaw

pytest.importorskip("foxglove", reason="needs circform[foxglove]")

from mcap.reader import make_reader  # noqa: E402
from mcap_protobuf.decoder import DecoderFactory  # noqa: E402

from circform.scene import write_mcap  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "paper"


@pytest.fixture(scope="module")
def batch_run():
    """Fig. 8 for 12 s, a batch of 3 (trial 2 is the one written)."""
    cfg = RunConfig.from_toml(PAPER / "fig8.toml").with_overrides(
        {"sim.t_final": 12.0, "init.batch": 3}
    )
    return run_config(cfg)


def read_topics(path: Path) -> dict[str, list]:
    """``topic -> [(log_time, schema name, decoded)]`` through the mcap reader and the schemas'
    decoders (protobuf from the file's FileDescriptorSet, JSON as text)."""
    out: dict[str, list] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                assert schema.encoding == "jsonschema"
                decoded = json.loads(message.data)
            else:
                decoded = None
            out.setdefault(channel.topic, []).append((message.log_time, schema.name, decoded))
        for schema, channel, message, decoded in reader.iter_decoded_messages(
            topics=["/scene", "/tf"]
        ):
            rows = out[channel.topic]
            index = next(k for k, r in enumerate(rows) if r[0] == message.log_time and r[2] is None)
            rows[index] = (message.log_time, schema.name, decoded)
    return out


def test_mcap_scene_poses_tf_and_metrics_match_the_trajectory(batch_run, tmp_path):
    traj, trial = batch_run, 2
    path = write_mcap(traj, tmp_path / "run.mcap", trial=trial)
    topics = read_topics(path)
    t, x = traj.t, traj.x[trial]
    stamps = [round(s * 1e9) for s in t]
    assert set(topics) == {"/scene", "/tf", "/metrics"}
    for name, rows in topics.items():
        assert [r[0] for r in rows] == stamps, name  # one message per sample, simulated time
    assert {r[1] for r in topics["/scene"]} == {"foxglove.SceneUpdate"}
    assert {r[1] for r in topics["/tf"]} == {"foxglove.FrameTransforms"}

    for k, (_, _, update) in enumerate(topics["/scene"]):
        robots = {e.id: e for e in update.entities if e.id.startswith("robot")}
        assert sorted(robots) == sorted(f"robot{i}" for i in range(traj.n))
        for i in range(traj.n):
            entity = robots[f"robot{i}"]
            assert entity.frame_id == "world"
            assert entity.timestamp.seconds * 10**9 + entity.timestamp.nanos == stamps[k]
            for prim in (entity.cylinders[0], entity.arrows[0]):
                p = prim.pose.position
                assert abs(p.x - x[k, i, 0]) < 1e-12 and abs(p.y - x[k, i, 1]) < 1e-12
                assert angle_error(yaw(prim.pose.orientation), x[k, i, 2]) < 1e-12
            assert entity.texts[0].text == str(i)
        trails = next(e for e in update.entities if e.id == "trails").lines
        for i, line in enumerate(trails):  # every trail ends at the robot
            end = line.points[-1]
            assert abs(end.x - x[k, i, 0]) < 1e-12 and abs(end.y - x[k, i, 1]) < 1e-12

    for k, (_, _, tf) in enumerate(topics["/tf"]):
        assert [f.child_frame_id for f in tf.transforms] == [f"robot{i}" for i in range(traj.n)]
        for i, f in enumerate(tf.transforms):
            assert f.parent_frame_id == "world"
            assert abs(f.translation.x - x[k, i, 0]) < 1e-12
            assert abs(f.translation.y - x[k, i, 1]) < 1e-12
            assert angle_error(yaw(f.rotation), x[k, i, 2]) < 1e-12

    expected = analysis_metrics(traj, trial)
    metrics = [r[2] for r in topics["/metrics"]]
    np.testing.assert_allclose([m["t"] for m in metrics], t, rtol=0, atol=1e-12)
    for name, values in expected.items():
        np.testing.assert_allclose([m[name] for m in metrics], values, rtol=1e-12, atol=1e-12)


def test_mcap_design_circle_edges_and_metadata(batch_run, tmp_path):
    traj = batch_run
    path = write_mcap(traj, tmp_path / "run.mcap", every=50)
    topics = read_topics(path)
    assert len(topics["/scene"]) == len(range(0, len(traj.t), 50)) + 1  # and the last sample
    update = topics["/scene"][-1][2]
    x = traj.x[0, -1]
    radius = traj.config["sim"]["v"] / abs(traj.config["law"]["omega0"])
    centres = x[:, :2] + radius * np.stack([-np.sin(x[:, 2]), np.cos(x[:, 2])], axis=-1)
    circle = next(e for e in update.entities if e.id == "design_circle")
    points = np.array([(p.x, p.y) for p in circle.lines[0].points])
    np.testing.assert_allclose(
        np.linalg.norm(points - centres.mean(axis=0), axis=1), radius, rtol=1e-12
    )
    spheres = np.array([(s.pose.position.x, s.pose.position.y) for s in circle.spheres])
    np.testing.assert_allclose(spheres[:-1], centres, atol=1e-12)
    edges = next(e for e in update.entities if e.id == "edges").lines
    assert len(edges) == 1  # complete graph, no sensing limit: the graph's 10 edges only
    assert len(edges[0].points) == 2 * 10
    with open(path, "rb") as fh:
        meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    assert json.loads(meta["circform"]["config"]) == json.loads(json.dumps(traj.config))
    assert meta["circform"]["trial"] == "0"


def test_visible_pairs_follow_the_field_of_view():
    """Visible edges equal a brute-force check of |bearing| <= fov/2 and range."""
    rng = np.random.default_rng(7)
    graph = make_graph("complete", 6)
    builder = SceneBuilder(graph, v=0.2, omega0=0.2, d0=1.0, fov_deg=120.0, max_range_m=2.0)
    for _ in range(20):
        x = np.column_stack([rng.uniform(-2, 2, (6, 2)), rng.uniform(-np.pi, np.pi, 6)])
        expected = set()
        for i in range(6):
            for j in range(6):
                if i == j:
                    continue
                dx, dy = x[j, :2] - x[i, :2]
                bearing = math.atan2(dy, dx) - x[i, 2]
                bearing = math.atan2(math.sin(bearing), math.cos(bearing))
                if abs(bearing) <= math.radians(60) and math.hypot(dx, dy) <= 2.0:
                    expected.add((i, j))
        frame = builder.step(0.0, x)
        assert {tuple(p) for p in frame.visible.tolist()} == expected
    assert SceneBuilder(graph, v=0.2, omega0=0.2, d0=1.0).step(0.0, x).visible is None


def test_trails_are_bounded_spaced_and_reset_when_time_goes_back():
    graph = make_graph("ring", 3)
    style = SceneStyle(trail_s=2.0, trail_spacing_s=0.5)
    builder = SceneBuilder(graph, v=0.2, omega0=0.2, d0=1.0, style=style)
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 2.0]])
    for k in range(101):  # 10 s at 0.1 s
        frame = builder.step(0.1 * k, x + [0.01 * k, 0.0, 0.0])
    trail = frame.trails[0]
    # points at least 0.5 s apart within the last 2 s, plus the current pose
    assert 4 <= len(trail) <= 6
    np.testing.assert_allclose(trail[-1], [1.0, 0.0])
    assert np.all(np.diff(trail[:, 0]) > 0)
    assert trail[0, 0] >= 0.01 * (100 - 20) - 1e-12
    frame = builder.step(0.0, x)  # a new run
    assert all(len(tr) == 1 for tr in frame.trails)


def test_builder_rejects_bad_states_and_parameters(batch_run):
    graph = make_graph("complete", 3)
    builder = SceneBuilder(graph, v=0.2, omega0=0.2, d0=1.0)
    with pytest.raises(StateError, match=r"shape \(2, 3\)"):
        builder.step(0.0, np.zeros((2, 3)))
    with pytest.raises(StateError, match="not finite"):
        builder.step(0.0, np.full((3, 3), np.nan))
    with pytest.raises(ConfigError, match="omega0"):
        SceneBuilder(graph, v=0.2, omega0=0.0, d0=1.0)
    with pytest.raises(ConfigError, match="scene.trail_s"):
        SceneStyle(trail_s=-1.0)
    with pytest.raises(ConfigError, match=r"trial: got 3; allowed: an integer in 0..2"):
        next(trajectory_frames(batch_run, trial=3))
    with pytest.raises(ConfigError, match="every"):
        next(trajectory_frames(batch_run, every=0))
    no_circle = {**batch_run.config, "law": {"kind": "mypkg.laws:Custom"}}
    with pytest.raises(ConfigError, match="law: got 'mypkg.laws:Custom'; a scene needs"):
        SceneBuilder.from_description(no_circle)


def test_missing_extra_names_the_install_command(monkeypatch, batch_run, tmp_path):
    from circform.scene.encode import sdk

    monkeypatch.setitem(sys.modules, "foxglove", None)
    with pytest.raises(MissingExtraError, match=r'pip install "circform\[foxglove\]"'):
        sdk()
    with pytest.raises(MissingExtraError):
        write_mcap(batch_run, tmp_path / "x.mcap")
    assert not (tmp_path / "x.mcap").exists()


def test_cli_run_mcap_writes_the_chosen_trial(tmp_path, capsys):
    out = tmp_path / "scene.mcap"
    config = str(PAPER / "fig6.toml")
    args = ["run", config, "--mcap", str(out), "--set", "sim.t_final=3.0", "--quiet"]
    assert main([*args, "--set", "init.batch=2", "--trial", "1", "--scene-every", "4"]) == 0
    assert f"scene: trial 1 -> {out}" in capsys.readouterr().out
    topics = read_topics(out)
    assert [s for s, _, _ in topics["/tf"]] == [round(k * 0.4e9) for k in range(8)] + [3 * 10**9]
    cfg = RunConfig.from_toml(PAPER / "fig6.toml").with_overrides(
        {"sim.t_final": 3.0, "init.batch": 2}
    )
    x1 = cfg.initial_states()[1]
    first = topics["/tf"][0][2].transforms
    np.testing.assert_allclose([[f.translation.x, f.translation.y] for f in first], x1[:, :2])


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--trial", "2"], "--trial: got 2; allowed: 0..0 (init.batch = 1)"),
        (["--trial", "-1"], "--trial: got -1"),
        (["--scene-every", "0"], "--scene-every: got 0; allowed: an integer >= 1"),
        (["--live", "--port", "70000"], "port: got 70000; allowed: an integer in 0..65535"),
        (["--live", "--speed", "0"], "speed: got 0.0; must be > 0"),
        (["--live", "--max-rate", "inf"], "--max-rate: got inf"),
        (["--live", "--wait", "-1"], "--wait: got -1.0"),
    ],
)
def test_cli_scene_options_rejected_with_one_line(tmp_path, capsys, extra, message):
    config = str(PAPER / "fig6.toml")
    code = main(["run", config, "--mcap", str(tmp_path / "a.mcap"), *extra])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "a.mcap").exists()


def test_cli_run_needs_out_or_a_scene(capsys):
    assert main(["run", str(PAPER / "fig6.toml")]) == 2
    err = capsys.readouterr().err
    assert "--out DIR is required (unless --mcap, --live or --animate is given)" in err


def test_cli_mcap_into_a_folder_is_rejected(tmp_path, capsys):
    assert main(["run", str(PAPER / "fig6.toml"), "--mcap", str(tmp_path)]) == 2
    assert "expected a file path, not a folder" in capsys.readouterr().err


def test_mcap_visible_edges_are_what_the_run_recorded(tmp_path):
    """Limited sensing with dropouts: the scene's visible edges are the recorded visibility
    (Trajectory.visibility), sample by sample, dropouts included."""
    cfg = RunConfig.from_toml(PAPER / "fig8.toml").with_overrides(
        {
            "sim.t_final": 3.0,
            "sensing.kind": "bearing",
            "sensing.fov_deg": 180.0,
            "sensing.dropout": 0.3,
        }
    )
    traj = run_config(cfg)
    seen, table = traj.visibility(0)
    assert seen is not None and 0 < seen.mean() < 1
    topics = read_topics(write_mcap(traj, tmp_path / "seen.mcap"))
    x = traj.x[0]
    for k, (_, _, update) in enumerate(topics["/scene"]):
        lines = next(e for e in update.entities if e.id == "edges").lines
        rows, cols = np.nonzero(seen[k])
        pairs = np.stack([rows, table[rows, cols]], axis=-1)
        if not len(pairs):
            assert len(lines) == 1
            continue
        points = np.array([(p.x, p.y) for p in lines[1].points]).reshape(-1, 2, 2)
        np.testing.assert_allclose(points, x[k][pairs][..., :2], atol=1e-12)


def _ring_markers(misid_rate: float, identity: str = "marker"):
    cfg = RunConfig.from_toml(ROOT / "examples" / "cameras" / "ring_markers.toml")
    return run_config(
        cfg.with_overrides(
            {"sim.t_final": 3.0, "sim.record_every": 1, "sensing.misid_rate": misid_rate,
             "sensing.identity": identity}
        )
    )  # fmt: skip


def test_frames_mark_the_seen_slots_that_held_another_robot():
    """A marker camera: each frame's mislabelled pairs are the recorded ones (every seen slot
    when every code is misread, none when none is); cameras that cannot get an identity wrong
    draw none (None)."""
    for rate, all_wrong in ((1.0 - 1e-12, True), (0.3, None), (0.0, False)):
        traj = _ring_markers(rate)
        seen, table = traj.visibility(0)
        wrong = traj.mislabels(0)
        total = 0
        for k, frame in enumerate(trajectory_frames(traj)):
            rows, cols = np.nonzero(wrong[k] & seen[k])
            want = np.stack([rows, table[rows, cols]], axis=-1)
            np.testing.assert_array_equal(frame.mislabeled.reshape(-1, 2), want)
            if all_wrong:
                np.testing.assert_array_equal(frame.mislabeled, frame.visible)
            total += len(frame.mislabeled)
        assert (total == 0) == (all_wrong is False) and total == wrong.sum()
    identified = _ring_markers(0.0, "identified")
    assert all(f.mislabeled is None for f in trajectory_frames(identified))


def test_builder_checks_the_mislabel_record():
    builder = SceneBuilder(make_graph("ring", 5), v=0.2, omega0=0.2, d0=0.5)
    x = np.column_stack([np.cos(np.arange(5.0)), np.sin(np.arange(5.0)), np.zeros(5)])
    seen = np.ones((5, 2), bool)
    wrong = np.zeros((5, 2), bool)
    wrong[3, 1] = True
    frame = builder.step(0.0, x, seen=seen & ~wrong | wrong, mislabeled=wrong)
    assert frame.mislabeled.tolist() == [[3, builder.graph.neighbor_table()[3, 1]]]
    # a mislabel in a slot that was not seen is not drawn
    assert builder.step(0.1, x, seen=~wrong, mislabeled=wrong).mislabeled.shape == (0, 2)
    with pytest.raises(StateError, match="needs seen"):
        builder.step(0.2, x, mislabeled=wrong)
    with pytest.raises(StateError, match=r"mislabeled has shape \(5, 3\)"):
        builder.step(0.3, x, seen=seen, mislabeled=np.zeros((5, 3), bool))


def test_encoders_draw_mislabels_in_red_over_the_visible_edges(tmp_path):
    """Foxglove's SceneUpdate: a red line list of the mislabelled pairs in ``edges``; the ROS
    MarkerArray: marker ``edges``/2, DELETE in a frame without any, absent for cameras that
    cannot get an identity wrong."""
    from circform.scene import palette
    from circform.scene.ros import DELETE, scene_markers

    traj = _ring_markers(0.3)
    frames = list(trajectory_frames(traj))
    assert sum(len(f.mislabeled) for f in frames) == traj.mislabels(0).sum()
    updates = [u for _, _, u in read_topics(write_mcap(traj, tmp_path / "m.mcap"))["/scene"]]
    assert len(updates) == len(frames)
    drawn = 0
    for frame, update in zip(frames, updates, strict=True):
        lines = next(e for e in update.entities if e.id == "edges").lines
        red = [ln for ln in lines if ln.color.r == pytest.approx(palette.MISLABEL[0])]
        marker = next(m for m in scene_markers(frame) if (m.ns, m.id) == ("edges", 2))
        if not len(frame.mislabeled):
            assert not red and len(lines) == 2  # graph edges and visible edges only
            assert marker.action == DELETE
            continue
        want = frame.poses[frame.mislabeled][..., :2]
        assert len(red) == 1 and red[0].color.g == pytest.approx(palette.MISLABEL[1])
        points = np.array([(p.x, p.y) for p in red[0].points]).reshape(-1, 2, 2)
        np.testing.assert_allclose(points, want, atol=1e-12)
        np.testing.assert_allclose(marker.points[:, :2].reshape(-1, 2, 2), want, atol=1e-12)
        assert marker.color == palette.MISLABEL
        drawn += 1
    assert 0 < drawn < len(frames)  # 30% misreads: frames with and frames without
    plain = next(trajectory_frames(_ring_markers(0.0, "identified")))
    assert not [m for m in scene_markers(plain) if (m.ns, m.id) == ("edges", 2)]
