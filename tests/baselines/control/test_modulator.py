"""The Sigma-Delta modulator and the handling of negative thrust commands."""

import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines.control.modulator import (
    SigmaDeltaModulator,
    ThrustRedistribution,
    WrenchModulator,
    nonnegative_thrusts,
    opposing_valve_pairs,
    redistribute_negative_thrust,
)
from ff_gym.model import PlatformModel
from ff_gym.params import DEFAULT_PLATFORM_FILE, PLATFORMS_DIR, load_platform
from ff_gym.valve_timing import TimingSlots, legal_valves

NOMINAL_N, SLOT_S = 10.0, 0.1
PULSE_N_S = NOMINAL_N * SLOT_S
CALIBRATED_N = [8.0, 12.0, 9.0, 11.0, 10.5, 9.5, 0.0, 13.0]  # valve 6 gives no thrust
CALIBRATED = load_platform(overrides={"thrusters.valve_thrust_n": CALIBRATED_N})


@pytest.fixture(scope="module")
def params():
    return load_platform()


def impulse_errors(modulator, demands):
    """Desired minus delivered impulse (N s) after each slot, per valve: (slots, valves)."""
    desired = np.cumsum(np.minimum(demands, NOMINAL_N) * SLOT_S, axis=0)
    delivered = np.cumsum([modulator.step(row) for row in demands], axis=0) * PULSE_N_S
    return desired - delivered


slot_sequences = st.lists(
    st.lists(st.floats(0.0, NOMINAL_N), min_size=3, max_size=3), min_size=1, max_size=200
)


@settings(max_examples=60, deadline=None)
@given(demands=slot_sequences, threshold_fraction=st.sampled_from([0.5, 0.25, 1.0]))
def test_delivered_impulse_tracks_desired_within_one_pulse(demands, threshold_fraction):
    modulator = SigmaDeltaModulator(3, NOMINAL_N, SLOT_S, threshold_fraction)
    errors = impulse_errors(modulator, np.array(demands))
    # The integrator's invariant: w in [(fraction - 1) epsilon, fraction epsilon).
    assert np.all(errors >= (threshold_fraction - 1) * PULSE_N_S - 1e-9)
    assert np.all(errors < threshold_fraction * PULSE_N_S + 1e-9)
    np.testing.assert_allclose(modulator.integrators, errors[-1], atol=1e-9)


def test_half_pulse_threshold_keeps_the_error_within_half_a_pulse():
    modulator = SigmaDeltaModulator(8, NOMINAL_N, SLOT_S, threshold_fraction=0.5)
    demands = np.random.default_rng(7).uniform(0.0, NOMINAL_N, size=(2000, 8))
    errors = impulse_errors(modulator, demands)
    assert np.abs(errors).max() <= PULSE_N_S / 2 + 1e-9
    assert abs(errors.mean()) < 0.05 * PULSE_N_S  # rounding: no systematic lag


def test_default_paper_threshold_lags_by_up_to_a_pulse():
    modulator = SigmaDeltaModulator(8, NOMINAL_N, SLOT_S)
    assert modulator.threshold_fraction == 1.0
    demands = np.random.default_rng(8).uniform(0.0, NOMINAL_N, size=(2000, 8))
    errors = impulse_errors(modulator, demands)
    assert errors.min() >= -1e-9 and errors.max() < PULSE_N_S + 1e-9
    assert errors.mean() == pytest.approx(PULSE_N_S / 2, rel=0.1)


@pytest.mark.parametrize("threshold_fraction", [0.5, 1.0])
def test_full_demand_opens_the_valve_in_every_slot_from_the_first(threshold_fraction):
    modulator = SigmaDeltaModulator(1, NOMINAL_N, SLOT_S, threshold_fraction)
    assert [modulator.step([NOMINAL_N])[0] for _ in range(50)] == [True] * 50


def test_constant_thirty_percent_gives_thirty_percent_duty_cycle():
    modulator = SigmaDeltaModulator(2, NOMINAL_N, SLOT_S)
    pulses = [modulator.step([0.3 * NOMINAL_N, 0.0]) for _ in range(1000)]
    on_slots = np.sum(pulses, axis=0)
    assert abs(on_slots[0] - 300) <= 1
    assert on_slots[1] == 0
    # Evenly spread, not bunched: every 10 slots hold 3 pulses (within one).
    counts = np.add.reduceat(np.array(pulses)[:, 0], np.arange(0, 1000, 10))
    assert set(counts) <= {2, 3, 4}


