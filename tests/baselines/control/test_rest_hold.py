"""The rest hold (`baselines.control.rest_hold`): its valve search on the docked stack of the
dock task (REACSA with its probe, latched to the shipped target), whose valves give no
torque-free force across its body."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.control.rest_hold import RestHold, RestHoldSettings
from ff_gym.geometry import body_to_world
from ff_gym.model import PlatformModel
from ff_gym.params import load_platform
from ff_gym.tasks.docking import PROBE_OVERRIDES, DockTask

PLATFORM = load_platform(None, PROBE_OVERRIDES)
STACK = DockTask.for_platform(PLATFORM).stack_frame(PLATFORM).params
SLOT_S = 0.1
WRENCH = PlatformModel(STACK).body_wrench_matrix[:, 1:] * np.array(
    STACK.thrusters.thrust_per_valve_n
)
BOUNDS = RestHoldSettings()


def state(vx=0.0, vy=0.0, rate=0.0, yaw=0.3, wheel=20.0) -> np.ndarray:
    return np.array([1.0, -0.5, yaw, vx, vy, rate, wheel])


def hold() -> RestHold:
    rest = RestHold(STACK, SLOT_S)
    rest.reset((1.0, -0.5))
    return rest


def test_at_rest_with_nothing_owed_the_valves_stay_shut_and_the_wheel_idle():
    torque, valves = hold().decide(state())
    assert torque == 0.0 and not any(valves)


def test_a_moving_stack_is_braked_against_its_velocity_without_opposite_pairs():
    velocity = np.array([0.05, -0.03])
    _, valves = hold().decide(state(*velocity))
    open_ = np.array(valves)
    force = body_to_world(*(WRENCH[:2] @ open_), 0.3, np)
    assert np.dot(force, velocity) < -0.9 * np.linalg.norm(force) * np.linalg.norm(velocity)
    for a, b in ((0, 1), (2, 3), (4, 5), (6, 7)):  # REACSA's co-located opposite pairs
        assert not (valves[a] and valves[b])


def test_a_turning_stack_is_stopped_by_the_wheel_within_its_limit():
    inertia = STACK.body.yaw_inertia_kg_m2
    torque, valves = hold().decide(state(rate=0.001))
    assert not any(valves)
    assert torque == pytest.approx(inertia * 0.001 / SLOT_S)  # the body turns at -tau / I
    torque, _ = hold().decide(state(rate=-0.05))
    assert torque == -STACK.wheel.torque_limit_nm


def test_the_wheel_is_not_driven_past_its_rated_speed():
    rated, limit = STACK.wheel.rated_speed_rad_s, STACK.wheel.torque_limit_nm
    torque, _ = hold().decide(state(rate=0.002, wheel=rated - 0.1))
    assert 0.0 < torque <= STACK.wheel.inertia_kg_m2 * 0.1 / SLOT_S + 1e-12
    # past rated: nothing that drives it further, anything within the limit that slows it
    assert hold().decide(state(rate=0.002, wheel=rated + 2.0))[0] == 0.0
    assert hold().decide(state(rate=-0.05, wheel=rated + 2.0))[0] == -limit


def test_a_steady_disturbance_torque_is_taken_by_the_wheel():
    """0.1 N m of valve mismatch on a stack at rest: the wheel turns with it (tau = T_d)."""
    torque, valves = hold().decide(state(), (0.0, 0.0, 0.1))
    assert torque == pytest.approx(0.1) and not any(valves)


def test_a_hold_decides_only_once_anchored():
    with pytest.raises(RuntimeError, match="reset"):
        RestHold(STACK, SLOT_S).decide(state())
    with pytest.raises(ValueError, match="slot_s"):
        RestHold(STACK, 0.0)


@pytest.mark.parametrize("slope_deg", [0.0, 90.0, 45.0])
def test_on_a_slope_the_stack_stays_inside_the_rest_bounds(slope_deg):
    """Slot by slot as the hold predicts, with the pull of the floor file's steepest slope
    (g x max_slope on the stack's mass) along the stack's x axis (torque-free pairs), its
    y axis (none) and between, from a capture's 5 cm/s: braked within 3 s, then inside the
    rest bounds for the 20 s after, near where it stopped."""
    rest = hold()
    mass, inertia = STACK.body.mass_kg, STACK.body.yaw_inertia_kg_m2
    x = state(vx=0.04, vy=0.03, yaw=0.0)
    weight = STACK.floor.gravity_m_s2 * STACK.floor.max_slope * mass
    pull = weight * np.array([math.cos(math.radians(slope_deg)), math.sin(math.radians(slope_deg))])
    speeds, rates = [], []
    for _ in range(230):
        torque, valves = rest.decide(x, (*pull, 0.0))
        force_x, force_y, yaw_torque = WRENCH @ np.array(valves)
        fx, fy = body_to_world(force_x, force_y, x[2], math)
        accel = np.array(
            [(fx + pull[0]) / mass, (fy + pull[1]) / mass, (yaw_torque - torque) / inertia]
        )
        x[:3] += SLOT_S * x[3:6] + 0.5 * SLOT_S**2 * accel
        x[3:6] += SLOT_S * accel
        x[6] += SLOT_S * torque / STACK.wheel.inertia_kg_m2
        speeds.append(math.hypot(x[3], x[4]))
        rates.append(abs(x[5]))
    assert max(speeds[30:]) < BOUNDS.speed_scale_m_s
    assert max(rates[30:]) < BOUNDS.yaw_rate_scale_rad_s
    assert math.hypot(x[0] - 1.0, x[1] + 0.5) < 0.3


def test_bad_settings_are_refused_by_name():
    with pytest.raises(ValueError, match="valve_price"):
        RestHoldSettings(valve_price=-1.0)
    with pytest.raises(ValueError, match="return_time_s"):
        RestHoldSettings(return_time_s=math.nan)
