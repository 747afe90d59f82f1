"""The IMU-driven filter (`ff_gym.inertial_estimation`) on seeded episodes of the env with
`reacsa_imu.toml` (20 Hz poses 30 ms late, 2% lost, an occlusion zone; the IMU at 100 Hz
with its per-episode biases, scale factors and misalignments) and ``observe_sensors``:
consistency (NEES, NIS within their 95% chi-square bounds), a noise-free run following
the truth, dead reckoning through a 20 s outage, and refused input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ff_gym.consistency import average_bounds, normalized_error
from ff_gym.env import FloatingPlatformEnv
from ff_gym.geometry import wrap_angle
from ff_gym.inertial_estimation import (
    NAV_DIM,
    InertialConstants,
    InertialEstimator,
    InertialTuning,
    propagated,
)
from ff_gym.params import PLATFORMS_DIR, OutageParams, load_platform

IMU_FILE = PLATFORMS_DIR / "reacsa_imu.toml"
RUNS, STEPS = 30, 500  # 5 s episodes
TORQUE_LIMIT_NM = 0.5  # the continuous action's wheel-torque scale on REACSA


@dataclasses.dataclass
class Run:
    """Per step: the 5-state NEES (x, y, theta, xdot, ydot), the position error (m, 2)
    and its covariance (2, 2); per pose: the NIS."""

    nees: np.ndarray
    position_error: np.ndarray
    position_covariance: np.ndarray
    nis: np.ndarray


def run_episode(
    env: FloatingPlatformEnv,
    seed: int,
    steps: int,
    valve_probability: float = 0.05,
    start: tuple[float, float, float] | None = None,
    tuning: InertialTuning | None = None,
    latency_known: bool = True,
) -> Run:
    """One episode under seeded random inputs (each valve opens in a 100 ms slot with
    `valve_probability`; the wheel torque a random walk), the filter fed what the
    observation gives."""
    rng = np.random.default_rng(seed)
    options = None if start is None else {"start_state": start}
    obs, info = env.reset(seed=seed, options=options)
    estimator = InertialEstimator(env.unwrapped.params, tuning)
    estimator.reset(obs[:4])
    nees, errors, covariances, nis = [], [], [], []
    torque = 0.0
    valves = np.zeros(8, dtype=bool)
    for step in range(steps):
        if step % 10 == 0:
            valves = rng.random(8) < valve_probability
            torque = float(np.clip(torque + 0.2 * rng.standard_normal(), -0.6, 0.6))
        action = np.concatenate([[torque], np.where(valves, 1.0, -1.0)]).astype(np.float32)
        obs, _, terminated, truncated, info = env.step(action)
        u = np.concatenate([[torque * TORQUE_LIMIT_NM], valves * 10.0])
        fresh = bool(info["measurement_fresh"])
        age = obs[-6] if latency_known else 0.0
        estimator.step(obs[:4], u, obs[-5:], fresh=fresh, pose_age_s=age)
        if fresh:
            nu, s = estimator.last_innovation, estimator.last_innovation_covariance
            nis.append(normalized_error(nu, s))
        estimate, p = estimator.nav_state, estimator.nav_covariance
        truth = info["state"]
        error = estimate[:5] - truth[:5]
        error[2] = wrap_angle(error[2])
        nees.append(normalized_error(error, p[:5, :5]))
        errors.append(error[:2])
        covariances.append(p[:2, :2])
        if terminated or truncated:
            break
    return Run(np.array(nees), np.array(errors), np.array(covariances), np.array(nis))


@pytest.fixture(scope="module")
def env() -> FloatingPlatformEnv:
    return FloatingPlatformEnv(platform=IMU_FILE, observe_sensors=True, max_episode_s=30.0)


def monte_carlo(env: FloatingPlatformEnv, runs: int = RUNS, **kwargs) -> tuple[float, float, int]:
    """Over seeds 0 .. runs - 1: the mean over runs and steps of the NEES, the mean of
    every pose's NIS, and their count."""
    runs = [run_episode(env, seed, STEPS, **kwargs) for seed in range(runs)]
    length = min(len(run.nees) for run in runs)
    anees = np.mean([run.nees[:length] for run in runs])
    nis = np.concatenate([run.nis for run in runs])
    return float(anees), float(nis.mean()), len(nis)


