"""The model of eq. 3: its input matrix as printed in the paper, numpy and CasADi alike."""

import casadi
import numpy as np
import pytest

from ff_gym.model import PlatformModel
from ff_gym.params import load_platform


@pytest.fixture(scope="module")
def model():
    return PlatformModel(load_platform())


def paper_input_matrix(theta, m, r, inertia_body, inertia_wheel):
    """Eq. 3's input matrix, typed in row by row from the paper."""
    s, c = np.sin(theta), np.cos(theta)
    return np.array(
        [
            [0] * 9,
            [0] * 9,
            [0] * 9,
            [0, -s / m, s / m, -c / m, c / m, s / m, -s / m, c / m, -c / m],
            [0, c / m, -c / m, -s / m, s / m, -c / m, c / m, s / m, -s / m],
            [-1 / inertia_body] + [r / inertia_body, -r / inertia_body] * 4,
            [1 / inertia_wheel] + [0] * 8,
        ]
    )


@pytest.mark.parametrize("theta", [0.0, 0.3, -1.2, 2.9, np.pi])
def test_input_matrix_matches_eq3_as_printed(model, theta):
    p = model.params
    expected = paper_input_matrix(
        theta, p.body.mass_kg, p.body.radius_m, p.body.yaw_inertia_kg_m2, p.wheel.inertia_kg_m2
    )
    np.testing.assert_allclose(model.input_matrix(theta), expected, rtol=1e-12, atol=1e-15)


def test_state_matrix_integrates_velocities(model):
    x = np.array([1.0, 2.0, 0.5, 0.1, -0.2, 0.03, 27.0])
    xdot = model.f(x, np.zeros(9))
    np.testing.assert_allclose(xdot, [0.1, -0.2, 0.03, 0, 0, 0, 0])


def test_casadi_symbols_give_the_same_dynamics(model):
    x_sym, u_sym = casadi.SX.sym("x", 7), casadi.SX.sym("u", 9)
    f = casadi.Function("f", [x_sym, u_sym], [model.f(x_sym, u_sym)])
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = rng.normal(size=7)
        u = np.concatenate([[rng.uniform(-0.5, 0.5)], rng.uniform(0, 10, 8)])
        np.testing.assert_allclose(np.array(f(x, u)).ravel(), model.f(x, u), rtol=1e-12)
    mx = casadi.MX.sym("x", 7)
    assert isinstance(model.f(mx, np.zeros(9)), casadi.MX)


def test_jacobians_match_finite_differences(model):
    x = np.array([0.4, -1.0, 0.7, 0.02, 0.01, -0.05, 27.2])
    u = np.array([0.2, 10, 0, 3, 0, 0, 7, 0, 1])
    dfdx, dfdu = model.jacobians(x, u)
    eps = 1e-6
    numeric = np.column_stack(
        [(model.f(x + eps * e, u) - model.f(x - eps * e, u)) / (2 * eps) for e in np.eye(7)]
    )
    np.testing.assert_allclose(dfdx, numeric, atol=1e-8)
    np.testing.assert_allclose(dfdu, model.input_matrix(x[2]))


def test_opposite_pairs_cancel_force_and_add_torque(model):
    """The paper's layout: pairs (0,5), (1,4), (2,7), (3,6) push the same way with opposite
    torques."""
    wrench = model.body_wrench_matrix
    for a, b in [(0, 5), (1, 4), (2, 7), (3, 6)]:
        np.testing.assert_allclose(wrench[:2, 1 + a], wrench[:2, 1 + b])
        assert wrench[2, 1 + a] == pytest.approx(-wrench[2, 1 + b])
