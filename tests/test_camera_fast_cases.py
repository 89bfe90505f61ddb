"""The compiled camera path's later cases equal the reference: the pursuit laws' ``error = "arc"``,
marker IDs (with misreads) on graphs other than the complete one, the recorded forward speed,
and a CLI run in spans (a stop acted on between two spans; the same bits as one call).

Each compiled case against the reference over several seeds, with bearing noise, centroid
noise, occlusion, misreads and false detections where they combine (tests/test_camera_fast.py
holds the earlier cases and the pursuit avoidance law's comparison against the loop's own
round-off sensitivity)."""

from __future__ import annotations

import signal
from dataclasses import replace
from functools import partial

import numpy as np
import pytest

from circform import stop
from circform.fast import camera_loop
from circform.fast.camera_laws import Choice, NotCompiled, camera_law, law_unsupported
from circform.graphs import complete, directed_ring, from_edges, ring
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw, balanced_d0
from circform.laws.bearing_pursuit import BearingPursuitLaw
from circform.laws.pursuit_avoidance import PursuitAvoidanceLaw
from circform.sensing.camera import CameraSensor
from circform.sensing.camera_model import CameraModel
from circform.sim import make_problem, random_initial_states, simulate
from tests import test_camera_fast
from tests.test_sim_observe import assert_same_bits

N = 5
FALSE = {"false_rate": 0.6, "max_false": 2}
NOISE = {"noise_deg": 1.0, "centroid_noise_px": 0.5}
# examples/cameras/fov270_avoid.toml's camera, and its mirror image for clockwise laws
OMNI270 = CameraModel(fov_deg=270.0, lens="omni", yaw_deg=99.0, width_noise_px=0.5, **NOISE)
OMNI270_CW = CameraModel(fov_deg=270.0, lens="omni", yaw_deg=-99.0, width_noise_px=0.5, **NOISE)
PINHOLE120 = CameraModel(fov_deg=120.0, yaw_deg=60.0, quantum_px=0.7, **NOISE)
ARC = {
    "ccw": BearingPursuitLaw(0.2, 0.5, N, omega_search=1.0, error="arc"),
    "cw": BearingPursuitLaw(-0.2, 0.5, N, omega_search=-1.0, error="arc"),
    "cut-60": BearingPursuitLaw(0.2, 0.8, N, cut_deg=-60.0, error="arc"),
    "cut400": BearingPursuitLaw(0.2, 0.5, N, cut_deg=400.0, omega_search=0.6, error="arc"),
}


run = partial(test_camera_fast.run, t_final=20.0)  # (law, cam, backend, x0=, seed=, ...)


def starts(seed: int, batch: int = 6) -> np.ndarray:
    return random_initial_states(np.random.default_rng(400 + seed), batch, N, arena=3.0)


def assert_equal_to_round_off(fast, ref) -> None:
    """Compiled equals reference: states and commands to 1e-9 (round-off, summed in another
    order), the counts, the seen slots and the recorded speed exactly."""
    np.testing.assert_allclose(fast.x, ref.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.omega, ref.omega, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fast.n_visible, ref.n_visible)
    np.testing.assert_array_equal(fast.seen, ref.seen)
    assert fast.speed is not None and fast.speed.dtype == ref.speed.dtype
    np.testing.assert_array_equal(fast.speed, ref.speed)
    np.testing.assert_array_equal(fast.t, ref.t)
    assert fast.n_visible.sum() > 0


# -- error = "arc" ------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(
    "law_key, cam, identity, misid",
    [
        ("ccw", OMNI270, "anonymous", 0.0),
        ("cw", OMNI270_CW, "anonymous", 0.0),
        ("cut-60", PINHOLE120, "anonymous", 0.0),
        ("cut400", CameraModel(fov_deg=90.0, yaw_deg=36.0, **NOISE, **FALSE), "anonymous", 0.0),
        ("ccw", CameraModel(fov_deg=270.0, lens="omni", yaw_deg=99.0, **FALSE), "marker", 0.1),
    ],
    ids=["omni270", "omni270-cw", "pinhole120-cut-60", "pinhole90-cut400-false",
         "omni270-markers-false"],
)  # fmt: skip
def test_pursuit_arc_error_compiled_equals_reference(seed, law_key, cam, identity, misid):
    law = ARC[law_key]
    assert unsupported_reason(law, cam, identity, misid) is None
    x0 = starts(seed)
    kw = dict(x0=x0, seed=seed, identity=identity, misid=misid)
    ref = run(law, cam, "numpy", **kw)
    fast = run(law, cam, "camera", **kw)
    assert_equal_to_round_off(fast, ref)


