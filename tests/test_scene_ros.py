"""The scene in `circform ros launch`'s recording: MarkerArray, TFMessage and metrics, read back
with their ros2msg schemas (mcap-ros2-support's decoder, independent of circform's CDR writer)."""

from __future__ import annotations

import io

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="needs circform[ros]")

from mcap.reader import make_reader  # noqa: E402
from mcap.writer import Writer  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

from circform.config import RunConfig  # noqa: E402
from circform.graphs import make_graph  # noqa: E402
from circform.scene.model import SceneBuilder  # noqa: E402
from circform.scene.ros import RosSceneWriter, scene_builder_for_config  # noqa: E402
from circform.trajectory import Trajectory  # noqa: E402
from tests.ros_support import HANG_S, ROOT, WALL_S, launch_and_run, read_mcap  # noqa: E402
from tests.scene_support import analysis_metrics, angle_error, yaw  # noqa: E402

FIG8 = ROOT / "examples" / "paper" / "fig8.toml"


@pytest.fixture(scope="module")
def launched(tmp_path_factory):
    """Fig. 8 for 3 s of simulated time through the ROS nodes."""
    out = tmp_path_factory.mktemp("scene_ros")
    launch_and_run(
        out, FIG8, "--set", "sim.t_final=3.0", "--lockstep-timeout", "5",
        "--wall-timeout", str(WALL_S), timeout=WALL_S + HANG_S,
    )  # fmt: skip
    return Trajectory.load(out / "ros" / "trajectory.npz"), read_mcap(
        out / "ros" / "recording.mcap"
    )


def test_recording_tf_and_markers_match_the_recorded_run(launched):
    traj, topics = launched
    x = traj.x[0]
    stamps = [round(t * 1e9) for t in traj.t]
    # one per step, at simulated time, from t = 0; the recording goes on past t_final until the
    # fleet stopped, the trajectory ends at t_final
    for name in ("/tf", "/scene"):
        got = [s for s, _ in topics[name]]
        assert got[: len(stamps)] == stamps, name
        assert np.all(np.diff(got) == 100_000_000), name
    for k, (_, tf) in enumerate(topics["/tf"][: len(stamps)]):
        assert [f.child_frame_id for f in tf.transforms] == [f"robot{i}" for i in range(traj.n)]
        for i, f in enumerate(tf.transforms):
            assert f.header.frame_id == "world"
            assert f.header.stamp.sec * 10**9 + f.header.stamp.nanosec == stamps[k]
            assert abs(f.transform.translation.x - x[k, i, 0]) < 1e-12
            assert abs(f.transform.translation.y - x[k, i, 1]) < 1e-12
            assert angle_error(yaw(f.transform.rotation), x[k, i, 2]) < 1e-12
    for k, (_, array) in enumerate(topics["/scene"][: len(stamps)]):
        by_ns: dict[str, list] = {}
        for m in array.markers:
            by_ns.setdefault(m.ns, []).append(m)
            assert m.header.frame_id == "world"
        assert [m.id for m in by_ns["robots"]] == list(range(traj.n))
        for i in range(traj.n):
            for m in (by_ns["robots"][i], by_ns["headings"][i]):
                assert abs(m.pose.position.x - x[k, i, 0]) < 1e-12
                assert abs(m.pose.position.y - x[k, i, 1]) < 1e-12
                assert angle_error(yaw(m.pose.orientation), x[k, i, 2]) < 1e-12
            assert by_ns["labels"][i].text == str(i)
            trail = by_ns["trails"][i]
            if trail.action == 0:
                end = trail.points[-1]
                assert abs(end.x - x[k, i, 0]) < 1e-12 and abs(end.y - x[k, i, 1]) < 1e-12
        assert len(by_ns["edges"][0].points) == 2 * 10  # complete graph of 5
    # the first step has no trail to draw yet: sent as DELETE
    assert {m.action for m in topics["/scene"][0][1].markers if m.ns == "trails"} == {2}


def test_recording_metrics_match_circform_analysis(launched):
    traj, topics = launched
    for name, values in analysis_metrics(traj).items():
        got = topics[f"/metrics/{name}"][: len(traj.t)]
        assert [s for s, _ in got] == [round(t * 1e9) for t in traj.t]
        np.testing.assert_allclose([m.data for _, m in got], values, rtol=1e-12, atol=1e-12)


