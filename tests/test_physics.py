"""pymunk physics held against the model of eq. 3, the floor, the wheel and the valves."""

import math

import numpy as np
import pytest

from ff_gym.disturbances import ImpulseDisturbance, WrenchProfile
from ff_gym.floor import flat_heightmap, planar_heightmap
from ff_gym.model import PlatformModel
from ff_gym.params import load_platform
from ff_gym.physics import PhysicsOptions, PlatformPhysics

PARAMS = load_platform()
MODEL = PlatformModel(PARAMS)
DT = PARAMS.rates.physics_dt_s
SLOT = PARAMS.rates.steps_per_valve_slot
NOMINAL = np.full(8, PARAMS.thrusters.nominal_thrust_n)


def make_physics(heightmap=None, **options) -> PlatformPhysics:
    physics = PlatformPhysics(
        PARAMS, heightmap or flat_heightmap(PARAMS.floor), PhysicsOptions(**options)
    )
    return physics


def start_state(theta=0.3, wheel=27.2):
    return (0.2, -0.4, theta, 0.01, -0.02, 0.05, wheel)


def run_inputs(physics, valve_slots, torques):
    """Step the physics; valve_slots[k] is held for slot k, torques[i] for step i."""
    states = [physics.state]
    for i, torque in enumerate(torques):
        if i % SLOT == 0:
            physics.valves.command(valve_slots[i // SLOT])
        physics.step(torque)
        states.append(physics.state)
    return np.array(states)


def rk4_reference(start, valve_slots, torques, substeps):
    """Eq. 3 (`PlatformModel.f`) by classical RK4, `substeps` per physics step, inputs held."""
    slots = np.repeat(np.array(valve_slots, dtype=float), SLOT, axis=0)[: len(torques)]
    inputs = np.column_stack((torques, NOMINAL * slots))
    return MODEL.integrate_held(start, inputs, DT, substeps)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pymunk_agrees_with_the_model_after_a_minute_of_thrusting(seed):
    """Same inputs held per step, flat floor, nothing else on: the simulated pose stays
    within 0.1 mm and 0.1 mrad of eq. 3 integrated independently (RK4 on the model, not
    the plant's code) over 60 s of random valve slots at 50% duty and random wheel torque.

    The reference's own error is checked first: doubling its step changes it by far less
    than the bound (RK4's error grows 16-fold per doubling), so the comparison measures
    the plant, not the yardstick.
    """
    rng = np.random.default_rng(seed)
    slots = 600  # 60 s
    valve_slots = [tuple(rng.random(8) < 0.5) for _ in range(slots)]
    torques = rng.uniform(-0.3, 0.3, slots * SLOT)
    physics = make_physics()
    physics.reset(start_state(), NOMINAL)
    simulated = run_inputs(physics, valve_slots, torques)
    expected = rk4_reference(start_state(), valve_slots, torques, substeps=2)
    coarser = rk4_reference(start_state(), valve_slots, torques, substeps=1)
    assert np.max(np.abs(coarser - expected)) < 1e-7

    position_error = np.hypot(*(simulated[:, :2] - expected[:, :2]).T)
    assert np.max(position_error) <= 1e-4
    assert np.max(np.abs(simulated[:, 2] - expected[:, 2])) <= 1e-4
    assert np.max(np.hypot(*(simulated[:, 3:5] - expected[:, 3:5]).T)) <= 1e-6
    # The wheel is integrated exactly (constant torque per step, no saturation here).
    assert np.all(np.abs(simulated[:, 6]) < PARAMS.wheel.rated_speed_rad_s)
    np.testing.assert_allclose(simulated[:, 6], expected[:, 6], atol=1e-9)
    # And the inputs moved it: a test of a platform at rest would bound nothing.
    assert np.ptp(simulated[:, 0]) > 0.5 and np.ptp(simulated[:, 2]) > 1.0


def test_tilted_floor_drifts_at_g_times_slope():
    slope = (6e-4, -8e-4)
    physics = make_physics(planar_heightmap(PARAMS.floor, slope))
    physics.reset((0, 0, 1.0, 0, 0, 0, 27.2), NOMINAL)
    steps = 1000
    for _ in range(steps):
        physics.step(0.0)
    g = PARAMS.floor.gravity_m_s2
    t = steps * DT
    vx, vy = physics.state[3], physics.state[4]
    np.testing.assert_allclose((vx / t, vy / t), (-g * slope[0], -g * slope[1]), rtol=1e-9)
    # Magnitude check against the paper's discussion: 1 mm/m on 221.67 kg is about 2.2 N.
    assert PARAMS.body.mass_kg * g * 1e-3 == pytest.approx(2.17, abs=0.01)


def test_wheel_saturates_at_rated_speed_and_gives_the_body_its_momentum():
    physics = make_physics()
    physics.reset((0, 0, 0, 0, 0, 0, 50.0), NOMINAL)
    rated = PARAMS.wheel.rated_speed_rad_s
    speeds = []
    for _ in range(300):
        physics.step(PARAMS.wheel.torque_limit_nm)
        speeds.append(physics.state[6])
    assert max(speeds) == pytest.approx(rated, abs=1e-12)
    assert speeds[-1] == pytest.approx(rated, abs=1e-12)
    assert physics.wheel_torque_nm == 0.0  # no torque past rated speed
    body_rate = physics.state[5]
    expected_rate = -PARAMS.wheel.inertia_kg_m2 * (rated - 50.0) / PARAMS.body.yaw_inertia_kg_m2
    assert body_rate == pytest.approx(expected_rate, rel=1e-9)  # momentum conserved
    physics.step(-PARAMS.wheel.torque_limit_nm)  # braking is always allowed
    assert physics.state[6] < rated


def test_wheel_stiction_holds_a_slow_wheel_against_small_torque():
    params = load_platform(
        overrides={"wheel.coulomb_friction_nm": 0.05, "wheel.viscous_friction_nm_s_per_rad": 1e-3}
    )
    physics = PlatformPhysics(
        params, flat_heightmap(params.floor), PhysicsOptions(wheel_friction=True)
    )
    physics.reset((0, 0, 0, 0, 0, 0, 0.0), NOMINAL)
    for _ in range(50):
        physics.step(0.04)  # below Coulomb friction: the wheel stays stuck
    assert physics.state[6] == 0.0
    physics.step(0.3)  # above it: the wheel turns, slower than without friction
    assert 0 < physics.state[6] < 0.3 * DT / params.wheel.inertia_kg_m2
    physics.reset((0, 0, 0, 0, 0, 0, 20.0), NOMINAL)
    for _ in range(100):
        physics.step(0.0)
    assert 0 < physics.state[6] < 20.0  # friction spins a free wheel down
    total_momentum = (
        params.wheel.inertia_kg_m2 * physics.state[6]
        + params.body.yaw_inertia_kg_m2 * physics.state[5]
    )
    assert total_momentum == pytest.approx(params.wheel.inertia_kg_m2 * 20.0, rel=1e-9)


def test_valves_hold_for_whole_slots_and_account_propellant():
    physics = make_physics()
    physics.reset((0, 0, 0, 0, 0, 0, 27.2), NOMINAL)
    physics.valves.command((True, False, False, False, False, False, False, False))
    for _ in range(SLOT):
        physics.step(0.0)
    physics.valves.command((False,) * 8)
    for _ in range(SLOT):
        physics.step(0.0)
    assert physics.valves.open_time_s[0] == pytest.approx(0.1)
    assert physics.valves.impulse_n_s[0] == pytest.approx(1.0)
    assert np.all(physics.valves.open_time_s[1:] == 0)
    # One pulse of valve 0 (+y at +r): 1 N s of +y momentum and +r N m s of yaw momentum
    # (the body turns by ~1e-3 rad during the pulse, so the world-y share is cos of that).
    assert physics.state[4] * PARAMS.body.mass_kg == pytest.approx(1.0, rel=1e-6)
    assert physics.state[5] * PARAMS.body.yaw_inertia_kg_m2 == pytest.approx(0.35, rel=1e-6)


def test_valve_delay_shifts_the_pulse_by_fractions_of_a_step():
    physics = make_physics(valve_delay_s=0.025)
    physics.reset((0, 0, 0, 0, 0, 0, 27.2), NOMINAL)
    physics.valves.command((True,) + (False,) * 7)
    thrust = []
    for i in range(3 * SLOT):
        if i == SLOT:
            physics.valves.command((False,) * 8)
        physics.step(0.0)
        thrust.append(physics.valves.thrust_now_n[0])
    assert thrust[:2] == [0.0, 0.0]  # 25 ms: two whole steps closed, then half a step
    assert thrust[2] == pytest.approx(5.0)
    assert thrust[3:12] == pytest.approx([10.0] * 9)
    assert thrust[12] == pytest.approx(5.0) and thrust[13] == 0.0
    assert physics.valves.impulse_n_s[0] == pytest.approx(1.0)  # the whole pulse, only later


def test_thrust_decay_weakens_long_pulses_only():
    physics = make_physics(thrust_decay=True)
    physics.reset((0, 0, 0, 0, 0, 0, 27.2), NOMINAL)
    physics.valves.command((True,) + (False,) * 7)
    for _ in range(SLOT):  # one 100 ms pulse: nominal
        physics.step(0.0)
    assert physics.valves.impulse_n_s[0] == pytest.approx(1.0)
    for _ in range(50 * SLOT):  # keep it open 5 s more
        physics.step(0.0)
    floor = PARAMS.thrusters.decay_floor_fraction
    assert physics.valves.thrust_now_n[0] < 10.0 * (floor + (1 - floor) * math.exp(-2.0))
    assert physics.valves.impulse_n_s[0] < 51 * 1.0


def test_paper_impulse_changes_momentum_by_force_times_duration():
    physics = make_physics()
    physics.disturbances = [ImpulseDisturbance.paper(start_s=0.005)]
    physics.reset((0, 0, 0, 0, 0, 0, 27.2), NOMINAL)
    for _ in range(5):
        physics.step(0.0)
    vx, vy, rate = physics.state[3], physics.state[4], physics.state[5]
    assert vx * PARAMS.body.mass_kg == pytest.approx(5.0)
    assert vy * PARAMS.body.mass_kg == pytest.approx(5.0)
    assert rate * PARAMS.body.yaw_inertia_kg_m2 == pytest.approx(1.0)


def test_wrench_profile_delivers_its_integral():
    profile = WrenchProfile(
        np.array([0.0, 1.0, 2.0]), np.array([[0, 0, 0], [2.0, -1.0, 0.1], [0, 0, 0]])
    )
    physics = make_physics()
    physics.disturbances = [profile]
    physics.reset((0, 0, 0, 0, 0, 0, 27.2), NOMINAL)
    for _ in range(300):
        physics.step(0.0)
    m, inertia = PARAMS.body.mass_kg, PARAMS.body.yaw_inertia_kg_m2
    np.testing.assert_allclose(
        (physics.state[3] * m, physics.state[4] * m, physics.state[5] * inertia),
        (2.0, -1.0, 0.1),
        rtol=1e-9,
    )
