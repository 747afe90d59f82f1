"""Valve timing limits on the pymunk env: each rule turns an illegal slot command into the
nearest legal one and is counted under its name; limits that never bind change nothing."""

import gymnasium as gym
import numpy as np
import pytest

import ff_gym  # noqa: F401  (registers the ids)
from ff_gym.params import PLATFORMS_DIR, load_platform
from ff_gym.physics import CommandedInput
from ff_gym.simulated_plant import SimulatedPlant
from ff_gym.valve_timing import RULES, PlannedValves, TimingSlots, legal_valves, slot_bounds

DFKI_FILE = PLATFORMS_DIR / "reacsa_dfki.toml"
DFKI = load_platform(DFKI_FILE)  # on 1 slot, at most 3, off at least 2
LONG_MIN_ON = load_platform(DFKI_FILE, overrides={"thrusters.min_on_time_s": 0.2})
WIDE = {"floor.size_m": [30.0, 30.0]}  # a floor that a minute of random thrust stays on
SLOT = DFKI.rates.steps_per_valve_slot
START = (0.5, -1.0, 0.3)
NO_CHANGES = dict.fromkeys(RULES, 0)


def make_env(platform, **kwargs) -> gym.Env:
    return gym.make(
        "FloatingPlatform-v0", platform=platform, sensor_noise=False, floor="flat", **kwargs
    )


def slot_actions(commands: np.ndarray) -> np.ndarray:
    """Continuous actions (slots * SLOT, 9) holding each slot's valve commands (slots, 8)."""
    actions = np.where(np.repeat(commands, SLOT, axis=0), 1.0, -1.0).astype(np.float32)
    return np.column_stack((np.zeros(len(actions), dtype=np.float32), actions))


def run(platform, commands: np.ndarray) -> list[dict]:
    """The info of every step of an episode driven by per-slot valve `commands`."""
    env = make_env(platform)
    env.reset(seed=0, options={"start_state": START})
    infos = []
    for action in slot_actions(commands):
        *_, terminated, truncated, info = env.step(action)
        assert not (terminated or truncated)
        infos.append(info)
    env.close()
    return infos


@pytest.mark.parametrize(
    ("platform", "commanded", "applied", "rule_slots"),
    [
        # Closed after one slot of a two-slot minimum on-time: open one more slot.
        (LONG_MIN_ON, "1000", "1100", {"min_on_time": [1]}),
        # Open four slots in a row at three at most: closed in the fourth, and then held
        # closed for the second slot of the minimum off-time.
        (DFKI, "111111", "111001", {"max_on_time": [3], "min_off_time": [4]}),
        # Reopened one slot after closing, at a two-slot minimum off-time: stays closed.
        (DFKI, "1011001", "1001001", {"min_off_time": [2]}),
        # A legal sequence stays as it is.
        (DFKI, "1100111001", "1100111001", {}),
    ],
)
def test_each_rule_makes_the_command_the_nearest_legal_one(
    platform, commanded, applied, rule_slots
):
    """Valve 0 commanded slot by slot (others closed): the valves open as `applied`, the
    estimator's input (``commanded_input``) follows them, and ``valve_timing`` counts one
    change of the rule at each slot of `rule_slots`, none elsewhere."""
    commands = np.zeros((len(commanded), 8), dtype=bool)
    commands[:, 0] = [c == "1" for c in commanded]
    infos = run(platform, commands)
    thrust = platform.thrusters.nominal_thrust_n
    for step, info in enumerate(infos):
        slot, phase = divmod(step, SLOT)
        expected_open = applied[slot] == "1"
        assert info["valves_open"][0] == expected_open, (step, info["valves_open"])
        assert not info["valves_open"][1:].any()
        assert info["commanded_input"][1] == (thrust if expected_open else 0.0), step
        changes = {rule: int(phase == 0 and slot in rule_slots.get(rule, ())) for rule in RULES}
        assert info["valve_timing"] == changes, step
    totals = {rule: len(rule_slots.get(rule, ())) for rule in RULES}
    assert infos[-1]["valve_timing_episode"] == totals
    assert infos[-1]["valve_open_time_s"][0] == pytest.approx(applied.count("1") * 0.1)


def runs(column: np.ndarray) -> list[tuple[bool, int]]:
    """(state, length in slots) of each run of one valve's per-slot states."""
    edges = np.flatnonzero(np.diff(column.astype(int))) + 1
    return [(bool(part[0]), len(part)) for part in np.split(column, edges)]


def test_random_commands_on_every_valve_keep_every_limit():
    """60 s of random commands (half the slots open) on all eight valves: every opening
    lasts 2 to 3 slots, every pause between openings at least 2, and the episode's counts
    add up to the slots where a valve did other than commanded."""
    commands = np.random.default_rng(0).random((600, 8)) < 0.5
    overrides = {"thrusters.min_on_time_s": 0.2, **WIDE}
    infos = run(load_platform(DFKI_FILE, overrides=overrides), commands)
    applied = np.array([info["valves_open"] for info in infos[::SLOT]])
    for valve in range(8):
        column = applied[:, valve]
        pieces = runs(column)
        lengths_on = [n for state, n in pieces[:-1] if state]  # the last may run on
        pauses = [n for state, n in pieces[1:-1] if not state]  # between two openings
        assert lengths_on and min(lengths_on) >= 2 and max(lengths_on) <= 3, valve
        assert min(pauses) >= 2, valve
    totals = infos[-1]["valve_timing_episode"]
    assert sum(totals.values()) == np.count_nonzero(applied != commands)
    assert all(totals[rule] > 0 for rule in RULES), totals  # every rule was needed