def unsupported_reason(law, cam, identity="anonymous", misid=0.0, graph=None):
    sensor = CameraSensor(cam, identity=identity, misid_rate=misid)
    problem = make_problem(
        starts(0, 2), graph=graph or complete(N), law=law, sensor=sensor, v=0.2, dt=0.1,
        t_final=1.0, integrator="sampled",
    )  # fmt: skip
    return camera_loop.unsupported(problem)


def test_the_arc_error_is_what_the_kernel_runs_where_it_differs_from_wrap():
    """On the states the arc law visits, the compiled command is the reference's to 1e-12 per
    evaluation, and is not the wrapped law's wherever the pursued robot sits behind-right
    (between pi/N - pi and the cut): the arc slot is read, and only there."""
    law = ARC["ccw"]
    wrap = BearingPursuitLaw(0.2, 0.5, N, omega_search=1.0, error="wrap")
    # a lens on the sector behind-right, where the two errors differ (-144 to -90 deg)
    omni = CameraModel(fov_deg=90.0, lens="omni", yaw_deg=-117.0, **NOISE)
    x0 = starts(3, 8)
    states = run(law, omni, "numpy", x0=x0, seed=3).x.reshape(-1, N, 3)
    one = {}
    for key, which, backend in (("ref", law, "numpy"), ("arc", law, "camera"),
                                ("wrap", wrap, "camera")):  # fmt: skip
        one[key] = run(which, omni, backend, x0=states, seed=3, t_final=0.1).omega[:, 0]
    np.testing.assert_allclose(one["arc"], one["ref"], rtol=0, atol=1e-12)
    differs = np.abs(one["arc"] - one["wrap"]) > 1e-9
    assert differs.sum() > 50  # the arc branch acted on many visited states ...
    # ... by exactly 2 pi kappa: the same bearing, the other way round (saturated at 1.5)
    gap = np.abs(one["arc"] - one["wrap"])[differs]
    limited = (np.abs(one["arc"]) == 1.5) | (np.abs(one["wrap"]) == 1.5)
    assert np.all((np.abs(gap - 2 * np.pi * 0.5) < 1e-9) | limited[differs])
    lawp, _ = camera_law(law)
    assert lawp[-1] == 1.0 and camera_law(wrap)[0][-1] == 0.0


def test_arc_error_closed_form_behind_right():
    """Robot 0 sees one robot, at -120 deg (exact: no noise, no pixels): the arc error is
    ((-120 + 90) mod 360) - 90 - 36 = 204 deg, turning left; the wrapped one -156 deg."""
    cam = CameraModel(fov_deg=90.0, lens="omni", yaw_deg=-117.0, centroid_noise_px=0.0,
                      quantum_px=0.0, detect_half_px=0.0, occlusion=False)  # fmt: skip
    a = np.radians(-120.0)
    x0 = np.array([[[0, 0, 0], [np.cos(a), np.sin(a), 0], [0, 2, 0], [-2, 2, 0], [2, 2, 0]]])
    for error, e_deg in (("arc", 204.0), ("wrap", -156.0)):
        law = BearingPursuitLaw(0.2, 0.2, N, error=error)
        for backend in ("numpy", "camera"):
            om = run(law, cam, backend, x0=x0, seed=0, t_final=0.1).omega[0, 0, 0]
            assert om == pytest.approx(0.2 + 0.2 * np.radians(e_deg), abs=1e-12), backend


