"""The docking task (`ff_gym.tasks.docking`): a drifting target drawn beside the platform,
capture by the probe inside the envelope, then the stack held at rest; failures on any other
contact. The captures here coast (every valve closed) from a start aimed at the receptacle."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import ff_gym
from ff_gym.geometry import world_to_body, wrap_angle
from ff_gym.params import load_platform
from ff_gym.scene import SceneBody, load_body
from ff_gym.tasks import DockTask, TaskError
from ff_gym.tasks.docking import (
    DEPTH_M,
    MAX_DRIFT_M_S,
    MAX_TURN_RAD_S,
    PROBE_OVERRIDES,
    STANDOFF_M,
    TARGET_FILE,
    TARGET_LEFT_FLOOR,
    TARGET_NAME,
    TUMBLE_RAD_S,
    docked_pose,
)

IDLE = np.array([0.0] + [-1.0] * 8, dtype=np.float32)
WHEEL = load_platform().wheel.start_speed_rad_s
PLATFORM = load_platform(None, PROBE_OVERRIDES)
TASK = DockTask.for_platform(PLATFORM)
TARGET_AT = (1.0, 0.5, 0.3)  # x, y, yaw of a target at rest


def dock_env(**kwargs):
    return gym.make("FloatingPlatformDock-v0", floor="flat", **kwargs)


def approach(env, speed_m_s: float, lateral_m: float = 0.0, back_m: float = 0.04):
    """Reset with the target at rest at `TARGET_AT` and the platform `back_m` behind its
    docked pose on the receptacle's axis (`lateral_m` off it), coasting in at `speed_m_s`."""
    task = env.unwrapped.task
    _, body = load_body(TARGET_FILE)
    target = SceneBody(TARGET_NAME, body, (*TARGET_AT, 0.0, 0.0, 0.0))
    x, y, yaw = docked_pose(np.array(TARGET_AT), task.receptacle, task.probe)
    axis = TARGET_AT[2] + task.receptacle.axis_rad  # out of the receptacle
    x += back_m * math.cos(axis) - lateral_m * math.sin(axis)
    y += back_m * math.sin(axis) + lateral_m * math.cos(axis)
    velocity = (-speed_m_s * math.cos(axis), -speed_m_s * math.sin(axis))
    start = (x, y, yaw, *velocity, 0.0, WHEEL)
    return env.reset(seed=1, options={"start_state": start, "bodies": [target]})


def coast(env, seconds: float):
    info = {}
    for _ in range(round(seconds * 100)):
        *_, terminated, truncated, info = env.step(IDLE)
        if terminated or truncated:
            return terminated, truncated, info
    return False, False, info


def test_the_dock_id_passes_both_env_checkers_with_the_tasks_six_entries():
    env = dock_env()
    assert env.observation_space.shape == (11 + 6,)
    check_env(env.unwrapped)
    sb3_check_env(dock_env().unwrapped, skip_render_check=True)


@pytest.mark.parametrize(
    ("env_id", "turn_rad_s"),
    [
        ("FloatingPlatformDock-v0", (0.0, MAX_TURN_RAD_S)),
        ("FloatingPlatformDebris-v0", TUMBLE_RAD_S),
    ],
)
def test_a_seed_draws_the_same_scene_and_the_target_beside_the_platform(env_id, turn_rad_s):
    draws = []
    for seed in (3, 3, 4):
        env = gym.make(env_id, floor="flat")
        observation, info = env.reset(seed=seed)
        target = np.array(info["bodies"][TARGET_NAME])
        draws.append((observation, target))
        task = env.unwrapped.task
        mouth = np.array(observation[11:13])
        distance = np.hypot(*(mouth - info["state"][:2]))
        assert STANDOFF_M[0] - 0.02 < distance < STANDOFF_M[1] + 0.02  # through mocap noise
        assert np.hypot(*target[3:5]) <= MAX_DRIFT_M_S
        assert turn_rad_s[0] <= abs(target[5]) <= turn_rad_s[1]
        x, y, yaw = docked_pose(target, task.receptacle, task.probe)
        np.testing.assert_allclose((x, y), observation[4:6], atol=0.01)
        assert abs(wrap_angle(yaw - observation[6])) < 0.01
    np.testing.assert_array_equal(draws[0][0], draws[1][0])
    np.testing.assert_array_equal(draws[0][1], draws[1][1])
    assert not np.array_equal(draws[0][1], draws[2][1])


