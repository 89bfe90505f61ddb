"""Node start-up with real rclpy: a bad parameter is one clear line and exit status 2."""
# ruff: noqa: F811  (pytest fixtures imported from tests.ros_support)

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from tests.ros_support import ROOT, circform_cmd, ros_env, run_circform  # noqa: F401

FIG8 = ROOT / "examples" / "paper" / "fig8.toml"

GOOD = ["-p", "robot:=robot0", "-p", "neighbors:=[robot1, robot2]"]


def run_node(module: str, env: dict, *ros_args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", f"circform.ros.{module}", "--ros-args", *ros_args]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize(
    "module, args, expected",
    [
        ("controller", [*GOOD, "-p", "kappa:=-0.5"], "law.kappa: got -0.5"),
        ("controller", [*GOOD, "-p", "kappa:=abc"], "kappa: got 'abc'; expected a number"),
        ("controller", [*GOOD, "-p", "stale_timeout:=0.0"], "stale_timeout: got 0.0"),
        ("controller", ["-p", "robot:=robot0"], "neighbors: got None; required parameter"),
        ("tracker", ["-p", "robots:=[a, b]", "-p", "graph:=star"], "graph.kind: got 'star'"),
        (
            "fleet_sim",
            ["-p", "robots:=[a, b]", "-p", "initial_poses:=[0.0, 1.0]"],
            "initial_poses: got [0.0, 1.0]; expected 3 x 2 finite numbers",
        ),
    ],
)
def test_bad_parameter_exits_2_with_one_line(ros_env, module, args, expected):
    done = run_node(module, ros_env, *args)
    assert done.returncode == 2, done.stderr
    lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, done.stderr
    prog = {"controller": "circform-controller", "tracker": "circform-tracker"}.get(
        module, "circform-fleet-sim"
    )
    assert lines[0].startswith(f"{prog}: error: ") and expected in lines[0], lines[0]
    assert "Traceback" not in done.stdout + done.stderr


def _one_error_line(done: subprocess.CompletedProcess, prog: str) -> str:
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stdout + done.stderr
    lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f"{prog}: error: "), lines[0]
    return lines[0]


@pytest.mark.parametrize(
    "args, expected",
    [
        # the name the error messages use: not a parameter of the node, so not silently ignored
        (["-p", "law.kappa:=-0.5"], "law.kappa: got -0.5; unknown parameter of node "),
        (["-p", "kapa:=0.1"], "kapa: got 0.1; unknown parameter of node circform_controller; "),
        (["-p", "stale_timout:=1.0"], "did you mean 'stale_timeout'?"),
        (["-p", "kappa"], "Couldn't parse parameter override rule: '-p kappa'"),
    ],
)
def test_unknown_or_misspelt_parameter_exits_2_with_one_line(ros_env, args, expected):
    line = _one_error_line(run_node("controller", ros_env, *GOOD, *args), "circform-controller")
    assert expected in line, line
    if "unknown parameter" in line:
        assert "allowed: robot, neighbors, law, " in line and ", kappa, " in line


def test_kappa_parameter_takes_effect(ros_env, tmp_path):
    """The right name is applied: -p kappa:=-0.5 is refused by the law, 0.3 is used."""
    line = _one_error_line(
        run_node("controller", ros_env, *GOOD, "-p", "kappa:=-0.5"), "circform-controller"
    )
    assert "law.kappa: got -0.5" in line
    params = tmp_path / "p.yaml"
    params.write_text("/circform_controller:\n  ros__parameters:\n    kappa: 0.3\n")
    import rclpy

    from circform.ros.controller import make_node

    rclpy.init(args=["--ros-args", *GOOD, "--params-file", str(params)])
    try:
        node = make_node()
        assert node.core.settings.law.describe()["kappa"] == 0.3
        node.destroy_node()
    finally:
        rclpy.try_shutdown()