def test_nees_and_nis_lie_within_their_95_percent_bounds(env):
    """Over 30 seeded runs the NEES of (x, y, theta, xdot, ydot), averaged over runs and
    steps, lies within the 95% bounds of a 30-run average of chi-square(5) values (the
    time average only narrows its spread); the mean NIS of every pose (~3000, nearly
    independent) within those of the mean of that many chi-square(3) values."""
    anees, anis, count = monte_carlo(env)
    low, high = average_bounds(5, RUNS)
    assert low <= anees <= high, (anees, low, high)
    low, high = average_bounds(3, count)
    assert low <= anis <= high, (anis, low, high)


def test_the_bounds_catch_a_filter_that_takes_late_poses_as_current(env):
    """The poses of the first 10 runs taken as captured now (their 30 ms latency
    ignored): the NEES leaves its bound (measured 14.8 over 30 runs against 6.2), so the
    test above can fail."""
    anees, _, _ = monte_carlo(env, runs=10, latency_known=False)
    assert anees > average_bounds(5, 10)[1], anees


def test_noise_free_estimate_follows_the_truth():
    """No sensor noise and no IMU error: within 0.2 mm, 1 urad and 0.5 mm/s of the truth
    at every step of a 10 s run on the random floor (its slope unfelt, estimated), the
    poses 30 ms late."""
    quiet = FloatingPlatformEnv(
        platform=IMU_FILE, observe_sensors=True, sensor_noise=False, max_episode_s=30.0
    )
    rng = np.random.default_rng(7)
    obs, info = quiet.reset(seed=7, options={"start_state": (0.3, -0.5, 2.0)})
    estimator = InertialEstimator(quiet.params)
    estimator.reset(obs[:4])
    worst = np.zeros(5)
    for step in range(1000):
        if step % 10 == 0:
            valves = rng.random(8) < 0.1
            torque = float(rng.uniform(-0.8, 0.8))
        action = np.concatenate([[torque], np.where(valves, 1.0, -1.0)]).astype(np.float32)
        obs, _, _, _, info = quiet.step(action)
        u = np.concatenate([[torque * TORQUE_LIMIT_NM], valves * 10.0])
        estimator.step(obs[:4], u, obs[-5:], info["measurement_fresh"], obs[-6])
        error = estimator.state[:5] - info["state"][:5]
        error[2] = wrap_angle(error[2])
        worst = np.maximum(worst, np.abs(error))
    assert np.all(worst < [2e-4, 2e-4, 1e-6, 5e-4, 5e-4]), worst  # measured 7.5e-5, 8e-8, 1.9e-4
    assert abs(estimator.state[6] - info["state"][6]) < 1e-6


def test_position_error_stays_within_three_sigma_through_a_20_s_outage():
    """10 s of poses, then a 20 s outage: the position covariance grows, and at its end
    the position error lies within 3 sigma (Mahalanobis distance <= 3) in every one of
    10 seeded runs (a small sample: the 100-run figure is in docs/sensors.md)."""
    params = load_platform(IMU_FILE)
    pose = dataclasses.replace(params.sensors.pose, outages=(OutageParams(10.0, 20.0),))
    params = dataclasses.replace(params, sensors=dataclasses.replace(params.sensors, pose=pose))
    outage = FloatingPlatformEnv(platform=params, observe_sensors=True, max_episode_s=40.0)
    end = round(30.0 / params.rates.physics_dt_s)  # t = 30 s: 20 s since the last capture
    inside = []
    for seed in range(10):
        start = tuple(np.random.default_rng(seed).uniform([-1.0, -2.0, -3.0], [1.0, 2.0, 3.0]))
        run = run_episode(outage, seed, end, valve_probability=0.02, start=start)
        assert len(run.nees) == end
        p = run.position_covariance
        assert np.trace(p[end - 1]) > 1e4 * np.trace(p[990])  # dead reckoning: it grows
        error = run.position_error[end - 1]
        inside.append(float(error @ np.linalg.solve(p[end - 1], error)) <= 9.0)
    assert all(inside), inside


