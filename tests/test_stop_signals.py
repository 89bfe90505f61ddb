"""Stop signals (SIGINT, SIGTERM, SIGHUP) are never lost (:mod:`circform.stop`).

In this process: the stop state, deferred sections, library calls untouched, and the compiled
path of a CLI run (in spans, checking for a stop between them) giving the same bits as one call.
In subprocesses (``tests/signal_child.py``): a `circform` command sends itself the signal on an
event of the run (a simulated step, a compiled span, a sweep part, the clean-up or the commit
of its output folder), never on a timer; the exception the handler raises is either let go up
or swallowed at once (as Cython's memoryview set-up swallowed it in 1 run in 15-80): the run
stops within one step or span either way, exits 128 + the signal, and leaves its folder whole.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from circform import stop
from circform.analysis.summary import RUN_STATUSES, mark_degraded, run_status
from circform.fast import backend as fast_backend
from circform.sim import make_problem, simulate
from tests.test_hostile_cli import CONFIG as HOSTILE_CONFIG
from tests.test_sim_observe import CASES, assert_same_bits, kwargs_of

CHILD = Path(__file__).with_name("signal_child.py")
SIGNALS = [signal.SIGINT, signal.SIGTERM, signal.SIGHUP]
CHILD_TIMEOUT_S = 300  # a hang guard for a loaded machine, not a speed requirement


@pytest.fixture
def handling():
    """This test inside :func:`circform.stop.handling` (our handlers take SIGINT/TERM/HUP)."""
    with stop.handling():
        assert stop.armed()
        for sig in SIGNALS:
            assert signal.getsignal(sig) is stop._handler, sig  # never the default: no kill
        yield
    assert not stop.armed() and stop.requested() is None


# -- the stop state, in this process ---------------------------------------------------------


def test_library_calls_see_no_stop_state():
    before = {sig: signal.getsignal(sig) for sig in SIGNALS}
    assert not stop.armed()
    stop.request(signal.SIGTERM)  # outside handling: nothing recorded, nothing raised
    assert stop.requested() is None
    stop.check()
    with stop.deferred():
        pass
    assert {sig: signal.getsignal(sig) for sig in SIGNALS} == before


@pytest.mark.parametrize("signum", SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_a_signal_is_recorded_and_raised_and_checks_raise_again(handling, signum):
    with pytest.raises(stop.Terminated) as caught:
        signal.raise_signal(signum)
    assert caught.value.signum == signum and isinstance(caught.value, KeyboardInterrupt)
    assert stop.requested() == signum
    for _ in range(3):  # every later check raises: the stop is not lost once swallowed
        with pytest.raises(stop.Terminated, match=signal.Signals(signum).name):
            stop.check()


def test_the_first_signal_wins_and_a_deferred_section_is_not_cut(handling):
    done = []
    with pytest.raises(stop.Terminated) as caught:
        with stop.deferred():
            signal.raise_signal(signal.SIGHUP)  # recorded, not raised inside
            signal.raise_signal(signal.SIGTERM)
            done.append("the rest of the section")
    assert done == ["the rest of the section"]
    assert caught.value.signum == signal.SIGHUP == stop.requested()


def test_a_deferred_section_in_the_clean_up_of_a_stop_does_not_raise_again(handling):
    with pytest.raises(stop.Terminated) as caught:
        try:
            signal.raise_signal(signal.SIGTERM)
        except KeyboardInterrupt:
            with stop.deferred():  # clean-up: a second signal is only recorded
                signal.raise_signal(signal.SIGINT)
            raise
    assert caught.value.signum == signal.SIGTERM
    assert caught.value.__context__ is None  # the first exception, not a second one


def test_a_forked_child_does_not_inherit_the_stop_state(handling):
    signal.signal(signal.SIGHUP, signal.SIG_IGN)  # (restored by handling's exit)
    pid = os.fork()
    if pid == 0:  # the child: not handling, no request
        os._exit(0 if not stop.armed() and stop.requested() is None else 1)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0


def test_handling_leaves_an_ignored_signal_ignored():
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with stop.handling():
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) is stop._handler
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    finally:
        signal.signal(signal.SIGHUP, previous)


def test_reference_loop_raises_at_the_next_step(handling, monkeypatch):
    from circform.sim import reference

    steps = []

    class Counting:
        def __init__(self, *args, **kwargs) -> None:
            pass

        def update(self, k: int) -> None:
            steps.append(k)
            if k == 5:
                stop.request(signal.SIGTERM)  # as the handler does, its exception lost

        def close(self) -> None:
            pass

    monkeypatch.setattr(reference, "Progress", Counting)
    x0, kw = kwargs_of("rk4_ring_lanes")
    with pytest.raises(stop.Terminated):
        simulate(x0, backend="numpy", **kw)
    assert steps[-1] == 5  # no step after the request


# -- the compiled path of a CLI run: spans, the same bits -------------------------------------


def _count_spans(monkeypatch) -> list[int]:
    calls: list[int] = []
    span = fast_backend._Kernel.span

    def counted(self, *args):
        calls.append(args[1])
        return span(self, *args)

    monkeypatch.setattr(fast_backend._Kernel, "span", counted)
    return calls


@pytest.mark.parametrize("name", sorted(CASES))
def test_compiled_cli_run_checks_between_spans_and_keeps_the_bits(name, monkeypatch):
    x0, kw = kwargs_of(name)
    calls = _count_spans(monkeypatch)
    plain = simulate(x0, backend="numba", **kw)
    assert len(calls) == 1  # a library call: one kernel call, as before
    monkeypatch.setattr(fast_backend, "STOP_SPAN_PAIRS", 2_000)
    with stop.handling():
        handled = simulate(x0, backend="numba", **kw)
    assert len(calls) > 2  # the CLI run went in spans ...
    assert_same_bits(handled, plain)  # ... to the same bits


def test_compiled_parallel_driver_of_a_cli_run_keeps_the_bits(monkeypatch):
    x0, kw = kwargs_of("serial_swarm")
    plain = fast_backend.run(make_problem(x0, **kw), parallel=True)
    calls = _count_spans(monkeypatch)
    monkeypatch.setattr(fast_backend, "STOP_SPAN_PAIRS", 2_000)
    with stop.handling():
        handled = fast_backend.run(make_problem(x0, **kw), parallel=True)
    assert len(calls) > 2
    assert_same_bits(handled, plain)


def test_compiled_path_raises_before_the_next_span(handling, monkeypatch):
    x0, kw = kwargs_of("rk4_ring_lanes")
    monkeypatch.setattr(fast_backend, "STOP_SPAN_PAIRS", 2_000)
    calls: list[int] = []
    span = fast_backend._Kernel.span

    def requesting(self, *args):
        calls.append(1)
        out = span(self, *args)
        if len(calls) == 2:
            stop.request(signal.SIGHUP)
        return out

    monkeypatch.setattr(fast_backend._Kernel, "span", requesting)
    with pytest.raises(stop.Terminated):
        simulate(x0, backend="numba", **kw)
    assert len(calls) == 2


# -- summary.json status -----------------------------------------------------------------------


def test_summary_status_mirrors_the_trajectory_status():
    assert run_status("ok") == "ok"
    assert run_status("interrupted at t = 3.1 s (coincident measurements not counted)") == (
        "interrupted"
    )
    assert run_status("stopped: non-finite state at t = 2 s") == "stopped early"
    assert run_status("parent ended") == "stopped early"  # a ROS launch's reason
    assert {run_status(s) for s in ("ok", "interrupted", "stopped", "degraded: x")} == set(
        RUN_STATUSES
    )
    x0, kw = kwargs_of("rk4_ring_lanes")
    summary = simulate(x0, backend="numpy", **kw).summary()
    assert (summary["status"], summary["status_reason"]) == ("ok", None)
    mark_degraded(summary, "robots stood still up to 2.5 s (safety timeout)")
    assert summary["status"] == "degraded" and "2.5 s" in summary["status_reason"]
    stopped = {"status": "stopped early", "status_reason": "parent ended"}
    assert mark_degraded(dict(stopped), "x") == stopped  # an incomplete run stays so


@pytest.mark.parametrize(
    ("status", "expected"),
    [
        ("stopped: non-finite state at t = 2 s", "stopped early"),
        ("interrupted at t = 0.5 s (coincident measurements not counted)", "interrupted"),
    ],
)
def test_summary_json_carries_the_trajectory_status(tmp_path, status, expected):
    from dataclasses import replace

    from circform.io import write_run_outputs

    x0, kw = kwargs_of("rk4_ring_lanes")
    traj = replace(simulate(x0, backend="numpy", **kw), status=status)
    write_run_outputs(traj, tmp_path / "out", plots=False)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert (summary["status"], summary["status_reason"]) == (expected, status)


# -- a real command, signalled on an event of its run -----------------------------------------

CONFIG = (
    HOSTILE_CONFIG.replace("n = 4", "n = {n}")
    .replace("dt = 0.1", "dt = {dt}")
    .replace("t_final = 1.0", "t_final = {t_final}\nrecord_every = {record_every}")
    .replace('backend = "numpy"', 'backend = "{backend}"')
)  # the sampled law-(17) run of tests/test_hostile_cli.py, sized per driver


DRIVERS = {
    # name: config fields, the event, the count at which the signal goes. A compiled span of a
    # CLI run is ~2^26 pair evaluations (fast.backend.STOP_SPAN_PAIRS): 131072 steps of 4
    # robots in 32 lanes, 262144 of one 16-robot trial, 256 of 512 robots (parallel driver)
    "reference": (dict(n=4, dt=0.1, t_final=100.0, backend="numpy", record_every=1), "step", 50),
    "compiled-lanes": (
        dict(n=4, dt=0.01, t_final=4000.0, backend="numba", record_every=10),
        "span",
        2,
    ),
    "compiled-serial": (
        dict(n=16, dt=0.01, t_final=6000.0, backend="numba", record_every=10),
        "span",
        2,
    ),
    "compiled-parallel": (
        dict(n=512, dt=0.01, t_final=3.0, backend="numba", record_every=1),
        "span",
        1,
    ),
}
CASES_MID_RUN = [
    *[("reference", sig) for sig in SIGNALS],  # every signal through the handler
    ("compiled-lanes", signal.SIGHUP),  # each compiled driver with one of them
    ("compiled-serial", signal.SIGINT),
    ("compiled-parallel", signal.SIGTERM),
]


def run_child(events: str, signum: int, mode: str, argv: list[str]) -> tuple[int, str]:
    cmd = [sys.executable, str(CHILD), events, str(int(signum)), mode, "--", *argv]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=CHILD_TIMEOUT_S)
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc.returncode, proc.stderr


def fired(err: str, event: str) -> tuple[int | None, int]:
    """``(count when the signal went (None: never), last count)`` of ``event`` from the
    child's report."""
    line = next(x for x in err.splitlines() if x.startswith(f"signal-child: {event} "))
    first, last = (part.split("=")[1] for part in line.split()[2:4])
    return (None if first == "None" else int(first)), int(last)


