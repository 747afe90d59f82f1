"""pymunk physics held against the model of eq. 3, the floor, the wheel and the valves."""

import math

import numpy as np
import pytest

from ff_gym.disturbances import ImpulseDisturbance, WrenchProfile
from ff_gym.floor import flat_heightmap, planar_heightmap
from ff_gym.model import PlatformModel
from ff_gym.params import load_platform
from ff_gym.physics import CommandedInput, PhysicsOptions, PlatformPhysics, valve_delay_s
from ff_gym.scene import SceneBody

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
    """Same inputs held per step, flat floor, nothing else on: the simulated state stays
    within 1e-9 m and 1e-10 rad of eq. 3 integrated independently (RK4 on the model, not
    the plant's code) over 60 s of random valve slots at 50% duty and random wheel torque.
    Measured on seeds 0, 1, 2: at most 9.0e-12 m, 2.7e-13 rad, 5.8e-13 m/s, 8.7e-15
    rad/s and 3.6e-13 rad/s of wheel speed; each bound is about two orders above.

    The reference's own error is checked first: doubling its step changes it by 6.5e-11
    at most (measured; checked below 2e-10), so its own error, 1/15 of that (RK4's error
    grows 16-fold per doubling), stays under 1.4e-11, two orders under the position bound:
    a failure is the plant's, not the yardstick's.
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
    assert np.max(np.abs(coarser - expected)) < 2e-10

    position_error = np.hypot(*(simulated[:, :2] - expected[:, :2]).T)
    assert np.max(position_error) <= 1e-9
    assert np.max(np.abs(simulated[:, 2] - expected[:, 2])) <= 1e-10
    assert np.max(np.hypot(*(simulated[:, 3:5] - expected[:, 3:5]).T)) <= 1e-10
    assert np.max(np.abs(simulated[:, 5] - expected[:, 5])) <= 1e-12
    # The wheel is integrated exactly (constant torque per step, no saturation here).
    assert np.all(np.abs(simulated[:, 6]) < PARAMS.wheel.rated_speed_rad_s)
    np.testing.assert_allclose(simulated[:, 6], expected[:, 6], rtol=0, atol=1e-10)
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


CALIBRATED = load_platform(
    overrides={
        "thrusters.valve_thrust_n": [8.0, 12.0, 9.0, 11.0, 10.5, 9.5, 7.0, 13.0],
        "thrusters.valve_delay_s": 0.015,
    }
)


def test_a_calibrated_file_gives_each_valve_its_thrust_after_its_delay():
    """Each valve fired alone for one slot: its thrust is the file's, starting 15 ms (the
    file) + 10 ms (the option) after the slot's start, and its pulse moves the body by
    that valve's impulse."""
    physics = PlatformPhysics(
        CALIBRATED, flat_heightmap(CALIBRATED.floor), PhysicsOptions(valve_delay_s=0.01)
    )
    expected = np.array(CALIBRATED.thrusters.valve_thrust_n)
    np.testing.assert_array_equal(physics.valves.thrust_n, expected)  # the default
    mass = CALIBRATED.body.mass_kg
    for valve, thrust_n in enumerate(expected):
        physics.reset((0, 0, 0, 0, 0, 0, 27.2), physics.valves.thrust_n)
        command = [False] * 8
        command[valve] = True
        trace = []
        for i in range(3 * SLOT):
            if i % SLOT == 0:
                physics.valves.command(tuple(command) if i == 0 else (False,) * 8)
            physics.step(0.0)
            trace.append(physics.valves.thrust_now_n[valve])
        # 25 ms: two steps closed, half a step open, then whole steps; the same at the end.
        assert trace[:2] == [0.0, 0.0] and trace[2] == pytest.approx(thrust_n / 2)
        assert trace[3:12] == pytest.approx([thrust_n] * 9)
        assert trace[12] == pytest.approx(thrust_n / 2) and trace[13:] == [0.0] * 17
        assert physics.valves.impulse_n_s[valve] == pytest.approx(0.1 * thrust_n)
        speed = math.hypot(physics.state[3], physics.state[4])
        assert speed * mass == pytest.approx(0.1 * thrust_n, rel=1e-3)  # turned by < 1 mrad