def test_the_model_of_the_commanded_input_predicts_the_legal_valves():
    """`CommandedInput` of the file (what a policy's own estimator predicts with) fed the
    raw commands gives the env's ``commanded_input``, the legal valves' thrust."""
    platform = load_platform(DFKI_FILE, overrides={"thrusters.min_on_time_s": 0.2, **WIDE})
    commands = np.random.default_rng(4).random((100, 8)) < 0.5
    infos = run(platform, commands)
    model = CommandedInput(platform)
    model.reset()
    changed = 0
    for step, info in enumerate(infos):
        slot, phase = divmod(step, SLOT)
        valves = tuple(commands[slot].tolist()) if phase == 0 else None
        np.testing.assert_array_equal(model.step(0.0, valves), info["commanded_input"])
        changed += phase == 0 and tuple(info["valves_open"].tolist()) != valves
    assert changed > 10  # the limits changed many slots' commands


def test_limits_that_never_bind_give_the_shipped_files_episode_bit_for_bit():
    """One-slot minimum on- and off-times (what every slot command already keeps) on the
    shipped REACSA file: the same states, rewards and valves at every step as the shipped
    file, which has no limits and no ``valve_timing`` entries."""
    slack = {"thrusters.min_on_time_s": 0.1, "thrusters.min_off_time_s": 0.1, **WIDE}
    commands = np.random.default_rng(1).random((200, 8)) < 0.5
    actions = slot_actions(commands)
    actions[:, 0] = np.random.default_rng(2).uniform(-1, 1, len(actions))
    episodes = []
    for overrides in (WIDE, slack):
        env = gym.make("FloatingPlatform-v0", platform_overrides=overrides, floor="random")
        env.reset(seed=3)
        episodes.append([env.step(action) for action in actions])
        env.close()
    shipped, limited = episodes
    for (obs, reward, *_, info), (obs_l, reward_l, *_, info_l) in zip(shipped, limited):
        assert "valve_timing" not in info
        assert info_l["valve_timing"] == NO_CHANGES
        np.testing.assert_array_equal(obs, obs_l)
        assert reward == reward_l
        np.testing.assert_array_equal(info["state"], info_l["state"])
        np.testing.assert_array_equal(info["valves_open"], info_l["valves_open"])
    assert shipped[-1][-1]["valve_open_time_s"].sum() > 50.0  # the valves fired


def test_the_rule_is_one_function_of_many_platforms():
    """`legal_valves` on a batch: each row judged on its own history."""
    limits = TimingSlots(min_on=2, max_on=3, min_off=2)
    commanded = np.array([[False], [True], [True], [True]])
    was_open = np.array([[True], [True], [False], [False]])
    run_slots = np.array([[1], [3], [1], [2]])
    applied, changed = legal_valves(commanded, was_open, run_slots, limits)
    np.testing.assert_array_equal(applied[:, 0], [True, False, False, True])
    np.testing.assert_array_equal(changed[:, :, 0], np.eye(3, 4, dtype=bool))  # in RULES order


@pytest.mark.parametrize("limits", [TimingSlots(2, 3, 2), TimingSlots(1, None, 3)])
def test_the_bounds_say_exactly_which_commands_the_rule_leaves_as_they_are(limits):
    """Every state of one valve (open or closed, 1 to 4 slots): a command lies within
    `slot_bounds` exactly when `legal_valves` applies it as given."""
    for was_open in (False, True):
        for run in range(1, 5):
            state = np.array([was_open]), np.array([run])
            must_open, may_open = slot_bounds(*state, limits)
            for command in (False, True):
                applied, _ = legal_valves(np.array([command]), *state, limits)
                within = bool(must_open[0] <= command <= may_open[0])
                assert within == (applied[0] == command), (was_open, run, command)


def test_a_policy_that_sends_what_it_planned_is_never_corrected():
    """`PlannedValves` on DFKI's file, random commands made legal by it and sent: the
    plant's rule changes none of them, and the next slot's bounds hold for what it keeps."""
    planned = PlannedValves.of(DFKI)
    assert PlannedValves.of(load_platform()) is None  # the shipped file has no limits
    commands = np.random.default_rng(4).random((60, 8)) < 0.5
    sent = []
    for command in commands:
        must_open, may_open = planned.bounds()
        legal = planned.latch(command)
        assert all(m <= v <= p for m, v, p in zip(must_open, legal, may_open))
        sent.append(legal)
    infos = run(DFKI, np.array(sent))
    assert infos[-1]["valve_timing_episode"] == NO_CHANGES
    assert np.array(sent).sum() < commands.sum()  # the limits did bind on the commands


def test_a_stop_closes_at_once_whatever_the_minimum_on_time():
    plant = SimulatedPlant(LONG_MIN_ON, floor="flat")
    wheel = LONG_MIN_ON.wheel.start_speed_rad_s
    plant.reset(np.random.default_rng(0), (*START, 0, 0, 0, wheel), plant.episode_options({}, ()))
    opened = plant.step(0.0, (True,) + (False,) * 7)
    assert opened.valves_open[0]
    plant.stop()
    stopped = plant.step(0.0, None)
    assert not any(stopped.valves_open) and stopped.valve_thrust_n[0] == 0.0


def test_an_episode_platform_with_other_limits_is_refused():
    env = make_env(DFKI_FILE)
    with pytest.raises(ValueError, match="its valve timing differs from the env's"):
        env.reset(options={"platform": load_platform()})
    env.close()
