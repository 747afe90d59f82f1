"""Motion of a planar rigid body over one step with its inputs held (eq. 3's body part).

Over a step of length ``dt`` the body holds a body-frame force ``F_b`` (the valves), a
world-frame force ``F_w`` (floor slope, disturbances) and a yaw torque ``tau``. The yaw is
then quadratic in time, ``theta(s) = theta0 + omega0 s + alpha s^2 / 2`` with
``alpha = tau / I``, and with ``R`` the body-to-world rotation

    v(dt) = v0 + F_w dt / m + (1 / m) int_0^dt R(theta(s)) ds F_b
    p(dt) = p0 + v0 dt + F_w dt^2 / (2 m) + (1 / m) int_0^dt (dt - s) R(theta(s)) ds F_b

Yaw and yaw rate are exact; the two integrals of the rotation are taken by 2-point
Gauss-Legendre quadrature (exact where the integrand is a polynomial of degree <= 3 in s).
``trig`` is the module whose ``cos`` and ``sin`` apply: `math` for floats (the pymunk
plant), `numpy` for arrays of bodies stepped at once.
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

from ff_gym.geometry import body_to_world

# Gauss-Legendre nodes on [0, 1] and weights summing to 1.
_ROOT = math.sqrt(3.0) / 6
QUADRATURE = ((0.5 - _ROOT, 0.5), (0.5 + _ROOT, 0.5))


def step_rigid_body(
    state: tuple[Any, Any, Any, Any, Any, Any],
    force_body_n: tuple[Any, Any],
    force_world_n: tuple[Any, Any],
    torque_nm: Any,
    dt_s: float,
    mass_kg: float,
    inertia_kg_m2: float,
    trig: ModuleType = math,
) -> tuple[Any, Any, Any, Any, Any, Any]:
    """State (x, y, theta, xdot, ydot, thetadot) after ``dt_s`` with the inputs held.

    Positions in m, yaw in rad (not wrapped), world-frame velocities; forces in N, the
    torque in N m. Each element may be a float or an array (one entry per body).
    """
    x, y, theta, vx, vy, omega = state
    fbx, fby = force_body_n
    alpha = torque_nm / inertia_kg_m2
    # Sums of R(theta(s_i)) F_b weighted for the velocity (w_i) and the position (w_i (1 - s_i)).
    dvx = dvy = dpx = dpy = 0.0
    for node, weight in QUADRATURE:
        s = node * dt_s
        fx, fy = body_to_world(fbx, fby, theta + s * (omega + 0.5 * alpha * s), trig)
        dvx = dvx + weight * fx
        dvy = dvy + weight * fy
        lever = weight * (1.0 - node)
        dpx = dpx + lever * fx
        dpy = dpy + lever * fy
    scale_v = dt_s / mass_kg
    scale_p = dt_s * scale_v
    fwx, fwy = force_world_n
    return (
        x + vx * dt_s + scale_p * (dpx + 0.5 * fwx),
        y + vy * dt_s + scale_p * (dpy + 0.5 * fwy),
        theta + dt_s * (omega + 0.5 * alpha * dt_s),
        vx + scale_v * (dvx + fwx),
        vy + scale_v * (dvy + fwy),
        omega + alpha * dt_s,
    )