def test_pursuit_avoidance_arc_is_compiled_and_equals_reference_per_evaluation():
    """examples/cameras/fov270_avoid.toml's law: per evaluation on every visited state to 1e-12;
    whole runs as close to the reference as the reference stays to itself under a 1e-15 m nudge
    of the start, within a factor 100 (the avoidance amplifies round-off in close encounters:
    test_pursuit_avoidance_compiled_equals_reference in tests/test_camera_fast.py)."""
    law = PursuitAvoidanceLaw(
        0.2, 0.5, N, safety_m=0.85, kappa_c=10.0, omega_search=1.0, error="arc"
    )
    assert unsupported_reason(law, OMNI270) is None
    for seed in (0, 1):
        x0 = starts(10 + seed, 8)
        ref = run(law, OMNI270, "numpy", x0=x0, seed=seed)
        states = ref.x.reshape(-1, N, 3)
        one_ref = run(law, OMNI270, "numpy", x0=states, seed=seed, t_final=0.1)
        one_fast = run(law, OMNI270, "camera", x0=states, seed=seed, t_final=0.1)
        np.testing.assert_allclose(one_fast.omega, one_ref.omega, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(one_fast.n_visible, one_ref.n_visible)
        fast = run(law, OMNI270, "camera", x0=x0, seed=seed)
        nudged = x0 + 1e-15 * np.random.default_rng(seed).standard_normal(x0.shape)
        own = np.abs(run(law, OMNI270, "numpy", x0=nudged, seed=seed).x - ref.x).max()
        assert np.abs(fast.x - ref.x).max() <= 100.0 * own + 1e-9
        np.testing.assert_array_equal(fast.speed, ref.speed)


def test_a_value_without_a_compiled_formula_is_named():
    choice = Choice(("wrap", "arc"))
    assert (choice("wrap"), choice("arc")) == (0.0, 1.0)
    with pytest.raises(NotCompiled, match="'spiral'"):
        choice("spiral")
    law = BearingPursuitLaw(0.2, 0.5, N)
    object.__setattr__(law, "error", "spiral")  # past the law's own validation
    assert law_unsupported(law) == "law.error 'spiral' (the compiled formula takes wrap, arc)"


# -- marker IDs on any graph -------------------------------------------------------------------

GRAPHS = {
    "ring": ring(N),
    "directed_ring": directed_ring(N),
    "custom": from_edges(N, [(0, 1), (1, 2), (2, 0), (3, 4), (4, 0), (0, 3)], directed=True),
}


def _law(key: str, graph):
    if key == "21":
        return BearingAvoidanceLaw(0.2, 0.08, 0.1, balanced_d0(graph, 1.0))
    return {
        "17": BearingOnlyLaw(0.2, 0.08),
        "17cw": BearingOnlyLaw(-0.2, 0.08),
        "pursuit": BearingPursuitLaw(0.2, 0.5, N, omega_search=1.0),
        "arc": ARC["ccw"],
    }[key]


MARKER_CASES = {
    "17-omni360-misid0.2": ("17", CameraModel(fov_deg=360.0, lens="omni", **NOISE), 0.2),
    "21-omni180-misid0.1-false": (
        "21", CameraModel(fov_deg=180.0, lens="omni", yaw_deg=90.0, **NOISE, **FALSE), 0.1
    ),
    "17cw-pinhole120-misid0.3-false": (
        "17cw", CameraModel(fov_deg=120.0, yaw_deg=-90.0, quantum_px=0.7, **FALSE), 0.3
    ),
    "pursuit-pinhole90-misid0.05": (
        "pursuit", CameraModel(fov_deg=90.0, yaw_deg=36.0, detect_half_px=2.0, **NOISE), 0.05
    ),
    "arc-omni270-misid0.1-false": ("arc", replace(OMNI270, **FALSE), 0.1),
}  # fmt: skip


@pytest.mark.filterwarnings("ignore:graph is directed")
@pytest.mark.filterwarnings("ignore:robots need different d0")
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("graph_key", list(GRAPHS))
@pytest.mark.parametrize("case", list(MARKER_CASES))
def test_marker_ids_on_other_graphs_compiled_equal_reference(case, graph_key, seed):
    """The law sums the detections whose marker reads as a neighbour's ID (the widest per
    neighbour slot): misreads feed a wrong neighbour, a false detection read as a neighbour's
    code counts as that neighbour, robots that are not neighbours are not summed."""
    key, cam, misid = MARKER_CASES[case]
    graph = GRAPHS[graph_key]
    law = _law(key, graph)
    assert unsupported_reason(law, cam, "marker", misid, graph) is None
    x0 = starts(20 + seed)
    kw = dict(x0=x0, seed=seed, graph=graph, identity="marker", misid=misid)
    ref = run(law, cam, "numpy", **kw)
    fast = run(law, cam, "camera", **kw)
    assert_equal_to_round_off(fast, ref)
    assert ref.n_visible.max() <= graph.neighbor_table().shape[1]


@pytest.mark.filterwarnings("ignore:graph is directed")
def test_marker_misreads_on_a_ring_act_in_the_kernel():
    """Misreads change what the ring's slots hold (against the true identities), and the graph
    matters (the complete graph's run differs)."""
    cam = CameraModel(fov_deg=360.0, lens="omni", **NOISE)
    law = _law("17", ring(N))
    kw = dict(x0=starts(30), seed=4, graph=ring(N))
    marker = run(law, cam, "camera", identity="marker", misid=0.3, **kw)
    clean = run(law, cam, "camera", identity="marker", misid=0.0, **kw)
    identified = run(law, cam, "camera", identity="identified", **kw)
    np.testing.assert_array_equal(clean.omega, identified.omega)  # right reads: true identities
    assert np.abs(marker.omega - identified.omega).max() > 1e-3
    complete_run = run(law, cam, "camera", identity="marker", misid=0.3,
                       **{**kw, "graph": complete(N)})  # fmt: skip
    assert complete_run.n_visible.max() > ring(N).neighbor_table().shape[1]


# -- the recorded speed -----------------------------------------------------------------------


def test_the_compiled_path_records_the_applied_speed_as_the_reference():
    cam = CameraModel(fov_deg=180.0, lens="omni", yaw_deg=90.0)
    x0 = starts(40, 3)
    for v in (0.2, 0.35):
        runs = [
            simulate(x0, graph=complete(N), law=BearingOnlyLaw(v, 0.08), v=v, dt=0.1,
                     t_final=3.0, integrator="sampled", control_dt=0.3, sensor=CameraSensor(cam),
                     record_every=2, rng=np.random.default_rng(0), backend=backend)
            for backend in ("numpy", "camera")
        ]  # fmt: skip
        ref, fast = runs
        assert fast.speed.shape == fast.omega.shape == ref.speed.shape
        np.testing.assert_array_equal(fast.speed, np.full(ref.omega.shape, v))
        np.testing.assert_array_equal(fast.speed, ref.speed)
        assert len(fast.contacts) == len(ref.contacts) == 0  # the kinematic plant: no contacts


# -- a CLI run in spans ------------------------------------------------------------------------


def _count_spans(monkeypatch) -> list[tuple[int, int]]:
    calls: list[tuple[int, int]] = []
    span = camera_loop._camera_span

    def counted(states, hold, nvis, batch, k0, k1, *rest):
        calls.append((k0, k1))
        return span(states, hold, nvis, batch, k0, k1, *rest)

    monkeypatch.setattr(camera_loop, "_camera_span", counted)
    return calls


SPAN_CASES = {
    # name: law, camera, run keywords (control_dt 0.3: a span is a whole number of periods)
    "arc-omni270-held": (ARC["ccw"], OMNI270, dict(control_dt=0.3)),
    "markers-ring-false": (
        _law("21", ring(N)), CameraModel(fov_deg=180.0, lens="omni", yaw_deg=90.0, **FALSE),
        dict(graph=ring(N), identity="marker", misid=0.2),
    ),
    "associate-ring": (
        _law("17", ring(N)), CameraModel(fov_deg=180.0, lens="omni", yaw_deg=90.0, **NOISE),
        dict(graph=ring(N), identity="associate", speed_mps=0.2, control_dt=0.2),
    ),
}  # fmt: skip


@pytest.mark.parametrize("case", list(SPAN_CASES))
def test_a_cli_camera_run_goes_in_spans_to_the_same_bits(case, monkeypatch):
    law, cam, kw = SPAN_CASES[case]
    x0 = starts(50, 40)  # two chunks of lanes
    calls = _count_spans(monkeypatch)
    plain = run(law, cam, "camera", x0=x0, seed=5, **kw)
    assert calls == [(0, 201)]  # a library call: the whole run in one kernel call
    calls.clear()
    monkeypatch.setattr(camera_loop.fast_backend, "STOP_SPAN_PAIRS", 200_000)
    with stop.handling():
        handled = run(law, cam, "camera", x0=x0, seed=5, **kw)
    assert len(calls) > 2  # the CLI run went in spans ...
    every = round(kw.get("control_dt", 0.1) / 0.1)
    assert all(k0 % every == 0 for k0, _ in calls)  # each starting at a control step
    assert [k1 for _, k1 in calls[:-1]] == [k0 for k0, _ in calls[1:]] and calls[-1][1] == 201
    assert_same_bits(handled, plain)  # ... to the same bits


def test_a_stop_during_a_compiled_camera_run_is_acted_on_at_the_next_span(monkeypatch):
    """The request lands (as the signal handler records it, its exception lost) during the
    second span: the run raises before the third, and no span runs after it."""
    law, cam, kw = SPAN_CASES["markers-ring-false"]
    monkeypatch.setattr(camera_loop.fast_backend, "STOP_SPAN_PAIRS", 200_000)
    calls: list[int] = []
    span = camera_loop._camera_span

    def requesting(*args):
        calls.append(args[4])
        span(*args)
        if len(calls) == 2:
            stop.request(signal.SIGTERM)

    monkeypatch.setattr(camera_loop, "_camera_span", requesting)
    with stop.handling():
        with pytest.raises(stop.Terminated) as caught:
            run(law, cam, "camera", x0=starts(51, 8), seed=0, **kw)
    assert caught.value.signum == signal.SIGTERM
    assert len(calls) == 2


def test_spans_cover_the_run_at_control_steps_and_are_sized_by_work():
    assert camera_loop.step_spans(201, 1, 1000) == [(0, 201)]
    assert camera_loop.step_spans(201, 3, 60) == [(0, 60), (60, 120), (120, 180), (180, 201)]
    with pytest.raises(ValueError, match="whole number"):
        camera_loop.step_spans(201, 3, 50)

    def steps(batch, identity="anonymous", graph=None, control_dt=0.1, **cam):
        x0 = random_initial_states(np.random.default_rng(0), 1, N, arena=3.0)
        sensor = CameraSensor(CameraModel(**cam), identity=identity)
        problem = make_problem(
            x0, graph=graph or complete(N), law=BearingOnlyLaw(0.2, 0.08), sensor=sensor, v=0.2,
            dt=0.1, t_final=200.0, integrator="sampled", control_dt=control_dt,
        )  # fmt: skip
        return camera_loop.camera_span_steps(problem, batch)

    base = steps(10_016)  # B = 10^4 in lanes of 32: ~2^26 ideal pairs, a few 10 ms of CPU
    per_lane = N * (N - 1) * 7.0 + N * (N - 1) * (N - 2) * 0.25 + N  # pairs, occlusion, steps
    for lanes in (32, 1_024, 10_016):  # inversely as the lanes computed
        assert steps(lanes) == int(2**26 // (lanes * per_lane))
    assert 20 <= base <= 100
    assert steps(10_016, occlusion=False) > base  # less work per image: longer spans
    assert steps(10_016, false_rate=0.5, max_false=3) < base  # more detections per image
    assert steps(10_016, identity="associate", graph=ring(N)) < base / 10  # the assignment
    held = steps(10_016, control_dt=0.5)
    assert held % 5 == 0 and held > 3 * base  # whole control periods; an image every 5 steps
    assert steps(10**9) == 1  # at least one step