def earlier_results(out: Path) -> None:
    out.mkdir()
    (out / "summary.json").write_text('{"earlier": true}')


def assert_left_as_it_was(out: Path) -> None:
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]
    assert (out / "summary.json").read_text() == '{"earlier": true}'


@pytest.mark.parametrize("mode", ["kill", "swallow"])
@pytest.mark.parametrize(
    ("driver", "signum"), CASES_MID_RUN, ids=[f"{d}-{s.name}" for d, s in CASES_MID_RUN]
)
def test_a_stop_signal_mid_run_stops_within_a_step_and_leaves_the_folder(
    tmp_path, driver, signum, mode
):
    fields, event, k = DRIVERS[driver]
    config = tmp_path / "run.toml"
    config.write_text(CONFIG.format(**fields))
    out = tmp_path / "out"
    earlier_results(out)
    rc, err = run_child(f"{event}:{k}", signum, mode, ["run", str(config), "--out", str(out),
                        "--no-plots", "--quiet"])  # fmt: skip
    assert rc == 128 + signum, err
    assert f"circform: interrupted ({signal.Signals(signum).name})" in err
    assert fired(err, event) == (k, k)  # not one step (span) more after the signal
    assert_left_as_it_was(out)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_second_signal_while_unwinding_leaves_the_folder_whole(tmp_path, signum):
    config = tmp_path / "run.toml"
    config.write_text(CONFIG.format(**DRIVERS["reference"][0]))
    out = tmp_path / "out"
    earlier_results(out)
    # the first signal at step 20, the second while the staging folder is being removed
    rc, err = run_child("step:20,rmtree:1", signum, "kill", ["run", str(config), "--out",
                        str(out), "--no-plots", "--quiet"])  # fmt: skip
    assert rc == 128 + signum, err
    assert fired(err, "rmtree") == (1, 1)
    assert err.count("circform: interrupted") == 1
    assert_left_as_it_was(out)