@pytest.mark.parametrize(
    "content, expected",
    [
        (None, "--params-file: got '{path}'; no such file"),
        ("dir", "--params-file: got '{path}'; not a regular file"),
        ("a: [1, 2\n", "Couldn't parse params file: '--params-file {path}'"),
        ("/circform_controler:\n  ros__parameters:\n    kappa: 0.1\n", "no section for node"),
        ("", "no section for node /{node} (sections: none)"),
    ],
)
def test_missing_or_malformed_params_file_exits_2_with_one_line(
    ros_env, tmp_path, content, expected
):
    path = tmp_path / "params.yaml"
    if content == "dir":
        path.mkdir()
    elif content is not None:
        path.write_text(content)
    nodes = {
        "controller": ("circform-controller", GOOD),
        "tracker": ("circform-tracker", ["-p", "robots:=[a, b]"]),
    }
    for module, (prog, good) in nodes.items():
        done = run_node(module, ros_env, *good, "--params-file", str(path))
        line = _one_error_line(done, prog)
        assert expected.format(path=path, node=f"circform_{module}") in line, line


def test_no_tracker_without_real_is_refused(tmp_path):
    done = run_circform("ros", "launch", str(FIG8), "--out", str(tmp_path / "o"), "--no-tracker")
    line = _one_error_line(done, "circform")
    assert line.startswith("circform: error: --no-tracker: got True; only with --real"), line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("domain", ["-1", "233"])
def test_launch_domain_out_of_range_is_one_line(tmp_path, domain):
    out = str(tmp_path / "o")
    done = run_circform("ros", "launch", str(FIG8), "--out", out, "--domain-id", domain)
    line = _one_error_line(done, "circform")
    assert f"--domain-id: got {domain}; must be an integer in 0..232" in line