def test_demand_above_nominal_is_clipped_without_windup():
    modulator = SigmaDeltaModulator(1, NOMINAL_N, SLOT_S)
    assert all(modulator.step([3 * NOMINAL_N]) == (True,) for _ in range(20))
    assert modulator.integrators[0] == pytest.approx(0.0, abs=1e-12)
    assert not any(modulator.step([0.0])[0] for _ in range(20))  # nothing stored up


def test_reset_zeros_the_integrators_and_integrators_is_a_copy():
    modulator = SigmaDeltaModulator(2, NOMINAL_N, SLOT_S)
    modulator.step([4.0, 1.0])
    integrators = modulator.integrators
    assert integrators == pytest.approx((0.4, 0.1))
    modulator.step([4.0, 1.0])
    assert integrators == pytest.approx((0.4, 0.1))
    modulator.reset()
    assert modulator.integrators == (0.0, 0.0)


def test_for_platform_reads_valves_thrust_and_slot(params):
    modulator = SigmaDeltaModulator.for_platform(params)
    assert len(modulator.integrators) == params.thrusters.count
    expected = params.thrusters.nominal_thrust_n / params.rates.valve_hz
    assert modulator.pulse_impulses_n_s == pytest.approx((expected,) * 8)
    calibrated = SigmaDeltaModulator.for_platform(CALIBRATED)
    assert calibrated.pulse_impulses_n_s == pytest.approx(np.array(CALIBRATED_N) * SLOT_S)


@settings(max_examples=40, deadline=None)
@given(
    demands=st.lists(
        st.lists(st.floats(0.0, 15.0), min_size=8, max_size=8), min_size=1, max_size=100
    ),
    threshold_fraction=st.sampled_from([0.5, 1.0]),
)
def test_each_valve_pulses_its_own_impulse(demands, threshold_fraction):
    """A calibrated file: valve i's pulse is its thrust times the slot, and its demand is
    clipped to its thrust, so desired minus delivered stays within one of its own pulses
    (a valve of no thrust never opens)."""
    modulator = SigmaDeltaModulator.for_platform(CALIBRATED, threshold_fraction)
    demands = np.array(demands)
    own = np.array(CALIBRATED_N)
    pulses = own * SLOT_S
    desired = np.cumsum(np.minimum(demands, own) * SLOT_S, axis=0)
    opened = np.array([modulator.step(row) for row in demands])
    errors = desired - np.cumsum(opened, axis=0) * pulses
    assert np.all(errors >= (threshold_fraction - 1) * pulses - 1e-9)
    assert np.all(errors < threshold_fraction * pulses + 1e-9)
    assert not opened[:, own == 0].any()


def test_a_strong_valve_fires_less_often_for_the_same_demand():
    """6 N asked of every valve: each fires a share 6 / F_i of the slots (all of them where
    F_i <= 6 N), never the share of a nominal 10 N valve."""
    modulator = SigmaDeltaModulator(3, [5.0, 10.0, 12.0], SLOT_S)
    duty = np.mean([modulator.step([6.0, 6.0, 6.0]) for _ in range(600)], axis=0)
    np.testing.assert_allclose(duty, [1.0, 0.6, 0.5], atol=0.01)
    assert modulator.integrators[0] == pytest.approx(0.0, abs=1e-12)  # clipped: no windup


def test_opposing_pairs_of_reacsa(params):
    assert opposing_valve_pairs(params) == ((0, 1), (2, 3), (4, 5), (6, 7))


def test_opposing_pairs_come_from_the_geometry():
    units = [
        {"direction": [1.0, 0.0], "mount_point": [0.0, 0.3]},
        {"direction": [0.0, 1.0], "mount_point": [0.3, 0.0]},  # no opposite
        {"direction": [-1.0, 0.0], "mount_point": [0.0, 0.3]},
        {"direction": [-1.0, 0.0], "mount_point": [0.0, -0.3]},  # opposite elsewhere
        {"direction": [1.0, 0.0], "mount_point": [0.0, 0.3]},  # 0 is already paired
    ]
    params = load_platform(overrides={"thrusters.units": units})
    assert opposing_valve_pairs(params) == ((0, 2),)


@settings(max_examples=100, deadline=None)
@given(commands=st.lists(st.floats(-20.0, 20.0), min_size=8, max_size=8))
def test_redistribution_keeps_the_body_wrench(params, commands):
    wrench = PlatformModel(params).body_wrench_matrix[:, 1:]
    thrust = redistribute_negative_thrust(commands, opposing_valve_pairs(params))
    assert np.all(thrust >= 0.0)
    np.testing.assert_allclose(wrench @ thrust, wrench @ np.array(commands), atol=1e-9)
    for a, b in opposing_valve_pairs(params):
        assert min(thrust[a], thrust[b]) == 0.0  # never two valves that cancel