@pytest.mark.parametrize("mode", ["kill", "swallow"])
def test_a_signal_as_the_staging_folder_is_made_leaves_no_staging_folder(tmp_path, mode):
    """Found by bench/signal_loss.py (1 round in 200): a SIGINT right after the staging
    folder's mkdir, before the clean-up that removes it was in place, left it behind."""
    config = tmp_path / "run.toml"
    config.write_text(CONFIG.format(**DRIVERS["reference"][0]))
    out = tmp_path / "out"
    earlier_results(out)
    rc, err = run_child("staged:1,step:1000", signal.SIGINT, mode, ["run", str(config),
                        "--out", str(out), "--no-plots", "--quiet"])  # fmt: skip
    assert rc == 128 + signal.SIGINT, err
    assert fired(err, "staged") == (1, 1) and fired(err, "step")[1] == 0  # no step ran
    assert_left_as_it_was(out)


@pytest.mark.parametrize("mode", ["kill", "swallow"])
def test_a_signal_during_the_commit_lands_after_it(tmp_path, mode):
    """The results are moved into place whole (not old and new files mixed), then the stop."""
    config = tmp_path / "run.toml"
    config.write_text(CONFIG.format(**{**DRIVERS["reference"][0], "t_final": 5.0}))
    out = tmp_path / "out"
    rc, err = run_child("replace:1", signal.SIGTERM, mode, ["run", str(config), "--out",
                        str(out), "--no-plots", "--quiet"])  # fmt: skip
    assert rc == 128 + signal.SIGTERM, err
    assert fired(err, "replace")[1] >= 3  # summary, trajectory, manifest: all moved
    assert sorted(p.name for p in out.iterdir()) == [
        ".circform-outputs.json", "summary.json", "trajectory.npz"
    ]  # fmt: skip
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["steps"] == 50


