"""Association compiled in every case: the greedy associator, more robots than the permutation
table holds (the shortest augmenting path, as SciPy in the reference), false detections.

Each case against the reference over seeds, with the camera's default noise (centroid noise,
pixel quantum, detection probability, width noise) and occlusion by bodies, in crowded starts;
each also shows that the path it names ran (SciPy solved in the reference, false detections were
taken by tracks, the greedy gate matched). Batched equals looped; same seed, same bits;
``unsupported()`` names none of them."""

from __future__ import annotations

import numpy as np
import pytest

import circform.sensing.camera_association as association
from circform.fast.camera_loop import unsupported
from circform.graphs import ring
from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw, balanced_d0
from circform.laws.bearing_pursuit import BearingPursuitLaw
from circform.sensing.camera import CameraSensor
from circform.sensing.camera_model import CameraModel
from circform.sim import make_problem, random_initial_states, simulate

FALSE = {"false_rate": 0.8, "max_false": 2}
OMNI180 = {"fov_deg": 180.0, "lens": "omni", "yaw_deg": 90.0, "noise_deg": 1.0}
OMNI360 = {"fov_deg": 360.0, "lens": "omni", "noise_deg": 1.0}
# name: (association, robots, law, camera, sensor options)
CASES = {
    "greedy-17-omni180": ("greedy", 5, "17", CameraModel(**OMNI180), {}),
    "greedy-21-omni360-gate10": ("greedy", 5, "21", CameraModel(**OMNI360), {"gate_deg": 10.0}),
    "greedy-pursuit-pinhole90": (
        "greedy", 5, "pursuit", CameraModel(fov_deg=90.0, yaw_deg=36.0, noise_deg=1.0), {},
    ),
    "kalman-17-omni360-9robots": ("kalman", 9, "17", CameraModel(**OMNI360), {}),
    "kalman-21-omni180-8robots": ("kalman", 8, "21", CameraModel(**OMNI180), {"speed_mps": 0.2}),
    "kalman-17-omni360-false": ("kalman", 5, "17", CameraModel(**OMNI360, **FALSE), {}),
    "kalman-21-omni180-6robots-false": ("kalman", 6, "21", CameraModel(**OMNI180, **FALSE), {}),
    "greedy-17-omni360-8robots-false": ("greedy", 8, "17", CameraModel(**OMNI360, **FALSE), {}),
}  # fmt: skip


def _law(key: str, n: int):
    if key == "21":
        return BearingAvoidanceLaw(0.2, 0.08, 0.1, balanced_d0(ring(n), 1.0))
    if key == "pursuit":
        return BearingPursuitLaw(0.2, 0.5, n, omega_search=1.0)
    return BearingOnlyLaw(0.2, 0.08)


def _run(case: str, backend: str, x0: np.ndarray, seed: int, t_final: float = 20.0, camera=None):
    assoc, n, law_key, cam, options = CASES[case]
    cam = cam if camera is None else camera
    sensor = CameraSensor(cam, identity="associate", association=assoc, **options)
    return simulate(
        x0, graph=ring(n), law=_law(law_key, n), v=0.2, dt=0.1, t_final=t_final,
        integrator="sampled", control_dt=0.1, omega_max=1.5, sensor=sensor, record_every=5,
        rng=np.random.default_rng(seed), backend=backend,
    )  # fmt: skip


def _starts(case: str, seed: int, trials: int = 6) -> np.ndarray:
    n = CASES[case][1]
    arena = 2.0 * np.sqrt(n / 5.0)  # as crowded as five robots in 2 m
    return random_initial_states(np.random.default_rng(400 + seed), trials, n, arena=arena)