def test_a_slow_aligned_approach_captures_and_the_stack_held_still_succeeds():
    env = dock_env()
    approach(env, speed_m_s=0.01)
    terminated, truncated, info = coast(env, 30.0)
    docking = info["docking"]
    assert terminated and not truncated and info["is_success"], docking
    assert docking["captured"] and docking["failure"] is None
    assert docking["capture"]["closing_speed_m_s"] == pytest.approx(0.01, abs=0.002)
    # Held for 10 s after the capture: momentum shared with the 60 kg target.
    assert info["success_time_s"] == pytest.approx(docking["capture"]["time_s"] + 10.0, abs=0.02)
    assert info["targets_passed"] == {"capture": 1}
    assert np.hypot(*info["state"][3:5]) == pytest.approx(0.01 * 221.67 / 281.67, rel=0.05)


@pytest.mark.parametrize(
    ("speed_m_s", "lateral_m", "reason"),
    [
        (0.05, 0.0, "closing speed 0.05"),
        (0.01, 0.04, "lateral offset 0.04"),
    ],
)
def test_the_ports_meeting_outside_the_envelope_fail_the_episode(speed_m_s, lateral_m, reason):
    env = dock_env()
    approach(env, speed_m_s, lateral_m)
    terminated, _, info = coast(env, 10.0)
    assert terminated and not info["is_success"]
    assert not info["docking"]["captured"]
    assert "outside the capture envelope" in info["docking"]["failure"]
    assert reason in info["docking"]["failure"]


def test_a_hull_touching_away_from_the_ports_fails_the_episode():
    env = dock_env()
    approach(env, 0.02, lateral_m=0.45)  # beside the face, clear of the receptacle's reach
    terminated, _, info = coast(env, 20.0)
    assert terminated and not info["is_success"]
    assert info["docking"]["failure"].startswith("contact away from the ports")


def test_the_target_sliding_off_the_floor_ends_the_scenario_without_failing_the_platform():
    """A target 2 cm inside the floor's +x edge, drifting out at 5 cm/s, the platform at
    rest well away: truncated (neither success nor failure) once its rim crosses."""
    env = dock_env()
    _, body = load_body(TARGET_FILE)
    edge_x = env.unwrapped.params.floor.size_m[0] / 2 - body.radius_m - 0.02
    target = SceneBody(TARGET_NAME, body, (edge_x, 0.0, 0.0, 0.05, 0.0, 0.0))
    env.reset(seed=1, options={"start_state": (0.0, 0.0, 0.0), "bodies": [target]})
    terminated, truncated, info = coast(env, 2.0)
    assert truncated and not terminated and not info["off_floor"]
    assert info["docking"]["ended"].startswith(TARGET_LEFT_FLOOR)
    assert info["docking"]["failure"] is None and info["time_s"] == pytest.approx(0.4, abs=0.03)


def test_the_reward_pays_the_capture_once_and_the_failure_penalty_on_failure():
    weights = ff_gym.RewardWeights()
    rewards = {}
    for speed in (0.01, 0.05):
        env = dock_env()
        approach(env, speed)
        for _ in range(1000):
            _, reward, terminated, _, info = env.step(IDLE)
            if info["docking"]["captured"] or terminated:
                break
        rewards[speed] = reward
    assert rewards[0.01] > weights.waypoint_bonus - 1.0
    assert rewards[0.05] < -weights.failure_penalty + 1.0


def test_the_tasks_entries_seen_from_the_platform():
    task = dock_env().unwrapped.task
    extra = np.array([[1.0, 2.0, 0.5, 0.1, 0.0, 0.02]])
    pose = np.array([[1.0, 1.0, math.pi / 2]])
    np.testing.assert_allclose(
        task.body_frame_extra(extra, pose),
        [[1.0, 0.0, 0.5 - math.pi / 2, 0.0, -0.1, 0.02]],
        atol=1e-12,
    )