SWEEP_EXECUTORS = {
    "in-process-kill": (["--workers", "1"], "kill"),
    "in-process-swallow": (["--workers", "1"], "swallow"),
    "pool-kill": (["--workers", "2"], "kill"),
    "pool-swallow": (["--workers", "2"], "swallow"),
    "dask-local-swallow": (["--dask", "local", "--workers", "2"], "swallow"),
}


@pytest.mark.parametrize("case", sorted(SWEEP_EXECUTORS))
def test_a_sweep_stops_after_the_part_it_was_writing(tmp_path, case):
    executor, mode = SWEEP_EXECUTORS[case]
    import tomli_w

    spec = {
        "base": {
            "robots": {"n": 4, "v": 0.2},
            "law": {"kind": "bearing_only", "omega0": 0.2, "kappa": 0.1},
            "sim": {"integrator": "sampled", "dt": 0.1, "t_final": 5.0, "backend": "numpy"},
        },
        "sweep": {"name": "stop", "seed": 1, "trials": 16, "chunk": 1, "grid": {"robots.n": [4]}},
    }
    path = tmp_path / "sweep.toml"
    path.write_text(tomli_w.dumps(spec))
    out = tmp_path / "out"
    argv = ["sweep", str(path), "--out", str(out), *executor, "--no-plots", "--quiet"]
    rc, err = run_child("part:3", signal.SIGTERM, mode, argv)
    assert rc == 128 + signal.SIGTERM, err
    assert fired(err, "part") == (3, 3)  # no part written after the signal
    assert len(list((out / "parts").glob("part-*.parquet"))) == 3
    assert not (out / "trials.parquet").exists() and not (out / "summary.json").exists()
    assert not list((out / "parts").glob("*.tmp"))
