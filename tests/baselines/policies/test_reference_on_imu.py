"""The reference stack on `reacsa_imu.toml` (20 Hz poses 30 ms late, 2% lost; the IMU at
100 Hz) with ``observe_sensors``, and on variants whose IMU arrives late at one or two
rates: it flies on `ff_gym.inertial_estimation.InertialEstimator` fed from the
observation, holds while its position's std passes the file's ``hold_position_std_m``
and resumes on the poses after an outage; the refusals."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from baselines.evaluation.episode import run_episode
from baselines.policies.reference import ReferencePolicy
from ff_gym.env import FloatingPlatformEnv
from ff_gym.estimation import EstimatorTuning, StateEstimator
from ff_gym.inertial_estimation import InertialEstimator
from ff_gym.params import (
    PLATFORMS_DIR,
    OutageParams,
    ParameterError,
    load_platform,
    platform_toml,
)

IMU_FILE = PLATFORMS_DIR / "reacsa_imu.toml"
OUTAGE = OutageParams(start_s=3.0, duration_s=8.0)
BOUND_M = 0.02


def with_pose(**changes) -> object:
    """`reacsa_imu.toml`'s parameters, its ``[sensors.pose]`` table changed."""
    params = load_platform(IMU_FILE)
    pose = dataclasses.replace(params.sensors.pose, **changes)
    return dataclasses.replace(params, sensors=dataclasses.replace(params.sensors, pose=pose))


@pytest.fixture(scope="module")
def env():
    env = FloatingPlatformEnv(platform=IMU_FILE, observe_sensors=True)
    yield env
    env.close()


@pytest.mark.parametrize("start", [(0.4, -0.3, 0.5), (-0.6, 0.8, -1.0)])
def test_reaches_the_goal_on_the_inertial_filter(env, start):
    """From seeded starts the episode enters the paper's success set, tracking its plan as
    closely as the stack does on the default file (test_reference.py's bounds), its
    estimate within 2 cm of the truth (measured at most 5.2 mm)."""
    policy = ReferencePolicy(env)
    assert isinstance(policy.estimator, InertialEstimator)
    log = run_episode(env, policy, seed=5, options={"start_state": start})
    assert math.isfinite(log.time_to_success_s), "the episode never entered the success set"
    assert log.time_to_success_s <= log.trajectory.duration_s + 15.0
    position_error, yaw_error = log.tracking_errors()
    assert position_error < 0.025 and yaw_error < 0.01  # measured 0.011, 0.0037
    estimate_error = np.hypot(*(log.estimates[:, :2] - log.states[:, :2]).T)
    assert estimate_error.max() < 0.02
    assert policy.estimator.covariance.shape == (7, 7)
    assert "uncertainty_hold_steps" not in policy.episode_stats()  # the file gives no bound


@pytest.mark.parametrize(
    ("overrides", "follower"),
    [
        ({f"sensors.imu.{c}.latency_s": 0.02 for c in ("gyro", "accelerometer")}, "tvlqr"),
        (
            {
                "sensors.imu.accelerometer.rate_hz": 50.0,
                "sensors.imu.gyro.latency_s": 0.01,
                "sensors.imu.accelerometer.latency_s": 0.04,
                "sensors.pose.rate_hz": 10.0,
                "sensors.pose.latency_s": 0.02,
            },
            "mpc",
        ),
    ],
    ids=["late IMU", "two rates, poses held"],
)
def test_reaches_the_goal_on_a_late_imu(overrides, follower):
    """The IMU 20 ms late (the poses 30 ms); or the gyro at 100 Hz 10 ms late, the
    accelerometer at 50 Hz 40 ms late and 10 Hz poses 20 ms late, under the MPC: the
    episode enters the success set, the estimate within 2 cm of the truth."""
    env = FloatingPlatformEnv(platform=IMU_FILE, platform_overrides=overrides, observe_sensors=True)
    policy = ReferencePolicy(env, follower=follower)
    log = run_episode(env, policy, seed=5, options={"start_state": (0.4, -0.3, 0.5)})
    assert math.isfinite(log.time_to_success_s), "the episode never entered the success set"
    estimate_error = np.hypot(*(log.estimates[:, :2] - log.states[:, :2]).T)
    assert estimate_error.max() < 0.02
    env.close()