def test_bad_input_is_refused_and_leaves_the_estimate():
    with pytest.raises(ValueError, match=r"\[sensors.imu\]"):
        InertialEstimator(load_platform())
    params = load_platform(IMU_FILE)
    imu = params.sensors.imu
    slow = dataclasses.replace(imu.accelerometer, rate_hz=50.0)
    both = dataclasses.replace(
        imu, gyro=dataclasses.replace(imu.gyro, rate_hz=50.0), accelerometer=slow
    )
    odd = dataclasses.replace(params.sensors.pose, rate_hz=100.0 / 3)
    with pytest.raises(ValueError, match="whole number of IMU intervals"):
        InertialEstimator(
            dataclasses.replace(
                params, sensors=dataclasses.replace(params.sensors, imu=both, pose=odd)
            )
        )
    estimator = InertialEstimator(params)
    with pytest.raises(RuntimeError, match="reset"):
        estimator.step((0, 0, 0, 27.2), [0.0] * 9, (0, 0, 0, 0, 0))
    estimator.reset((0.1, 0.2, 0.3, 27.2))
    before, covariance = estimator.nav_state, estimator.nav_covariance
    assert before.shape == (NAV_DIM,) and estimator.covariance.shape == (7, 7)
    for args, message in (
        (((0, 0, np.nan, 27.2), [0.0] * 9, (0, 0, 0, 0, 0)), "measurement"),
        (((0, 0, 0, 27.2), [0.0] * 8, (0, 0, 0, 0, 0)), "input u"),
        (((0, 0, 0, 27.2), [0.0] * 9, (0, 0, 0, 0)), "imu"),
        (((0, 0, 0, 27.2), [0.0] * 9, (0, 0.01, 0, 0, 0)), "imu ages"),
    ):
        with pytest.raises(ValueError, match=message):
            estimator.step(*args)
    with pytest.raises(ValueError, match="buffer"):
        estimator.step((0, 0, 0, 27.2), [0.0] * 9, (0, 0, 0, 0, 0), True, 5.0)
    with pytest.raises(ValueError, match="whole physics steps"):
        estimator.step((0, 0, 0, 27.2), [0.0] * 9, (0, 0, 0, 0, 0), True, 0.005)
    np.testing.assert_array_equal(estimator.nav_state, before)
    np.testing.assert_array_equal(estimator.nav_covariance, covariance)
    with pytest.raises(ValueError, match="bound_std_fraction"):
        InertialTuning(bound_std_fraction=-1.0)


def test_the_unfelt_accelerations_walk_grows_with_the_speed():
    """q_d = q_0 + c |v|: one sample at 0.3 m/s (a 3-4-5 velocity) adds c |v| t more to
    d's variance than at rest, and the walk's constant part alone when c = 0."""
    tuning = InertialTuning(
        unfelt_acceleration_walk_m2_s5=1e-7, unfelt_acceleration_walk_per_speed_m_s4=2e-6
    )
    c = InertialConstants.of(load_platform(PLATFORMS_DIR / "reacsa_imu.toml"), tuning, None)
    t, p = c.imu_interval_s, np.diag(c.prior_diagonal)
    rest, moving = np.zeros(NAV_DIM), np.zeros(NAV_DIM)
    moving[3:5] = 0.18, 0.24
    sample = np.array([0.0, 0.0, 0.0])
    _, p_rest = propagated(rest, p, sample, t, c.q_c, c.walk_per_speed)
    _, p_moving = propagated(moving, p, sample, t, c.q_c, c.walk_per_speed)
    for axis in (9, 10):
        assert p_rest[axis, axis] == pytest.approx(p[axis, axis] + 1e-7 * t, rel=1e-12)
        assert p_moving[axis, axis] - p_rest[axis, axis] == pytest.approx(2e-6 * 0.3 * t)
    _, p_constant = propagated(moving, p, sample, t, c.q_c)
    np.testing.assert_array_equal(p_constant[9:, 9:], p_rest[9:, 9:])