def test_launch_with_bad_config_is_one_line(ros_env, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[robots]\nn = 5\nv = 0.2\n[law]\nkind = "bearing_only"\nomega0 = 0.2\n'
        "kappa = -1.0\n[sim]\nt_final = 10.0\n"
    )
    done = subprocess.run(
        circform_cmd("ros", "launch", str(bad), "--out", str(tmp_path / "o")),
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [done.stderr.strip()]
    assert done.stderr.startswith("circform: error: law.kappa")


BLOCK_RCLPY = (
    "import sys; sys.modules['rclpy'] = None; "  # as if the 'ros' extra were not installed
    "from circform.ros.{module} import main; raise SystemExit(main())"
)


@pytest.mark.parametrize("module", ["controller", "tracker", "fleet_sim"])
def test_console_scripts_name_the_missing_extra(module):
    done = subprocess.run(
        [sys.executable, "-c", BLOCK_RCLPY.format(module=module)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert done.stderr.strip().endswith('pip install "circform[ros]"'), done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_tracker_contract_noise_and_lost_neighbour(ros_env):
    """The tracker's view for robot a on a ring: own pose, then neighbours [b, d]; noise of the
    configured size; a neighbour whose odometry stops turns NaN after stale_timeout."""
    import numpy as np
    import rclpy
    from geometry_msgs.msg import PoseArray
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from circform.ros.messages import pose_xyt, set_pose, set_stamp
    from circform.ros.tracker import make_node

    truth = {"a": (0.0, 0.0, 0.3), "b": (1.0, 0.0, 0.0), "c": (1.0, 1.0, 0.0), "d": (0.0, 1.0, 0.0)}
    args = [
        "--ros-args",
        "-p",
        "robots:=[a, b, c, d]",
        "-p",
        "graph:=ring",
        "-p",
        "position_noise:=0.05",
        "-p",
        "heading_noise:=0.1",
        "-p",
        "seed:=3",
    ]
    rclpy.init(args=args)
    try:
        tracker = make_node()
        helper = Node("test_helper")
        pubs = {r: helper.create_publisher(Odometry, f"/{r}/odom", 100) for r in truth}
        views = []
        helper.create_subscription(PoseArray, "/a/tracked", views.append, 1000)
        executor = SingleThreadedExecutor()
        executor.add_node(tracker)
        executor.add_node(helper)
        deadline = time.monotonic() + 20
        while not (helper.count_subscribers("/a/odom") and helper.count_publishers("/a/tracked")):
            executor.spin_once(timeout_sec=0.05)
            assert time.monotonic() < deadline

        def step(k: int, robots: str) -> None:
            for r in robots:
                msg = Odometry()
                set_stamp(msg.header.stamp, k * 100_000_000)
                set_pose(msg.pose.pose, *truth[r])
                pubs[r].publish(msg)
            wait = time.monotonic() + 1.0
            while time.monotonic() < wait and not (
                views
                and views[-1].header.stamp.sec * 10 + views[-1].header.stamp.nanosec // 10**8 == k
            ):
                executor.spin_once(timeout_sec=0.01)

        for k in range(1, 201):
            step(k, "abcd")
        for k in range(201, 221):  # d's odometry stops
            step(k, "abc")
        tracker.destroy_node()
        helper.destroy_node()
    finally:
        rclpy.try_shutdown()
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in views]
    assert len(views) >= 200 and all(len(m.poses) == 3 for m in views)
    full = [m for m, t in zip(views, stamps, strict=True) if t <= 20.0 + 1e-9]
    own = np.array([pose_xyt(m.poses[0]) for m in full]) - np.array(truth["a"])
    b = np.array([[m.poses[1].position.x, m.poses[1].position.y] for m in full]) - truth["b"][:2]
    d = np.array([[m.poses[2].position.x, m.poses[2].position.y] for m in full]) - truth["d"][:2]
    for err, sigma in ((own[:, 0], 0.05), (own[:, 2], 0.1), (b.ravel(), 0.05), (d.ravel(), 0.05)):
        assert np.std(err) == pytest.approx(sigma, rel=0.2)
        assert abs(np.mean(err)) < 4 * sigma / np.sqrt(len(err))
    lost = [m for m, t in zip(views, stamps, strict=True) if t >= 20.0 + 0.5 + 0.1]
    assert lost and all(np.isnan(m.poses[2].position.x) for m in lost)
    assert all(np.isfinite(m.poses[1].position.x) for m in lost)


@pytest.mark.parametrize(
    "args, expected",
    [
        (["--wall-timeout", "-5"], "--wall-timeout: got -5.0; must be a finite number > 0"),
        (["--lockstep-timeout", "nan"], "--lockstep-timeout: got nan; must be a finite number"),
        (["--stale-timeout", "0"], "--stale-timeout: got 0.0; must be a finite number > 0"),
        (["--real-time-factor", "-1"], "--real-time-factor: got -1.0; must be a finite number >="),
        (["--position-noise", "inf"], "--position-noise: got inf; must be a finite number >= 0"),
        (["--discovery", "MARS"], "--discovery: got 'MARS'; allowed: LOCALHOST, SUBNET"),
        # values that are not numbers at all: one line too (not argparse's usage block)
        (["--domain-id", "abc"], "--domain-id: got 'abc'; expected an integer in 0..232"),
        (["--domain-id", "1.5"], "--domain-id: got '1.5'; expected an integer in 0..232"),
        (["--domain-id", ""], "--domain-id: got ''; expected an integer in 0..232"),
        (["--wall-timeout", "abc"], "--wall-timeout: got 'abc'; must be a finite number > 0"),
        (["--wall-timeout", "1e999"], "--wall-timeout: got inf; must be a finite number > 0"),
        (["--cmd-timeout", "0.5s"], "--cmd-timeout: got '0.5s'; must be a finite number > 0"),
        (["--stale-timeout", "-"], "--stale-timeout: got '-'; must be a finite number > 0"),
        (["--lockstep-timeout", "x"], "--lockstep-timeout: got 'x'; must be a finite number"),
        (["--measurement-timeout", "0"], "--measurement-timeout: got 0.0; must be a finite num"),
        (["--measurement-timeout", "nan"], "--measurement-timeout: got nan; must be a finite"),
        (["--measurement-timeout", "5s"], "--measurement-timeout: got '5s'; must be a finite"),
        (["--real-time-factor", "fast"], "--real-time-factor: got 'fast'; must be a finite"),
        (["--position-noise", "2cm"], "--position-noise: got '2cm'; must be a finite number"),
        (["--heading-noise", "5deg"], "--heading-noise: got '5deg'; must be a finite number"),
    ],
)
def test_bad_launch_option_is_one_line_before_anything_starts(tmp_path, args, expected):
    out = tmp_path / "o"
    line = _one_error_line(
        run_circform("ros", "launch", str(FIG8), "--out", str(out), *args), "circform"
    )
    assert expected in line, line
    assert not (out / "processes.json").exists()


def test_bad_recover_paths_are_one_line(tmp_path):
    folder = tmp_path / "folder"
    folder.mkdir()
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"not a recording")
    cases = [
        ([str(folder)], f"MCAP: got '{folder}'; is a folder; expected a recording"),
        ([str(tmp_path / "nope.mcap")], f"MCAP: got '{tmp_path / 'nope.mcap'}'; no such file"),
        ([str(garbage)], "not an MCAP file"),
        ([str(garbage), "--out", str(folder)], f"--out: got '{folder}'; is a folder"),
        (
            [str(garbage), "--out", str(tmp_path / "no" / "x.mcap")],
            "its folder does not exist",
        ),
    ]
    for args, expected in cases:
        line = _one_error_line(run_circform("ros", "recover", *args), "circform")
        assert expected in line, (args, line)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder", "garbage.mcap"]
    assert list(folder.iterdir()) == []


def test_out_that_is_a_file_or_in_use_is_one_line(tmp_path):
    import fcntl

    afile = tmp_path / "afile"
    afile.write_text("")
    line = _one_error_line(
        run_circform("ros", "launch", str(FIG8), "--out", str(afile)), "circform"
    )
    assert (
        line == f"circform: error: --out: got '{afile}'; is a file, not a folder; choose a folder"
    )
    out = tmp_path / "busy"
    (out / "logs").mkdir(parents=True)
    with open(out / "logs" / "launch.lock", "w") as held:  # what a running launch holds
        fcntl.flock(held, fcntl.LOCK_EX)
        line = _one_error_line(
            run_circform("ros", "launch", str(FIG8), "--out", str(out)), "circform"
        )
    assert "another circform ros launch is writing there" in line
    assert not (out / "processes.json").exists()


class _Bench:
    """In-process helper node on simulated time that publishes ``/clock`` and spins with the
    node under test: every wait here is on a message, bounded by ``timeout`` wall seconds."""

    def __init__(self, node) -> None:
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rosgraph_msgs.msg import Clock

        self.node = node
        self.helper = Node("test_bench")
        self.clock_pub = self.helper.create_publisher(Clock, "/clock", 10)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(node)
        self.executor.add_node(self.helper)

    def spin_until(self, done, timeout: float = 20.0) -> None:
        deadline = time.monotonic() + timeout
        while not done():
            assert time.monotonic() < deadline, "timed out"
            self.executor.spin_once(timeout_sec=0.02)

    def set_clock(self, t_ns: int) -> None:
        from rosgraph_msgs.msg import Clock

        from circform.ros.messages import set_stamp

        msg = Clock()
        set_stamp(msg.clock, t_ns)
        self.clock_pub.publish(msg)
        # the node has the time once its clock reads it
        self.spin_until(lambda: self.node.get_clock().now().nanoseconds >= t_ns)

    def close(self) -> None:
        self.helper.destroy_node()
        self.node.destroy_node()


def test_a_controller_first_answers_a_measurement_on_cmd_vel_stamped(ros_env):
    """Before its first measurement a controller stops on ``cmd_vel`` only; its first
    ``cmd_vel_stamped`` answers a measurement (the fleet simulator starts lock-step on it); once
    its measurements are stale, stops go on ``cmd_vel_stamped`` too, stamped with its clock."""
    import rclpy
    from geometry_msgs.msg import Pose, PoseArray, Twist, TwistStamped

    from circform.ros.controller import make_node
    from circform.ros.messages import set_pose, set_stamp, stamp_seconds

    rclpy.init(args=["--ros-args", *GOOD, "-p", "use_sim_time:=true"])
    try:
        bench = _Bench(make_node())
        h = bench.helper
        plain, stamped = [], []
        h.create_subscription(Twist, "/robot0/cmd_vel", plain.append, 100)
        h.create_subscription(TwistStamped, "/robot0/cmd_vel_stamped", stamped.append, 100)
        tracked = h.create_publisher(PoseArray, "/robot0/tracked", 10)
        bench.spin_until(
            lambda: h.count_subscribers("/robot0/tracked") and h.count_publishers("/robot0/cmd_vel")
        )
        for k in range(1, 11):  # 1 s of simulated time, no measurement: stops on cmd_vel only
            bench.set_clock(k * 100_000_000)
        bench.spin_until(lambda: len(plain) >= 5)
        assert all((m.linear.x, m.angular.z) == (0.0, 0.0) for m in plain)
        assert stamped == []
        msg = PoseArray()
        set_stamp(msg.header.stamp, 1_000_000_000)
        for xy in ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)):
            pose = Pose()
            set_pose(pose, *xy)
            msg.poses.append(pose)
        tracked.publish(msg)
        bench.spin_until(lambda: len(stamped) >= 1)
        first = stamped[0]
        assert stamp_seconds(first.header.stamp) == 1.0 and first.twist.linear.x == 0.2
        for k in range(11, 18):  # 0.7 s later the measurement is stale: stamped stops
            bench.set_clock(k * 100_000_000)
        bench.spin_until(lambda: stamped[-1].twist.linear.x == 0.0)
        stop = stamped[-1]
        assert stamp_seconds(stop.header.stamp) > 1.5 and stop.twist.angular.z == 0.0
        bench.close()
    finally:
        rclpy.try_shutdown()