def test_an_outage_past_the_bound_holds_valves_closed_then_resumes():
    """An 8 s outage from 3 s into a 15 s plan, ``hold_position_std_m`` 2 cm: the stack
    holds once the dead-reckoned position's std passes it (measured from 6.5 s), its
    valves closed at every slot it holds, until the first pose after the outage (its
    capture at 11 s, 30 ms late); then it follows the rest of the plan to the goal."""
    env = FloatingPlatformEnv(
        platform=with_pose(outages=(OUTAGE,), hold_position_std_m=BOUND_M), observe_sensors=True
    )
    policy = ReferencePolicy(env)
    observation, info = env.reset(seed=5, options={"start_state": (-0.6, 0.8, -1.0)})
    policy.reset(observation, info)
    held, stds = [], []
    for step in range(round(60.0 / env.dt)):
        action = policy(observation)
        cov = policy.estimator.covariance[:2, :2]
        stds.append(math.sqrt(np.linalg.eigvalsh(cov).max()))
        held.append(policy.holding)
        if policy.holding and step % env.params.rates.steps_per_valve_slot == 0:
            assert np.all(action[1:] <= 0), step  # every valve closed
        observation, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    held, stds = np.array(held), np.array(stds)
    assert np.array_equal(held, stds > BOUND_M)  # holding exactly while past the bound
    times = np.flatnonzero(held) * env.dt
    outage_end = OUTAGE.start_s + OUTAGE.duration_s
    assert OUTAGE.start_s < times[0] < outage_end
    assert np.all(np.diff(times) < 1.5 * env.dt)  # one hold, then resumed
    assert outage_end <= times[-1] < outage_end + 0.1
    assert info["is_success"]
    assert policy.episode_stats()["uncertainty_hold_steps"] == len(times)
    env.close()


def test_on_a_file_without_an_imu_observing_the_sensors_changes_no_action():
    """`reacsa.toml` with ``observe_sensors``: the stack's paper filter, and the same
    actions bit for bit as without the option over 300 steps."""
    actions = []
    for observe in (False, True):
        env = FloatingPlatformEnv(observe_sensors=observe)
        policy = ReferencePolicy(env)
        assert type(policy.estimator) is StateEstimator
        observation, info = env.reset(seed=2, options={"start_state": (0.4, -0.3, 0.5)})
        policy.reset(observation, info)
        run = []
        for _ in range(300):
            run.append(policy(observation))
            observation, *_ = env.step(run[-1])
        actions.append(np.array(run))
        env.close()
    assert np.array_equal(*actions)


def test_refusals_in_one_line():
    """An IMU the env does not observe; the pose filters' tuning; a bound that is not > 0."""
    unobserved = FloatingPlatformEnv(platform=IMU_FILE)
    with pytest.raises(ValueError, match=r"observe_sensors=True") as refused:
        ReferencePolicy(unobserved)
    assert "\n" not in str(refused.value)
    observed = FloatingPlatformEnv(platform=IMU_FILE, observe_sensors=True)
    with pytest.raises(ValueError, match=r"takes no estimator_tuning"):
        ReferencePolicy(observed, estimator_tuning=EstimatorTuning())
    with pytest.raises(ParameterError, match=r"hold_position_std_m: must be > 0"):
        load_platform(IMU_FILE, {"sensors.pose.hold_position_std_m": 0.0})


def test_the_bound_is_written_back(tmp_path):
    """`platform_toml` writes the bound (read back to the same parameters), and leaves it
    out where the file gives none."""
    params = with_pose(hold_position_std_m=BOUND_M)
    written = tmp_path / "bound.toml"
    written.write_text(platform_toml(params))
    assert load_platform(written) == params
    assert "hold_position_std_m" not in platform_toml(load_platform(IMU_FILE))


def test_the_feed_forward_on_the_imu_is_the_filters_unfelt_acceleration_times_the_mass():
    """The MPC's default feed-forward on the IMU's file: the follower gets m d, d the
    inertial filter's unfelt acceleration (world frame), and no torque. (How much of a tilt
    d recovers depends on the turns that tell it from the accelerometer's body-frame bias.)"""
    env = FloatingPlatformEnv(platform=IMU_FILE, observe_sensors=True)
    policy = ReferencePolicy(env, follower="mpc")
    assert policy.disturbance_feedforward and type(policy.estimator) is InertialEstimator
    options = {"start_state": (0.3, 0.2, 0.0), "floor": {"tilt": (8e-4, -4e-4)}}
    observation, info = env.reset(seed=4, options=options)
    policy.reset(observation, info)
    for _ in range(200):
        observation, *_ = env.step(policy(observation))
    force_x, force_y, torque = policy.estimator.disturbance_wrench
    unfelt = policy.estimator.nav_state[9:11]
    assert np.all(unfelt != 0.0)  # moved from its prior's zero
    assert (force_x, force_y) == pytest.approx(tuple(unfelt * env.params.body.mass_kg))
    assert torque == 0.0
