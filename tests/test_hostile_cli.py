"""Hostile command lines, by class: every number and path argument of every subcommand, values
refused downstream named by the flag typed, outputs that are not regular files, sweep specs and
sweep folders, figures written atomically. In-process (``main(argv)``), no simulation beyond a
second of simulated time."""

from __future__ import annotations

import argparse
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from circform.cli.main import build_parser, main

REPO = Path(__file__).resolve().parents[1]
CONFIG = """
[robots]
n = 4
v = 0.2
[law]
kind = "bearing_only"
omega0 = 0.2
kappa = 0.1
[sim]
integrator = "sampled"
dt = 0.1
t_final = 1.0
backend = "numpy"
"""


def run_cli(argv: list[str], capsys) -> tuple[int, str]:
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err


def _typed_actions(parser: argparse.ArgumentParser, prefix: str = ""):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _typed_actions(sub, f"{prefix} {name}".strip())
        elif action.type is not None and action.option_strings:
            yield prefix, action


ACTIONS = list(_typed_actions(build_parser()))


def test_every_number_and_path_flag_is_checked():
    """No ``type=float`` / ``int`` / ``Path`` is left plain: NaN, an integer beyond int64 and ''
    are refused in one line naming the flag (the walk in ``build_parser``)."""
    assert len(ACTIONS) > 30
    for _command, action in ACTIONS:
        assert action.type not in (float, int, Path), action.option_strings


@pytest.mark.parametrize(
    ("command", "flag", "bad", "shown"),
    [
        (command, action.option_strings[-1], bad, shown)
        for command, action in ACTIONS
        for bad, plain, shown in (
            ("nan", float, "got nan; expected a number, not NaN"),
            ("-nan", float, "got -nan; expected a number, not NaN"),
            ("abc", float, "got 'abc'; expected a number"),
            (str(2**64), int, f"got {2**64}; expected an integer within int64"),
            ("", Path, "got ''; expected a file or folder name"),
        )
        if action.type.plain is plain
    ],
)
def test_a_non_finite_number_or_empty_path_names_the_flag(command, flag, bad, shown, capsys):
    argv = [*command.split(), f"{flag}={bad}", *_required(command)]
    rc, err = run_cli(argv, capsys)
    assert rc == 2
    assert err.strip().splitlines() == [f"circform: error: {flag}: {shown}"], err


def _required(command: str) -> list[str]:
    positional = {"run": ["c.toml"], "sweep": ["s.toml"], "robustness": ["c.toml"]}
    positional |= {"animate": ["t", "--out", "a.gif"], "report": ["r"], "analyze camera": ["c"]}
    return positional.get(command, [])


@pytest.fixture
def config(tmp_path) -> Path:
    path = tmp_path / "c.toml"
    path.write_text(CONFIG)
    return path


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run")
    (out / "c.toml").write_text(CONFIG)
    assert main(["run", str(out / "c.toml"), "--out", str(out / "r"), "--no-plots", "--quiet"]) == 0
    return out / "r"


@pytest.mark.parametrize(
    ("argv", "shown"),
    [
        (["analyze", "ring", "--omega0", "0"], "--omega0 (law.omega0): got 0.0"),
        (["analyze", "ring", "--omega0", "1e308"], "--omega0: got 1e+308; is too large"),
        (["analyze", "roa", "--n", "3", "--trials", "1", "--seed=-1"], "--seed: got -1"),
        (["analyze", "roa", "--n", "3", "--trials", "1", "--batch", "0"], "--batch: got 0"),
        (
            ["analyze", "roa", "--n", "3", "--trials", "1", "--t-final=-1"],
            "--t-final (sim.t_final): got -1.0",
        ),
    ],
)
def test_a_value_refused_downstream_is_named_by_its_flag(argv, shown, capsys):
    rc, err = run_cli(argv, capsys)
    assert rc == 2 and shown in err.strip().splitlines()[-1], err


@pytest.mark.parametrize(
    ("flags", "shown"),
    [
        (["--fps", "0"], "--fps: got 0.0"),
        (["--fps", "1e9"], "--fps: got 1000000000.0; the video would have"),
        (["--trial=-1"], "--trial: got -1"),
        (["--speed", "1e-13"], "--speed: got 1e-13; is too small"),
    ],
)
def test_animate_flags_are_named(run_dir, tmp_path, flags, shown, capsys):
    rc, err = run_cli(["animate", str(run_dir), "--out", str(tmp_path / "a.gif"), *flags], capsys)
    assert rc == 2 and shown in err, err


@pytest.mark.parametrize(
    ("flags", "shown"),
    [
        (["--order-tol=-1"], "--order-tol: got -1.0"),
        (["--spread-tol", "1e13"], "--spread-tol: got 10000000000000.0; is too large"),
    ],
)
def test_robustness_flags_are_named(config, tmp_path, flags, shown, capsys):
    argv = ["robustness", str(config), "--out", str(tmp_path / "rb"), "--seeds", "1", *flags]
    rc, err = run_cli(argv, capsys)
    assert rc == 2 and shown in err, err