def test_cdr_writer_round_trips_visible_edges_and_deletes():
    """Limited field of view: the visible-edge marker, read back, holds exactly the visible pairs;
    a state with a missing robot or an old stamp is skipped."""
    graph = make_graph("ring", 4)
    builder = SceneBuilder(graph, v=0.2, omega0=0.2, d0=1.0, fov_deg=90.0)
    buf = io.BytesIO()
    writer = Writer(buf)
    writer.start(profile="ros2", library="test")
    scene = RosSceneWriter(writer, builder)
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, np.pi], [0.0, 1.0, -np.pi / 2]])
    assert scene.write(0, x)
    assert not scene.write(0, x)  # not after the last one
    assert not scene.write(10, np.full((4, 3), np.nan))
    writer.finish()
    expected = builder.visible_pairs(x)
    reader = make_reader(io.BytesIO(buf.getvalue()), decoder_factories=[DecoderFactory()])
    arrays = [d for _, c, _, d in reader.iter_decoded_messages() if c.topic == "/scene"]
    assert len(arrays) == 1
    visible = next(m for m in arrays[0].markers if m.ns == "edges" and m.id == 1)
    points = np.array([(p.x, p.y) for p in visible.points]).reshape(-1, 2, 2)
    np.testing.assert_allclose(points, x[expected][..., :2])
    assert len(visible.colors) == 2 * len(expected) > 0


def test_scene_builder_for_a_config_reads_its_law_and_graph():
    cfg = RunConfig.from_toml(FIG8)
    builder = scene_builder_for_config(cfg)
    assert builder.radius == pytest.approx(1.0)  # v / omega0 = 0.2 / 0.2
    assert builder.d0 == pytest.approx(cfg.resolved_d0())
    assert len(builder.edges) == 10 and not builder.limited


def test_recorder_writes_the_scene_of_every_complete_step():
    """Simulated time: a frame per step every robot reported; real robots: per snapshot."""
    from circform.ros.recorder import RunRecord, attach_scene, write_recorded_scene

    graph = make_graph("complete", 2)
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 1.0]])

    def frames(record: RunRecord) -> list[int]:
        buf = io.BytesIO()
        writer = Writer(buf)
        writer.start(profile="ros2", library="test")
        scene = attach_scene(writer, SceneBuilder(graph, v=0.2, omega0=0.2, d0=1.0))
        written = write_recorded_scene(scene, record)
        writer.finish()
        reader = make_reader(io.BytesIO(buf.getvalue()))
        stamps = [m.log_time for _, c, m in reader.iter_messages() if c.topic == "/tf"]
        assert written == len(stamps)
        return stamps

    sim = RunRecord(2, by_stamp=True)
    for robot, stamp in [(0, 0), (1, 0), (1, 200), (0, 100), (1, 100), (0, 300)]:
        sim.add_odom(robot, stamp, x[robot] + stamp * 1e-9, 0.2, 0.0)
    assert frames(sim) == [0, 100]  # 200 and 300 miss a robot
    real = RunRecord(2, by_stamp=False)
    real.add_odom(0, 0, x[0], 0.2, 0.0)
    real.snapshot(10)  # robot 1 not heard yet: no step
    real.add_odom(1, 0, x[1], 0.2, 0.0)
    real.snapshot(20)
    real.snapshot(35)
    assert frames(real) == [20, 35]
    assert write_recorded_scene(None, sim) == 0
    assert attach_scene(None, None) is None


def test_recorder_scene_is_written_incrementally_at_each_flush():
    """A flush writes the steps completed since the last one, once each and in order (the
    chunk it closes then carries the scene: a killed recording keeps it)."""
    from circform.ros.recorder import RunRecord, attach_scene, write_recorded_scene

    graph = make_graph("complete", 2)
    buf = io.BytesIO()
    writer = Writer(buf)
    writer.start(profile="ros2", library="test")
    scene = attach_scene(writer, SceneBuilder(graph, v=0.2, omega0=0.2, d0=1.0))
    record = RunRecord(2, by_stamp=True)
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 1.0]])
    written = []
    for stamps in ([0, 100], [], [200, 300]):
        for stamp in stamps:
            for robot in (0, 1):
                record.add_odom(robot, stamp, x[robot] + stamp * 1e-9, 0.2, 0.0)
        record.add_odom(0, 10_000, x[0], 0.2, 0.0)  # a step in progress: not yet drawn
        written.append(write_recorded_scene(scene, record))
    assert written == [2, 2, 4]
    writer.finish()
    reader = make_reader(io.BytesIO(buf.getvalue()))
    stamps = [m.log_time for _, c, m in reader.iter_messages() if c.topic == "/scene"]
    assert stamps == [0, 100, 200, 300]