def reacsa_without_valve_1():
    """REACSA with valve 1 (-y at (+r, 0)) removed: valve 0 has no co-located opposite."""
    table = tomllib.loads(DEFAULT_PLATFORM_FILE.read_text())
    units = [unit for index, unit in enumerate(table["thrusters"]["units"]) if index != 1]
    return load_platform(overrides={"thrusters.units": units})


def test_reacsa_redistribution_is_its_four_pairs_alone(params):
    redistribution = ThrustRedistribution.for_platform(params)
    assert redistribution.pairs == opposing_valve_pairs(params)
    assert redistribution.substitutes == ()


def test_a_valve_without_opposite_gets_the_cheapest_substitute():
    params = reacsa_without_valve_1()
    redistribution = ThrustRedistribution.for_platform(params)
    assert redistribution.pairs == ((1, 2), (3, 4), (5, 6))
    (valve, per_newton), *others = redistribution.substitutes
    assert valve == 0 and not others
    # Minus valve 0's wrench (0, -1, -r): -y at (-r, 0) (torque +r) plus the couple of
    # +x at (0, +r) and -x at (0, -r) (torque -2r): 3 N of thrust per newton.
    np.testing.assert_allclose(per_newton, [0, 0, 1, 1, 0, 0, 1], atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(commands=st.lists(st.floats(-20.0, 20.0), min_size=7, max_size=7))
def test_redistribution_without_an_opposite_keeps_the_body_wrench(commands):
    params = reacsa_without_valve_1()
    wrench = PlatformModel(params).body_wrench_matrix[:, 1:]
    thrust = ThrustRedistribution.for_platform(params)(commands)
    assert np.all(thrust >= 0.0)
    np.testing.assert_allclose(wrench @ thrust, wrench @ np.array(commands), atol=1e-9)


def test_a_wrench_no_valves_give_has_no_substitute_and_is_dropped():
    units = [
        {"direction": [1.0, 0.0], "mount_point": [0.0, 0.0]},
        {"direction": [0.0, 1.0], "mount_point": [0.0, 0.0]},
    ]
    params = load_platform(overrides={"thrusters.units": units})
    redistribution = ThrustRedistribution.for_platform(params)
    assert redistribution.pairs == () and redistribution.substitutes == ()
    wrench = PlatformModel(params).body_wrench_matrix[:, 1:]
    assert nonnegative_thrusts(wrench, [-1.0, 0.0, 0.0]) is None
    np.testing.assert_array_equal(redistribution([-2.0, 3.0]), [0.0, 3.0])


def test_redistribution_moves_a_negative_command_to_the_opposite_valve():
    thrust = redistribute_negative_thrust([-2.0, 0.5, 3.0, -1.0], [(0, 1)])
    np.testing.assert_allclose(thrust, [0.0, 2.5, 3.0, 0.0])  # valve 3 has no opposite


def test_redistribution_does_not_change_its_input():
    commands = np.array([-2.0, 1.0])
    redistribute_negative_thrust(commands, [(0, 1)])
    np.testing.assert_array_equal(commands, [-2.0, 1.0])


@pytest.mark.parametrize(
    ("thrust", "pairs", "message"),
    [
        ([1.0, np.nan], [(0, 1)], "finite"),
        ([[1.0, 2.0]], [], "one-dimensional"),
        ([1.0, 2.0], [(0, 2)], "pairs"),
        ([1.0, 2.0], [(1, 1)], "pairs"),
    ],
)
def test_redistribution_rejects_bad_input(thrust, pairs, message):
    with pytest.raises(ValueError, match=message):
        redistribute_negative_thrust(thrust, pairs)


@pytest.mark.parametrize(
    ("thrust", "message"),
    [
        ([1.0, 2.0], "3 entries"),
        ([1.0, np.nan, 0.0], r"thrust_n\[1\]: is NaN"),
        ([1.0, 0.0, -0.5], r"thrust_n\[2\]"),
        ([np.inf, 0.0, 0.0], r"thrust_n\[0\]"),
        (["a", 0.0, 0.0], "numbers"),
    ],
)
def test_step_rejects_bad_thrust(thrust, message):
    modulator = SigmaDeltaModulator(3, NOMINAL_N, SLOT_S)
    with pytest.raises(ValueError, match=message):
        modulator.step(thrust)
    assert modulator.integrators == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        ((0, NOMINAL_N, SLOT_S), "valve_count"),
        ((2.5, NOMINAL_N, SLOT_S), "valve_count"),
        ((3, 0.0, SLOT_S), "valve_thrust_n"),
        ((3, None, SLOT_S), "valve_thrust_n"),
        ((3, [10.0, 10.0], SLOT_S), "valve_thrust_n: must be one thrust for all valves or one"),
        ((3, [10.0, -1.0, 10.0], SLOT_S), "valve_thrust_n"),
        ((3, [0.0, 0.0, 0.0], SLOT_S), "at least one positive"),
        ((3, [10.0, np.inf, 10.0], SLOT_S), "valve_thrust_n"),
        ((3, NOMINAL_N, float("nan")), "slot_s"),
        ((3, NOMINAL_N, SLOT_S, 0.0), "threshold_fraction"),
        ((3, NOMINAL_N, SLOT_S, 1.5), "threshold_fraction"),
    ],
)
def test_constructor_rejects_bad_arguments(arguments, message):
    with pytest.raises(ValueError, match=message):
        SigmaDeltaModulator(*arguments)