@pytest.mark.parametrize(
    ("text", "shown"),
    [
        ("=3", "--set: got '=3'"),
        ("law.kappa=1e308", "law.kappa: got 1e+308"),
        ("sim.control_dt=0.15", "sim.control_dt: got 0.15"),
        ("sim.backend=gpu", "sim.backend: got 'gpu'"),
    ],
)
def test_set_overrides_are_refused_by_field(config, tmp_path, text, shown, capsys):
    argv = ["run", str(config), "--out", str(tmp_path / "o"), "--quiet", "--set", text]
    rc, err = run_cli(argv, capsys)
    assert rc == 2 and shown in err, err
    assert not (tmp_path / "o").exists()


@pytest.fixture
def device(tmp_path) -> Path:
    """A null device of our own: a writer that replaced it would break this one only."""
    if os.geteuid() != 0:
        pytest.skip("mknod of a character device needs root")
    path = tmp_path / "device"
    os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    return path


def test_outputs_never_replace_a_device_or_fifo(run_dir, config, device, tmp_path, capsys):
    """`report --out /dev/null` as root once replaced the device by a regular file."""
    fifo = tmp_path / "fifo.html"
    os.mkfifo(fifo)
    for out in (device, fifo):
        rc, err = run_cli(["report", str(run_dir), "--out", str(out), "--no-animation"], capsys)
        assert rc == 2 and "is not a regular file" in err and str(out) in err, err
    fifo_gif = tmp_path / "f.gif"
    os.mkfifo(fifo_gif)
    rc, err = run_cli(["animate", str(run_dir), "--out", str(fifo_gif), "--quiet"], capsys)
    assert rc == 2 and "is not a regular file" in err
    out = tmp_path / "run-out"
    out.mkdir()
    os.mknod(out / "summary.json", 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    rc, err = run_cli(["run", str(config), "--out", str(out), "--quiet"], capsys)
    assert rc == 2 and "summary.json is not a regular file" in err, err
    assert stat.S_ISCHR(device.stat().st_mode) and stat.S_ISCHR(
        (out / "summary.json").stat().st_mode
    )
    assert fifo.is_fifo() and fifo_gif.is_fifo()


LONG = CONFIG.replace("t_final = 1.0", "t_final = 100000.0").replace("dt = 0.1", "dt = 0.01")


HANG_S = 300.0
"""Wall seconds that only turn a hang into a failure: a loaded machine (load 18 on 2 cores) is
10-20 times slower than an idle one, and the run asked to stop has 10^7 steps to go (hours), so
a lost stop is a hang whatever the machine's speed."""


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_sigterm_mid_run_leaves_the_folder_as_it_was(tmp_path, signum):
    """SIGTERM/SIGHUP unwind like Ctrl-C: the staging folder goes, earlier results stay, exit
    128 + signal. Triggered on an event (the staging folder exists), not on a timer. The signal
    lands wherever the command is (often in the lazy import of numpy.random, whose Cython set-up
    swallowed it, 1 run in 15-80): the recorded stop request still stops it
    (tests/test_stop_signals.py makes each place deterministic). Waits are hang bounds only
    (the run was 60 s once at load 18); a run still going then has its stacks shown."""
    config = tmp_path / "long.toml"
    config.write_text(LONG)
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"earlier": true}')
    cmd = [sys.executable, "-m", "circform.cli.main", "run", str(config), "--out", str(out)]
    env = {**os.environ, "PYTHONFAULTHANDLER": "1"}  # SIGABRT shows where a hung run is
    proc = subprocess.Popen(
        [*cmd, "--no-plots", "--quiet"], stderr=subprocess.PIPE, text=True, env=env
    )
    try:
        deadline = time.monotonic() + HANG_S
        while not any(p.name.startswith(".circform-staging") for p in out.iterdir()):
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.05)  # polling a folder: nothing to wait on
        proc.send_signal(signum)
        try:
            _, err = proc.communicate(timeout=HANG_S)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGABRT)
            _, err = proc.communicate(timeout=HANG_S)
            pytest.fail(f"not stopped {HANG_S} s after {signal.Signals(signum).name}:\n{err}")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + signum, err
    assert "Traceback" not in err and "interrupted" in err
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]
    assert (out / "summary.json").read_text() == '{"earlier": true}'


def test_stdout_closed_before_start_is_not_a_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "circform.cli.main", "analyze", "ring", "--n", "4"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        timeout=HANG_S,
        preexec_fn=lambda: os.close(1),  # fd 1 closed: Python's sys.stdout is None
    )
    assert "Traceback" not in proc.stderr and proc.returncode == 0, proc.stderr