def test_a_platform_without_a_probe_is_refused_in_one_line():
    with pytest.raises(TaskError, match="needs a probe port on the platform 'REACSA'"):
        gym.make("FloatingPlatformDock-v0", platform_overrides=None)
    assert DockTask.for_platform(load_platform()).probe is None  # its sets can be listed
    probe = DockTask.for_platform(load_platform(None, PROBE_OVERRIDES)).probe
    assert probe.kind == "probe" and probe.position_m == (0.35, 0.0) and DEPTH_M < 0.01


def test_the_batched_simulator_refuses_the_dock_task():
    assert "dock" in ff_gym.UNBATCHED_TASKS
    with pytest.raises(Exception, match="vector"):
        gym.make_vec("FloatingPlatformDock-v0", 2, vectorization_mode="vector_entry_point")


def test_a_plant_that_moves_no_other_bodies_is_refused_at_reset():
    """The link plant has no ``bodies`` option; a simulated plant without it stands in."""
    from ff_gym.env import FloatingPlatformEnv
    from ff_gym.simulated_plant import SIMULATION_RESET_OPTIONS, SimulatedPlant

    class AlonePlant(SimulatedPlant):
        reset_options = tuple(o for o in SIMULATION_RESET_OPTIONS if o != "bodies")

    params = load_platform(None, PROBE_OVERRIDES)
    env = FloatingPlatformEnv(task="dock", platform=params, plant=AlonePlant)
    with pytest.raises(ValueError, match="needs a plant that moves other bodies"):
        env.reset(seed=0)


def test_bodies_given_without_the_target_are_refused_in_one_line():
    _, body = load_body(TARGET_FILE)
    other = SceneBody("crate", body, (1.0, 1.0, 0.0, 0.0, 0.0, 0.0))
    env = dock_env()
    env.reset(seed=0)
    with pytest.raises(TaskError, match=r"needs a body named 'target'.*\['crate'\]"):
        env.reset(seed=0, options={"bodies": [other]})
    with pytest.raises(RuntimeError, match="call reset"):  # no half-reset episode steps
        env.step(IDLE)


def test_the_stack_frame_is_the_latched_pair_about_its_centre():
    frame = TASK.stack_frame(PLATFORM)
    assert frame.params.body.mass_kg == pytest.approx(PLATFORM.body.mass_kg + TASK.target.mass_kg)
    share = TASK.target.mass_kg / frame.params.body.mass_kg
    px, py, pyaw = docked_pose(np.zeros(3), TASK.receptacle, TASK.probe)
    apart_m = math.hypot(px, py)  # the platform's centre from the target's when docked
    assert math.hypot(*frame.offset_m) == pytest.approx(share * apart_m)
    # toward the target: the target's centre in the platform's frame, scaled by its share
    toward = np.array(world_to_body(-px, -py, pyaw))
    assert np.array(frame.offset_m) == pytest.approx(share * toward)
    observation = np.zeros(17)
    observation[:4] = (1.0, 2.0, 0.5, 30.0)
    seen = frame.measurement(observation)
    assert math.hypot(*(seen[:2] - observation[:2])) == pytest.approx(math.hypot(*frame.offset_m))
    assert list(seen[2:]) == [0.5, 30.0]
    # turning at 0.1 rad/s on the spot: the centre moves at 0.1 x its offset, across it
    vx, vy, rate = frame.rates(np.array([1.0, 2.0, 0.5, 0.0, 0.0, 0.1]))
    assert math.hypot(vx, vy) == pytest.approx(0.1 * math.hypot(*frame.offset_m))
    assert np.dot((vx, vy), seen[:2] - observation[:2]) == pytest.approx(0.0, abs=1e-12)
    assert rate == 0.1
    # and back: the stack centre's state, turned into the platform's, is the platform's
    platform = (1.0, 2.0, 0.5, 0.03, -0.02, 0.1, 30.0)
    vx, vy, rate = frame.rates(platform)
    cx, cy, yaw, wheel = frame.measurement((*platform[:3], platform[6]))
    assert frame.platform_state((cx, cy, yaw, vx, vy, rate, wheel)) == pytest.approx(platform)
