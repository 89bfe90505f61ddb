import numpy as np
import pytest

from circform import graphs
from circform.dynamics import OmegaLimit, arc_step, saturate, unicycle_rhs
from circform.laws import BearingOnlyLaw
from circform.sim import simulate


def test_speed_is_constant():
    rng = np.random.default_rng(0)
    x = rng.uniform(-3, 3, (4, 7, 3))
    omega = rng.uniform(-2, 2, (4, 7))
    dx = unicycle_rhs(x, omega, 0.7)
    np.testing.assert_allclose(np.hypot(dx[..., 0], dx[..., 1]), 0.7)
    # the exact arc moves by the chord 2 (v/w) sin(w dt / 2)
    dt = 0.3
    nxt = arc_step(x, omega, 0.7, dt)
    chord = np.hypot(*(nxt[..., :2] - x[..., :2]).transpose(2, 0, 1))
    np.testing.assert_allclose(chord, 2 * 0.7 / np.abs(omega) * np.abs(np.sin(omega * dt / 2)))


def test_arc_step_closed_form_and_straight_limit():
    x = np.array([[[1.0, -2.0, 0.4]]])
    v, w, dt = 0.5, 0.8, 1.3
    out = arc_step(x, np.array([[w]]), v, dt)
    expect_x = 1.0 + v / w * (np.sin(0.4 + w * dt) - np.sin(0.4))
    expect_y = -2.0 - v / w * (np.cos(0.4 + w * dt) - np.cos(0.4))
    np.testing.assert_allclose(out[0, 0, :2], [expect_x, expect_y], rtol=1e-14)
    straight = arc_step(x, np.array([[0.0]]), v, dt)
    np.testing.assert_allclose(
        straight[0, 0, :2], [1.0 + v * dt * np.cos(0.4), -2.0 + v * dt * np.sin(0.4)]
    )
    # continuity across the small-turn series threshold
    tiny = arc_step(x, np.array([[1e-7]]), v, dt)
    np.testing.assert_allclose(tiny[0, 0, :2], straight[0, 0, :2], atol=1e-7)


def test_rk4_order_of_convergence_is_four():
    """Two robots antipodal on one circle see each other abeam (cos beta = 0): the law holds
    omega = omega0 and each robot drives the closed-form circle. RK4's error must fall as dt^4."""
    v, omega0, radius = 1.0, 1.0, 1.0
    x0 = np.array([[[0.0, -radius, 0.0], [0.0, radius, np.pi]]])  # centre at the origin
    law = BearingOnlyLaw(omega0, 0.5)
    t_final = 2.0
    errors = []
    dts = [0.2, 0.1, 0.05, 0.025]
    for dt in dts:
        traj = simulate(x0, graph=graphs.complete(2), law=law, v=v, dt=dt, t_final=t_final)
        phase = -np.pi / 2 + omega0 * t_final
        exact = radius * np.array([np.cos(phase), np.sin(phase)])
        errors.append(np.linalg.norm(traj.x[0, -1, 0, :2] - exact))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 3.7) and np.all(orders < 4.3), orders


def test_sampled_mode_is_exact_for_constant_turn():
    x0 = np.array([[[0.0, -1.0, 0.0], [0.0, 1.0, np.pi]]])
    traj = simulate(
        x0,
        graph=graphs.complete(2),
        law=BearingOnlyLaw(1.0, 0.5),
        v=1.0,
        dt=0.1,
        t_final=3.0,
        integrator="sampled",
    )
    phase = -np.pi / 2 + traj.t
    np.testing.assert_allclose(traj.x[0, :, 0, 0], np.cos(phase), atol=1e-12)
    np.testing.assert_allclose(traj.x[0, :, 0, 1], np.sin(phase), atol=1e-12)


def test_omega_limit():
    omega = np.array([[-3.0, 0.5, 2.0]])
    np.testing.assert_array_equal(saturate(omega, 1.5), [[-1.5, 0.5, 1.5]])
    v, w = OmegaLimit(1.0).apply(0.2, omega)
    np.testing.assert_array_equal(w, [[-1.0, 0.5, 1.0]])
    assert v.shape == (1, 3) and np.all(v == 0.2)
    with pytest.raises(ValueError, match="omega_max"):
        OmegaLimit(0.0)