# --------------------------------------------------------------- wrench-space modulation


def _body_wrench(params) -> np.ndarray:
    return PlatformModel(params).body_wrench_matrix[:, 1:]


@given(
    st.lists(st.floats(0.0, 10.0), min_size=8, max_size=8),
    st.integers(5, 60),
    st.sampled_from([0.5, 1.0, 0.05]),
)
@settings(max_examples=60, deadline=None)
def test_wrench_modulator_delivers_the_desired_wrench_within_its_bound(thrusts, slots, price):
    """Whatever constant thrusts are asked, nothing is lost (desired minus delivered is
    exactly the owed impulse) and it stays bounded (no drift, no windup): within three
    pulses per axis. Measured worst over 20,000 random constant demands of 60 slots: 3.0 at
    pulse_price 1 (a two-valve set fires only once its whole impulse is owed), under 2 at
    the default 0.5."""
    params = load_platform()
    modulator = WrenchModulator.for_platform(params, price)
    wrench = _body_wrench(params)
    desired = delivered = np.zeros(3)
    for _ in range(slots):
        valves = np.array(modulator.step(thrusts), dtype=float)
        desired = desired + wrench @ np.array(thrusts) * 0.1
        delivered = delivered + wrench @ valves * 10.0 * 0.1
    np.testing.assert_allclose(desired - delivered, modulator.owed_wrench_n_s, atol=1e-9)
    assert np.abs(desired - delivered).max() <= 3.0 + 1e-9  # three pulses (N s, N m s)


def test_wrench_modulator_fires_a_pure_force_pair_together():
    """+y force from valves 0 and 5 (+y at +r and at -r: torques cancel) at 30%: the pair
    always fires in the same slot, never one alone (a per-valve modulator may split it)."""
    params = load_platform()
    modulator = WrenchModulator.for_platform(params)
    thrusts = np.zeros(8)
    thrusts[[0, 5]] = 3.0
    fired = [modulator.step(thrusts) for _ in range(100)]
    assert all(v[0] == v[5] for v in fired)
    assert 25 <= sum(v[0] for v in fired) <= 35  # 30% duty cycle
    assert not any(v[i] for v in fired for i in (1, 2, 3, 4, 6, 7))


@pytest.mark.parametrize(
    ("pulse_price", "expected"),
    [
        (1.0, [False, False, False, True, False, False, True, False]),  # at a full pulse
        (0.5, [False, False, True, False, False, True, False, False]),  # at 3/4 of one
    ],
)
def test_wrench_modulator_fires_a_lone_valve_at_its_threshold(pulse_price, expected):
    """0.3 pulses per slot on one valve that pushes and turns: it fires once (1 + price) / 2
    of a pulse is owed (owed 0.3, 0.6, 0.9, then 1.2 or -0.1, ...)."""
    modulator = WrenchModulator.for_platform(load_platform(), pulse_price)
    thrusts = np.zeros(8)
    thrusts[2] = 3.0  # -x at (0, +r): a force and a torque
    assert [modulator.step(thrusts)[2] for _ in range(8)] == expected


