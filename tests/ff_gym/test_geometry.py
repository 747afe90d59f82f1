"""The one angle wrap, body/world rotation and cubic Hermite spline (ff_gym.geometry)."""

import math

import casadi
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ff_gym.geometry import CubicHermite, body_to_world, world_to_body, wrap_angle

angles = st.floats(-1e3, 1e3, allow_nan=False)


@given(angles)
def test_wrap_angle_lands_in_minus_pi_to_pi_on_the_same_direction(angle):
    wrapped = wrap_angle(angle)
    assert -math.pi <= wrapped < math.pi
    assert math.cos(wrapped) == pytest.approx(math.cos(angle), abs=1e-9)
    assert math.sin(wrapped) == pytest.approx(math.sin(angle), abs=1e-9)


@given(angles, st.floats(-10, 10), st.floats(-10, 10))
def test_rotations_are_inverse_and_match_the_rotation_matrix(yaw, x, y):
    world = body_to_world(x, y, yaw)
    matrix = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    np.testing.assert_allclose(world, matrix @ (x, y), atol=1e-12)
    np.testing.assert_allclose(world_to_body(*world, yaw), (x, y), atol=1e-9)


def test_rotations_take_arrays_and_casadi_symbols():
    xs, ys = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    np.testing.assert_allclose(
        np.array(body_to_world(xs, ys, math.pi / 2, np)), [[0.0, -1.0], [1.0, 0.0]], atol=1e-15
    )
    yaw = casadi.SX.sym("yaw")
    rotated = casadi.Function("f", [yaw], [casadi.vertcat(*body_to_world(1.0, 0.0, yaw, casadi))])
    np.testing.assert_allclose(np.array(rotated(0.3)).ravel(), [math.cos(0.3), math.sin(0.3)])


def test_cubic_hermite_reproduces_a_cubic_and_its_slopes():
    def cubic(t):
        return 2.0 - t + 0.5 * t**2 - 0.2 * t**3

    def slope(t):
        return -1.0 + t - 0.6 * t**2

    times = np.array([0.0, 0.7, 2.0, 3.5])
    spline = CubicHermite(times, cubic(times)[:, None], slope(times)[:, None])
    for t in np.linspace(0.0, 3.5, 37):
        assert spline(t)[0] == pytest.approx(cubic(t), abs=1e-12)
        assert spline.derivative(t)[0] == pytest.approx(slope(t), abs=1e-12)
    assert spline(-1.0)[0] == pytest.approx(cubic(0.0)) and spline(9.0)[0] == pytest.approx(
        cubic(3.5)
    )
    k, h, s = spline.segment(1.0)
    assert (k, h) == (1, pytest.approx(1.3)) and s == pytest.approx(0.3 / 1.3)