def test_the_tracker_says_which_stamp_it_has_measured(ros_env):
    """``/circform/measured`` carries the stamp of each complete set once its views are out,
    never a stamp whose set is incomplete (the fleet simulator's lock-step waits for it)."""
    import rclpy
    from geometry_msgs.msg import PoseArray
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock

    from circform.ros import MEASURED_TOPIC
    from circform.ros.messages import set_pose, set_stamp, stamp_seconds
    from circform.ros.tracker import make_node

    rclpy.init(args=["--ros-args", "-p", "robots:=[a, b, c]"])
    try:
        bench = _Bench(make_node())
        h = bench.helper
        pubs = {r: h.create_publisher(Odometry, f"/{r}/odom", 100) for r in "abc"}
        acks, views = [], []
        h.create_subscription(Clock, MEASURED_TOPIC, lambda m: acks.append(m.clock), 100)
        h.create_subscription(PoseArray, "/c/tracked", views.append, 100)
        bench.spin_until(
            lambda: (
                all(h.count_subscribers(f"/{r}/odom") for r in "abc")
                and h.count_publishers(MEASURED_TOPIC)
                and h.count_publishers("/c/tracked")
            )
        )

        def send(k: int, robots: str) -> None:
            for r in robots:
                msg = Odometry()
                set_stamp(msg.header.stamp, k * 100_000_000)
                set_pose(msg.pose.pose, float(k), 0.0, 0.0)
                pubs[r].publish(msg)

        send(1, "abc")
        bench.spin_until(lambda: len(acks) >= 1 and len(views) >= 1)
        send(2, "ab")  # c's odometry of step 2 is late: no ack of step 2 yet
        send(3, "abc")
        bench.spin_until(lambda: len(acks) >= 2 and len(views) >= 2)
        steps = [round(stamp_seconds(a) * 10) for a in acks]
        assert steps == [1, 3]
        # the views of the acknowledged stamps, and only those
        assert [round(stamp_seconds(v.header.stamp) * 10) for v in views] == [1, 3]
        bench.close()
    finally:
        rclpy.try_shutdown()