@pytest.mark.parametrize(
    ("thrust", "message"),
    [([1.0] * 7, "shape"), ([float("nan")] + [0.0] * 7, "finite"), ([-1.0] + [0.0] * 7, ">= 0")],
)
def test_wrench_modulator_rejects_bad_thrust(thrust, message):
    with pytest.raises(ValueError, match=message):
        WrenchModulator.for_platform(load_platform()).step(thrust)


@pytest.mark.parametrize("price", [0.0, 1.5, float("nan")])
def test_wrench_modulator_rejects_a_price_outside_zero_one(price):
    with pytest.raises(ValueError, match="pulse_price"):
        WrenchModulator.for_platform(load_platform(), price)


def test_sigma_delta_reports_the_wrench_impulse_it_still_owes():
    """Its integrators (desired minus delivered impulse per valve) through the wrench matrix."""
    params = load_platform()
    wrench = PlatformModel(params).body_wrench_matrix[:, 1:]
    modulator = SigmaDeltaModulator.for_platform(params)
    demand = np.array([3.0, 0.0, 7.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    modulator.step(demand)  # 0.3, 0.7 and 0.1 N s owed on valves 0, 2 and 5; nothing fires
    np.testing.assert_allclose(modulator.owed_wrench_n_s, wrench @ (demand * 0.1), atol=1e-12)
    assert np.any(modulator.owed_wrench_n_s != 0.0)
    with pytest.raises(ValueError, match="needs the modulator's wrench_matrix"):
        _ = SigmaDeltaModulator(8, 10.0, 0.1).owed_wrench_n_s


@given(st.lists(st.floats(0.0, 14.0), min_size=8, max_size=8), st.integers(5, 60))
@settings(max_examples=40, deadline=None)
def test_wrench_modulator_pulses_each_valves_own_impulse(thrusts, slots):
    """A calibrated file: what it owes is exactly desired (clipped to each valve's thrust)
    minus delivered at each valve's thrust; the valve of no thrust never opens."""
    modulator = WrenchModulator.for_platform(CALIBRATED)
    wrench, own = _body_wrench(CALIBRATED), np.array(CALIBRATED_N)
    desired = delivered = np.zeros(3)
    for _ in range(slots):
        valves = np.array(modulator.step(thrusts), dtype=float)
        assert valves[6] == 0.0
        desired = desired + wrench @ np.minimum(thrusts, own) * SLOT_S
        delivered = delivered + wrench @ (valves * own) * SLOT_S
    np.testing.assert_allclose(desired - delivered, modulator.owed_wrench_n_s, atol=1e-9)
    assert np.abs(desired - delivered).max() <= 3.0 * 13.0 * SLOT_S  # 3 of the largest pulse


def test_wrench_modulator_rejects_bad_valve_thrusts():
    with pytest.raises(ValueError, match="valve_thrust_n"):
        WrenchModulator(_body_wrench(load_platform()), [10.0] * 7, SLOT_S, 0.35)


DFKI = load_platform(PLATFORMS_DIR / "reacsa_dfki.toml")  # on 1 slot, at most 3, off at least 2
timing_limits = st.builds(
    lambda min_on, extra, min_off: TimingSlots(
        min_on, None if extra < 0 else min_on + extra, min_off
    ),
    st.integers(1, 3),
    st.integers(-1, 2),
    st.integers(1, 3),
)


def corrections(pulses: list[tuple[bool, ...]], limits: TimingSlots) -> int:
    """How many valve-slots the plant's rule (`legal_valves`) would change in `pulses`, the
    valves starting closed long enough to open (as the plant's at reset)."""
    was_open = np.zeros(len(pulses[0]), dtype=bool)
    run = np.full(len(pulses[0]), limits.min_off)
    changed = 0
    for valves in pulses:
        commanded = np.array(valves)
        applied, _ = legal_valves(commanded, was_open, run, limits)
        changed += int(np.sum(applied != commanded))
        run = np.where(commanded == was_open, run + 1, 1)
        was_open = commanded
    return changed


def dfki_modulators(params=DFKI):
    """Both modulators of a platform file, each as the reference stack builds it."""
    return SigmaDeltaModulator.for_platform(params), WrenchModulator.for_platform(params)


@given(
    limits=timing_limits,
    demands=st.lists(
        st.lists(st.floats(0.0, NOMINAL_N), min_size=8, max_size=8), min_size=1, max_size=80
    ),
)
@settings(max_examples=60, deadline=None)
def test_both_modulators_plan_only_legal_pulses_and_owe_what_they_did_not_fire(limits, demands):
    """Any limits, any demands: the plant's rule would change none of their pulses, and
    what each owes is exactly desired minus fired (a withheld pulse stays owed, a forced one
    is owed back)."""
    params = load_platform()
    wrench = _body_wrench(params)
    sigma_delta = SigmaDeltaModulator(8, NOMINAL_N, SLOT_S, wrench_matrix=wrench, timing=limits)
    joint = WrenchModulator(wrench, NOMINAL_N, SLOT_S, params.body.radius_m, timing=limits)
    for modulator in (sigma_delta, joint):
        pulses = [modulator.step(row) for row in demands]
        assert corrections(pulses, limits) == 0
        desired = wrench @ np.sum(demands, axis=0) * SLOT_S
        delivered = wrench @ np.sum(pulses, axis=0) * PULSE_N_S
        np.testing.assert_allclose(modulator.owed_wrench_n_s, desired - delivered, atol=1e-9)


@given(demands=slot_sequences, threshold_fraction=st.sampled_from([0.5, 1.0]))
@settings(max_examples=40, deadline=None)
def test_limits_that_never_bind_change_no_pulse(demands, threshold_fraction):
    """One-slot minima and no maximum: the same pulses and integrators as without limits."""
    free = SigmaDeltaModulator(3, NOMINAL_N, SLOT_S, threshold_fraction)
    timed = SigmaDeltaModulator(3, NOMINAL_N, SLOT_S, threshold_fraction, timing=TimingSlots())
    for row in demands:
        assert timed.step(row) == free.step(row)
    assert timed.integrators == free.integrators


def test_at_full_demand_a_valve_fires_its_longest_pulses_and_keeps_the_rest_owed():
    """DFKI's limits, valves 0 and 5 (a pure +y force) asked their full thrust for ten
    slots: each fires three slots, pauses two, fires three again (both modulators; the
    pair together); per valve the four withheld pulses stay owed."""
    demand = np.zeros(8)
    demand[[0, 5]] = DFKI.thrusters.nominal_thrust_n
    pulse = DFKI.thrusters.nominal_thrust_n * SLOT_S
    sigma_delta, joint = dfki_modulators()
    for modulator in (sigma_delta, joint):
        pulses = [modulator.step(demand) for _ in range(10)]
        for valve in (0, 5):
            assert "".join("1" if v[valve] else "0" for v in pulses) == "1110011100"
        assert not any(v[i] for v in pulses for i in (1, 2, 3, 4, 6, 7))
    np.testing.assert_allclose(np.array(sigma_delta.integrators)[[0, 5]], 4 * pulse)
    np.testing.assert_allclose(joint.owed_wrench_n_s, [0.0, 8 * pulse, 0.0], atol=1e-12)


def test_a_valve_held_open_fires_and_its_extra_pulse_is_paid_back():
    """A two-slot minimum on-time, one slot's worth of demand on valve 2: it fires two
    slots (the second counted as delivered, the integrator a pulse below zero), and fires
    again only once the demand has paid the extra pulse back."""
    params = load_platform(DEFAULT_PLATFORM_FILE)
    modulator = SigmaDeltaModulator(
        8, NOMINAL_N, SLOT_S, wrench_matrix=_body_wrench(params), timing=TimingSlots(min_on=2)
    )
    demand = np.zeros(8)
    demand[2] = NOMINAL_N
    assert modulator.step(demand)[2] and modulator.step(np.zeros(8))[2]
    assert modulator.integrators[2] == pytest.approx(-PULSE_N_S)
    demand[2] = 0.5 * NOMINAL_N  # half a pulse a slot: paid back after two, fires at four
    assert [modulator.step(demand)[2] for _ in range(4)] == [False, False, False, True]


def test_the_wrench_modulator_never_fires_a_valve_the_rule_holds_closed():
    """DFKI's two-slot minimum off-time: after valve 0 fired alone and closed, a pure +y
    force (valves 0 and 5) is served without valve 0 for a slot, by the best legal set."""
    _, joint = dfki_modulators()
    lone = np.zeros(8)
    lone[0] = DFKI.thrusters.nominal_thrust_n
    assert joint.step(lone)[0]  # fires (a pulse owed at the 3/4 threshold)
    assert not joint.step(np.zeros(8))[0]  # closes: the owed torque kick is its to pay back
    pair = np.zeros(8)
    pair[[0, 5]] = DFKI.thrusters.nominal_thrust_n
    fired = [np.flatnonzero(joint.step(pair)).tolist() for _ in range(2)]
    assert fired == [[5], [0, 5]]  # one slot closed of two: valve 0 may not reopen yet