def test_the_delay_option_adds_to_the_files():
    options = PhysicsOptions(valve_delay_s=0.02)
    for params, delay_s, closed_steps, first_share in (
        (PARAMS, 0.02, 2, 1.0),
        (CALIBRATED, 0.035, 3, 0.5),
    ):
        assert valve_delay_s(params.thrusters, options) == pytest.approx(delay_s)
        physics = PlatformPhysics(params, flat_heightmap(params.floor), options)
        physics.valves.command((True,) + (False,) * 7)
        for _ in range(closed_steps):
            physics.step(0.0)
            assert physics.valves.thrust_now_n[0] == 0.0
        physics.step(0.0)
        share = physics.valves.thrust_now_n[0] / params.thrusters.thrust_per_valve_n[0]
        assert share == pytest.approx(first_share)


def test_commanded_input_is_the_files_thrust_after_the_files_delay_only():
    """The estimator's input: the torque as commanded, each valve's calibrated thrust
    shifted by the file's 15 ms (1.5 steps); a reset drops what is in flight."""
    commanded = CommandedInput(CALIBRATED)
    valves = (True, False, True, False, False, False, False, True)
    inputs = [commanded.step(0.1 * k, valves if k == 0 else None).copy() for k in range(SLOT)]
    inputs += [commanded.step(0.0, (False,) * 8).copy()] + [
        commanded.step(0.0, None).copy() for _ in range(3)
    ]
    inputs = np.array(inputs)
    thrust = np.array(CALIBRATED.thrusters.valve_thrust_n) * valves
    np.testing.assert_allclose(inputs[:SLOT, 0], 0.1 * np.arange(SLOT))  # the torque
    np.testing.assert_array_equal(inputs[0, 1:], 0.0)
    np.testing.assert_allclose(inputs[1, 1:], thrust / 2)  # 1.5 steps late
    np.testing.assert_allclose(inputs[2 : SLOT + 1, 1:], np.tile(thrust, (SLOT - 1, 1)))
    np.testing.assert_allclose(inputs[SLOT + 1, 1:], thrust / 2)
    np.testing.assert_array_equal(inputs[SLOT + 2 :, 1:], 0.0)
    commanded.step(0.0, valves)  # opening, its thrust not yet arrived
    commanded.reset()
    assert not commanded.value.any()
    for _ in range(3):
        np.testing.assert_array_equal(commanded.step(0.0, None), 0.0)


@pytest.mark.parametrize("scene", [False, True], ids=["alone", "in-a-scene"])
def test_a_ctrl_c_during_a_step_leaves_the_step_and_the_state_stays_whole(monkeypatch, scene):
    """Alone the platform is moved in Python; in a scene by pymunk's position callback,
    whose C caller would print and drop the exception: either way it leaves the step."""
    physics = make_physics()
    others = [SceneBody("far", PARAMS.body, (1.5, 1.5, 0.0, 0.0, 0.0, 0.0))] if scene else []
    physics.reset(start_state(), NOMINAL, others)
    physics.step(0.0)
    before = physics.state

    def interrupted(*_args):
        raise KeyboardInterrupt  # as a Ctrl-C arriving while the body is integrated

    monkeypatch.setattr("ff_gym.physics.step_rigid_body", interrupted)
    with pytest.raises(KeyboardInterrupt):
        physics.step(0.0)
    assert physics.state == before and physics.time_s == pytest.approx(DT)
    monkeypatch.undo()
    physics.step(0.0)  # the next step goes on from the whole state
    assert physics.time_s == pytest.approx(2 * DT) and physics.state != before
