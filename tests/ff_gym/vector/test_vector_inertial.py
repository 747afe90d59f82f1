"""The batched IMU-driven filter (`ff_gym.vector.inertial`) against the scalar one
(`ff_gym.inertial_estimation.InertialEstimator`), platform by platform, on the batched
env's own sensors (each platform with its own IMU errors, fresh, late and dropped poses, an
outage, a reset part-way; the IMU at the physics rate or slower, late, its channels at
two rates), and its refused input; the batched learning stack on it, as
the pymunk one, consistent with noise on, and its refusals."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from ff_gym.geometry import wrap_angle
from ff_gym.inertial_estimation import InertialEstimator
from ff_gym.params import PLATFORMS_DIR
from ff_gym.vector.env import FloatingPlatformVectorEnv
from ff_gym.vector.inertial import BatchedInertialEstimator
from ff_gym.vector.learning import LearningVectorEnv
from ff_gym.wrappers import make_learning_env

IMU_FILE = PLATFORMS_DIR / "reacsa_imu.toml"
COUNT, STEPS, RESET_AT = 4, 300, 120
OUTAGE = {"sensors.pose.outages": [{"start_s": 1.0, "duration_s": 0.6}]}
SLOW_IMU = {  # the IMU every 2 physics steps, poses at 10 Hz 20 ms late
    "sensors.imu.gyro.rate_hz": 50.0,
    "sensors.imu.accelerometer.rate_hz": 50.0,
    "sensors.pose.rate_hz": 10.0,
    "sensors.pose.latency_s": 0.02,
}
LATE_IMU = {  # the IMU 20 ms late, the poses (30 ms) later still
    "sensors.imu.gyro.latency_s": 0.02,
    "sensors.imu.accelerometer.latency_s": 0.02,
}
HELD_POSES = {  # the IMU 40 ms late, the poses 20 ms: held until the IMU covers them
    "sensors.imu.gyro.latency_s": 0.04,
    "sensors.imu.accelerometer.latency_s": 0.04,
    "sensors.pose.latency_s": 0.02,
}
TWO_RATES = {  # the gyro at 100 Hz 10 ms late, the accelerometer at 50 Hz 30 ms late
    "sensors.imu.accelerometer.rate_hz": 50.0,
    "sensors.imu.gyro.latency_s": 0.01,
    "sensors.imu.accelerometer.latency_s": 0.03,
    "sensors.pose.rate_hz": 10.0,
    "sensors.pose.latency_s": 0.02,
}
FAST_ACCELEROMETER = {  # the gyro at 50 Hz 30 ms late, the accelerometer at 100 Hz
    "sensors.imu.gyro.rate_hz": 50.0,
    "sensors.imu.gyro.latency_s": 0.03,
    "sensors.pose.rate_hz": 10.0,
}


def vector_env(overrides: dict) -> FloatingPlatformVectorEnv:
    return FloatingPlatformVectorEnv(
        COUNT, platform=IMU_FILE, platform_overrides=overrides, observe_sensors=True
    )


@pytest.mark.parametrize(
    "timing",
    [{}, SLOW_IMU, LATE_IMU, HELD_POSES, TWO_RATES, FAST_ACCELEROMETER],
    ids=["100Hz", "50Hz", "late IMU", "held poses", "two rates", "fast accelerometer"],
)
def test_the_batched_filter_is_the_scalar_filter_on_every_platform(timing):
    env = vector_env({**OUTAGE, **timing})
    params = env.params
    obs, _ = env.reset(seed=7)
    batched = BatchedInertialEstimator(params, COUNT)
    batched.reset(np.arange(COUNT), obs[:, :4])
    scalars = [InertialEstimator(params) for _ in range(COUNT)]
    for filter_, row in zip(scalars, obs):
        filter_.reset(row[:4])
    rng = np.random.default_rng(2)
    fresh_seen, late_seen, worst = 0, 0, 0.0
    for step in range(STEPS):
        torque = rng.uniform(-1, 1, (COUNT, 1))
        valves = np.where(rng.random((COUNT, 8)) < 0.05, 1.0, -1.0)
        obs, _, _, _, info = env.step(np.hstack((torque, valves)).astype(np.float32))
        fresh, age, imu = obs[:, -7] == 1.0, obs[:, -6], obs[:, -5:]
        u = info["commanded_input"]
        batched.step(obs[:, :4], u, imu, fresh, age)
        for k, filter_ in enumerate(scalars):
            filter_.step(obs[k, :4], u[k], imu[k], bool(fresh[k]), float(age[k]))
        fresh_seen += fresh.sum()
        late_seen += (fresh & (age > 0)).sum()
        expected = np.array([f.state for f in scalars])
        scale = np.maximum(1.0, np.abs(expected))
        worst = max(worst, np.max(np.abs(batched.state - expected) / scale))
        for k, filter_ in enumerate(scalars):
            np.testing.assert_allclose(batched.nav_state[k], filter_.nav_state, rtol=0, atol=1e-9)
            np.testing.assert_allclose(
                batched.nav_covariance[k], filter_.nav_covariance, rtol=1e-9, atol=1e-15
            )
            np.testing.assert_allclose(
                batched.covariance[k], filter_.covariance, rtol=1e-9, atol=1e-15
            )
        if step == RESET_AT:  # platform 1 starts again, from its own moving state
            mask = np.arange(COUNT) == 1
            obs, _ = env.reset(options={"reset_mask": mask})
            rates = np.array([[0.01, -0.02, 0.03]])
            batched.reset(np.array([1]), obs[mask, :4], rates)
            scalars[1].reset(obs[1, :4], rates[0])
    assert worst < 1e-9
    assert late_seen > 10 and fresh_seen < COUNT * STEPS / 2  # late poses, and gaps
    biases = env.simulation.imu.gyro.turn_on_bias[:, 0]
    assert np.ptp(biases) > 0  # each platform its own IMU errors


def test_bad_input_is_refused_before_anything_changes():
    env = vector_env({})
    obs, _ = env.reset(seed=1)
    batched = BatchedInertialEstimator(env.params, COUNT)
    batched.reset(np.arange(COUNT), obs[:, :4])
    before = batched.nav_state
    imu = np.zeros((COUNT, 5))
    u = np.zeros((COUNT, 9))
    fresh = np.ones(COUNT, dtype=bool)
    with pytest.raises(ValueError, match="buffer"):
        batched.step(obs[:, :4], u, imu, fresh, np.full(COUNT, 1.0))  # older than the reset
    with pytest.raises(ValueError, match="whole physics steps"):
        batched.step(obs[:, :4], u, imu, fresh, np.full(COUNT, 0.005))
    imu[0, 1] = 0.01  # the gyro's sample old, the accelerometer's new
    with pytest.raises(ValueError, match="imu ages"):
        batched.step(obs[:, :4], u, imu, fresh, np.zeros(COUNT))
    np.testing.assert_array_equal(batched.nav_state, before)
    assert (batched.steps == 0).all()
    with pytest.raises(ValueError, match=r"\[sensors.imu\]"):
        BatchedInertialEstimator(FloatingPlatformVectorEnv(1).params, 1)


@pytest.mark.parametrize("timing", [{}, TWO_RATES], ids=["one rate", "late, two rates"])
def test_the_learning_stack_on_the_imu_file_runs_batched_as_on_pymunk(timing):
    """`LearningVectorEnv` and `make_learning_env` on the IMU file with its sensors observed,
    noise off (and on a variant whose channels arrive late at two rates): both on the
    inertial filter, the same observations (the default layout), rewards and ends decision
    by decision over 20 s of random inputs."""
    kwargs = {
        "platform": IMU_FILE,
        "platform_overrides": timing,
        "observe_sensors": True,
        "sensor_noise": False,
    }
    batched_env = LearningVectorEnv(num_envs=1, max_episode_s=20.0, **kwargs)
    env = make_learning_env("FloatingPlatform-v0", max_episode_s=20.0, **kwargs)
    assert isinstance(batched_env.estimator, BatchedInertialEstimator)
    options = {"start_state": (0.5, -0.4, 0.3), "floor": "flat"}
    batched, _ = batched_env.reset(seed=3, options=options)
    single, _ = env.reset(seed=3, options=options)
    assert single.shape == batched_env.single_observation_space.shape == (8,)
    rng = np.random.default_rng(0)
    moved = 0.0
    for k in range(200):
        np.testing.assert_allclose(batched[0], single, atol=1e-5, err_msg=f"decision {k}")
        torque = rng.uniform(-1, 1, 1)
        action = np.concatenate((torque, np.where(rng.random(8) < 0.2, 1.0, -1.0)))
        action = action.astype(np.float32)
        batched, batched_reward, batched_end, batched_cut, _ = batched_env.step(action[None])
        single, reward, end, cut, info = env.step(action)
        assert batched_reward[0] == pytest.approx(reward, abs=1e-6)
        assert (batched_end[0], batched_cut[0]) == (end, cut)
        moved = max(moved, np.abs(info["estimated_state"][3:5]).max())
        if end or cut:
            break
    assert k > 150 and moved > 0.02  # the platform moved, the filter followed it
    env.close()


def test_the_batched_learning_filter_is_consistent_with_noise_on():
    """64 platforms, noise on (each its own IMU errors, 20 Hz poses 30 ms late, 2% lost):
    the NEES of (x, y, theta, xdot, ydot) of the filter the learning env runs, averaged
    over platforms and 5 s of decisions, lies within the 95% bounds of a 64-run average of
    chi-square(5) values (as the scalar filter's on pymunk, `test_inertial_estimation`)."""
    count = 64
    envs = LearningVectorEnv(num_envs=count, platform=IMU_FILE, observe_sensors=True)
    envs.reset(seed=5)
    rng = np.random.default_rng(5)
    nees = []
    for _ in range(50):
        torque = rng.uniform(-1, 1, (count, 1))
        valves = np.where(rng.random((count, 8)) < 0.1, 1.0, -1.0)
        envs.step(np.hstack((torque, valves)).astype(np.float32))
        error = envs.estimator.nav_state[:, :5] - envs.simulation.state[:, :5]
        error[:, 2] = wrap_angle(error[:, 2])
        covariance = envs.estimator.nav_covariance[:, :5, :5]
        nees.append(np.einsum("ki,kij,kj->k", error, np.linalg.inv(covariance), error))
    low, high = chi2.ppf([0.025, 0.975], 5 * count) / count
    assert low <= np.mean(nees) <= high, (np.mean(nees), low, high)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"platform": IMU_FILE}, "observe_sensors=True"),
        ({"observe_sensors": True}, r"needs a platform file with a \[sensors.imu\]"),
    ],
)
def test_the_learning_stacks_refuse_an_imu_they_cannot_fuse_in_one_line(kwargs, message):
    for make in (
        lambda: LearningVectorEnv(num_envs=2, **kwargs),
        lambda: make_learning_env("FloatingPlatform-v0", **kwargs),
    ):
        with pytest.raises(ValueError, match=message) as refused:
            make()
        assert "\n" not in str(refused.value)