class _Spy:
    """Counts, in the reference, SciPy solves and tracks that took a false detection."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, n: int) -> None:
        import scipy.optimize

        self.scipy_solves = 0
        self.false_taken = 0
        self.greedy_pairs = 0
        solve = scipy.optimize.linear_sum_assignment

        def counting_solve(cost):
            self.scipy_solves += 1
            return solve(cost)

        assign, greedy = association._assign, association._greedy

        def counting_assign(cost, miss):
            pick = assign(cost, miss)
            self.false_taken += int(np.sum(pick >= n))
            return pick

        def counting_greedy(cost):
            pick = greedy(cost)
            self.greedy_pairs += int(np.sum(pick >= 0))
            self.false_taken += int(np.sum(pick >= n))
            return pick

        monkeypatch.setattr(scipy.optimize, "linear_sum_assignment", counting_solve)
        monkeypatch.setattr(association, "_assign", counting_assign)
        monkeypatch.setattr(association, "_greedy", counting_greedy)


@pytest.mark.filterwarnings("ignore:graph is directed")
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("case", list(CASES))
def test_compiled_association_equals_reference(case, seed, monkeypatch):
    assoc, n, _, cam, _ = CASES[case]
    x0 = _starts(case, seed)
    spy = _Spy(monkeypatch, n)
    ref = _run(case, "numpy", x0, seed)
    fast = _run(case, "camera", x0, seed)
    np.testing.assert_allclose(fast.x, ref.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.omega, ref.omega, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fast.n_visible, ref.n_visible)
    np.testing.assert_array_equal(fast.seen, ref.seen)
    np.testing.assert_array_equal(fast.mislabeled, ref.mislabeled)
    assert ref.mislabeled is not None and ref.n_visible.sum() > 0
    columns = n + (cam.max_false if cam.false_rate > 0 else 0)
    if assoc == "kalman" and columns > association.MAX_PERMUTATION_SIZE:
        assert spy.scipy_solves > 1000  # the reference solved by SciPy: the compiled path matched
    if assoc == "greedy":
        assert spy.greedy_pairs > 1000
    if cam.false_rate > 0:
        assert spy.false_taken > 0  # false detections were taken by tracks, in both


def test_false_detections_change_the_associated_run():
    """The compiled path does not ignore false detections: the same run without them differs."""
    case = "kalman-17-omni360-false"
    x0 = _starts(case, 0)
    with_false = _run(case, "camera", x0, 0)
    without = _run(case, "camera", x0, 0, camera=CameraModel(**OMNI360))
    assert np.abs(with_false.omega - without.omega).max() > 1e-3


def test_association_trials_do_not_depend_on_the_batch_and_same_seed_same_bits():
    """Noisy trials with false detections: a trial's run is a function of its index (the draws
    are counter-based), not of its lane, chunk or batch size; the same seed gives the same
    bits, another seed another run."""
    case = "greedy-17-omni360-8robots-false"
    x0 = _starts(case, 3, trials=40)  # two chunks of lanes
    many = _run(case, "camera", x0, 4, t_final=10.0)
    few = _run(case, "camera", x0[:3], 4, t_final=10.0)
    np.testing.assert_array_equal(few.x, many.x[:3])
    np.testing.assert_array_equal(few.omega, many.omega[:3])
    again = _run(case, "camera", x0[:3], 4, t_final=10.0)
    other = _run(case, "camera", x0[:3], 5, t_final=10.0)
    np.testing.assert_array_equal(few.x, again.x)
    assert not np.array_equal(few.x, other.x)


def test_association_batched_equals_looped_without_noise():
    clean = CameraModel(
        **OMNI360 | {"noise_deg": 0.0}, centroid_noise_px=0.0, quantum_px=0.0, detect_half_px=0.0,
        width_noise_px=0.0,
    )  # fmt: skip
    for case in ("kalman-17-omni360-9robots", "greedy-17-omni180"):
        x0 = _starts(case, 3, trials=3)
        together = _run(case, "camera", x0, 4, t_final=10.0, camera=clean)
        for b in range(x0.shape[0]):
            alone = _run(case, "camera", x0[b : b + 1], 4, t_final=10.0, camera=clean)
            np.testing.assert_array_equal(alone.x[0], together.x[b])


@pytest.mark.parametrize("case", list(CASES))
def test_unsupported_names_no_association_case(case):
    x0 = _starts(case, 0, trials=2)
    assoc, n, law_key, cam, options = CASES[case]
    sensor = CameraSensor(cam, identity="associate", association=assoc, **options)
    problem = make_problem(
        x0, graph=ring(n), law=_law(law_key, n), v=0.2, dt=0.1, t_final=1.0,
        integrator="sampled", sensor=sensor,
    )  # fmt: skip
    assert unsupported(problem) is None


def test_compiled_greedy_takes_the_reference_pairs_ties_included():
    """The kernel's greedy matching (candidates sorted once) picks what the reference's rescan
    (``argmin`` of the flattened costs, first in row-major order among equal costs) picks, on
    matrices full of ties (small integers), gaps (inf: out of the gate), rectangular both ways,
    with rows already taken and a cost limit (the Kalman re-acquisition's ``d^2 < gate^2``)."""
    from circform.fast.camera_associate import _cheapest_first

    rng = np.random.default_rng(13)
    checked = 0
    for _ in range(3000):
        n, nd = int(rng.integers(1, 9)), int(rng.integers(1, 13))
        cost = rng.integers(0, 4, size=(n, nd)).astype(float)
        cost[rng.random((n, nd)) < 0.4] = np.inf
        limit = np.inf if rng.random() < 0.5 else 2.5
        pick = np.full(n, -1, dtype=np.int64)
        taken = np.zeros(nd, dtype=np.bool_)
        pre = rng.random(n) < 0.2  # rows matched before (kept pairs of the joint assignment)
        for k in np.flatnonzero(pre):
            free = np.flatnonzero(~taken)
            if len(free):
                pick[k] = free[0]
                taken[free[0]] = True
        masked = np.where(
            (pick[:, None] < 0) & ~taken[None, :] & (cost < limit), cost, np.inf
        )  # what the reference hands its greedy step
        want = association._greedy(masked[None, None])[0, 0]
        want = np.where(pick >= 0, pick, want)
        got = pick.copy()
        _cheapest_first(
            cost, n, nd, got, taken, limit, np.empty(n * nd), np.empty(n * nd, np.int64)
        )
        np.testing.assert_array_equal(got, want)
        checked += int((want >= 0).sum())
    assert checked > 5000  # pairs were taken, not only empty matrices
