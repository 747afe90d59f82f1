"""The IMU-driven filter (`ff_gym.inertial_estimation`) on variants of `reacsa_imu.toml`
whose IMU channels arrive late (``latency_s``) or sample at two rates: on seeded
episodes of the env with ``observe_sensors``, the estimate at the current step against
the truth and against the latency-free filter, the frontier's exactness with noise off,
consistency, and the files it refuses."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ff_gym.consistency import average_bounds, normalized_error
from ff_gym.env import FloatingPlatformEnv
from ff_gym.geometry import wrap_angle
from ff_gym.inertial_estimation import InertialEstimator
from ff_gym.params import PLATFORMS_DIR, PlatformParams, load_platform

IMU_FILE = PLATFORMS_DIR / "reacsa_imu.toml"
LATENCY_S = 0.02
SKIP = 50  # steps left out of the averages: the filter settling from its prior
LATE_IMU = {
    "sensors.imu.gyro.latency_s": LATENCY_S,
    "sensors.imu.accelerometer.latency_s": LATENCY_S,
}
UNEVEN = {  # poses at 10 Hz: a whole number of the 50 Hz channel's intervals
    "gyro fast": {"sensors.imu.accelerometer.rate_hz": 50.0, "sensors.pose.rate_hz": 10.0},
    "accelerometer fast": {"sensors.imu.gyro.rate_hz": 50.0, "sensors.pose.rate_hz": 10.0},
    "gyro fast, latencies differ": {
        "sensors.imu.accelerometer.rate_hz": 50.0,
        "sensors.pose.rate_hz": 10.0,
        "sensors.imu.gyro.latency_s": 0.01,
        "sensors.imu.accelerometer.latency_s": 0.03,
    },
}


@dataclasses.dataclass
class Flight:
    """Per step (0: the reset): each filter's `state` (steps + 1, 7), `covariance` (steps +
    1, 7, 7) and `nav_state` (steps + 1, 11), and the true state (steps + 1, 7)."""

    states: np.ndarray
    covariances: np.ndarray
    nav_states: np.ndarray
    truths: np.ndarray


def fly(
    params: PlatformParams,
    seed: int,
    steps: int,
    filters: list[tuple[InertialEstimator, float]],
    noise: bool = True,
) -> list[Flight]:
    """One episode under seeded random inputs (valves open in a 100 ms slot with
    probability 0.05, a random wheel torque per slot), each filter of `filters` fed the
    observation with its IMU ages less its shift (s, at least 0: a filter that takes the
    samples as newer than they are)."""
    env = FloatingPlatformEnv(platform=params, observe_sensors=True, sensor_noise=noise)
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    records: list[list[tuple[np.ndarray, ...]]] = [[] for _ in filters]
    for (estimator, _), record in zip(filters, records):
        estimator.reset(obs[:4])
        record.append((estimator.state, estimator.covariance, estimator.nav_state))
    truths = [info["state"]]
    for step in range(steps):
        if step % 10 == 0:
            valves, torque = rng.random(8) < 0.05, rng.uniform(-1.0, 1.0)
        action = np.concatenate([[torque], np.where(valves, 1.0, -1.0)]).astype(np.float32)
        obs, _, _, _, info = env.step(action)
        for (estimator, shift_s), record in zip(filters, records):
            imu = obs[-5:].astype(float)
            imu[[1, 4]] = np.maximum(imu[[1, 4]] - shift_s, 0.0)
            fresh = bool(info["measurement_fresh"])
            estimator.step(obs[:4], info["commanded_input"], imu, fresh, float(obs[-6]))
            record.append((estimator.state, estimator.covariance, estimator.nav_state))
        truths.append(info["state"])
    env.close()
    return [Flight(*map(np.array, zip(*record)), np.array(truths)) for record in records]


def errors(estimates: np.ndarray, truths: np.ndarray) -> np.ndarray:
    """(x, y, theta, xdot, ydot) errors (n, 5), the yaw's wrapped."""
    error = estimates[:, :5] - truths[:, :5]
    error[:, 2] = wrap_angle(error[:, 2])
    return error


def rms(flights: list[Flight]) -> np.ndarray:
    """The RMS of `state`'s position error (m, the norm) and yaw error (rad) at the current
    step over the flights' steps past `SKIP`."""
    error = np.concatenate([errors(f.states, f.truths)[SKIP:] for f in flights])
    return np.sqrt([np.mean(np.sum(error[:, :2] ** 2, axis=1)), np.mean(error[:, 2] ** 2)])


def anees(flights: list[Flight], at: np.ndarray | None = None) -> float:
    """The 5-state NEES of `state` and `covariance` averaged over the flights' steps past
    `SKIP`, against the truth at the steps `at` (default: the current ones)."""
    values = []
    for flight in flights:
        steps = np.arange(len(flight.truths)) if at is None else at
        error = errors(flight.states, flight.truths[steps])
        pairs = zip(error[SKIP:], flight.covariances[SKIP:])
        values += [normalized_error(e, p[:5, :5]) for e, p in pairs]
    return float(np.mean(values))


@pytest.mark.parametrize("pose_latency_s", [0.03, 0.0], ids=["poses later", "poses held"])
def test_with_a_20_ms_imu_latency_the_state_now_tracks_as_without_one(pose_latency_s):
    """5 seeded runs of 5 s, the IMU 20 ms late (the poses 30 ms late, so later still, or
    not late, so held until the IMU covers their capture): `state` at the current step
    is within 15% of the latency-free filter's RMS error on the same episodes (the same
    draws: the latency only delays delivery), and consistent (the NEES's average within
    its 95% bounds); a latency-free filter fed the late samples as if current is
    measurably worse in yaw (its state 20 ms old)."""
    pose = {"sensors.pose.latency_s": pose_latency_s}
    late, prompt = load_platform(IMU_FILE, {**LATE_IMU, **pose}), load_platform(IMU_FILE, pose)
    aware, ignorant, reference = [], [], []
    for seed in range(5):
        filters = [(InertialEstimator(late), 0.0), (InertialEstimator(prompt), LATENCY_S)]
        flights = fly(late, seed, 500, filters)
        aware.append(flights[0])
        ignorant.append(flights[1])
        reference.append(fly(prompt, seed, 500, [(InertialEstimator(prompt), 0.0)])[0])
        np.testing.assert_array_equal(flights[0].truths, reference[-1].truths)
    assert np.all(rms(aware) <= 1.15 * rms(reference)), (rms(aware), rms(reference))
    assert rms(ignorant)[1] > 1.1 * rms(aware)[1], (rms(ignorant), rms(aware))
    low, high = average_bounds(5, len(aware))
    assert low <= anees(aware) <= high, anees(aware)


def interval_ends(params: PlatformParams, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """For each step 0 .. steps, the end of the latest propagation interval (the slower
    channel's) that has ended, and of the latest that both channels' samples have reached
    after their latencies (the frontier)."""
    imu, dt = params.sensors.imu, params.rates.physics_dt_s
    interval = round(1.0 / (min(imu.gyro.rate_hz, imu.accelerometer.rate_hz) * dt))
    latency = round(max(imu.gyro.latency_s, imu.accelerometer.latency_s) / dt)
    step = np.arange(steps + 1)
    return step // interval * interval, np.maximum((step - latency) // interval * interval, 0)


def test_noise_free_the_estimates_follow_the_truth_of_their_steps():
    """No sensor noise and no IMU error, 10 s, the IMU 20 ms late: `nav_state` is the
    state at the frontier (the latest interval the late samples cover) within 0.2 mm, 1
    urad and 0.5 mm/s of the truth of that step, as the latency-free filter is of the
    current one (test_inertial_estimation.py); `state`, extrapolated to the current step,
    within 0.3 mm, 0.5 mrad and 3 mm/s of the truth there (the samples of the latency's
    steps not arrived yet: a valve's push unseen for 20 ms)."""
    params = load_platform(IMU_FILE, LATE_IMU)
    (flight,) = fly(params, 7, 1000, [(InertialEstimator(params), 0.0)], noise=False)
    ended, frontier = interval_ends(params, 1000)
    assert np.array_equal(ended, np.arange(1001)) and frontier[-1] == 998
    worst = np.abs(errors(flight.nav_states, flight.truths[frontier])).max(axis=0)
    assert np.all(worst < [2e-4, 2e-4, 1e-6, 5e-4, 5e-4]), worst
    worst = np.abs(errors(flight.states, flight.truths)).max(axis=0)
    assert np.all(worst < [3e-4, 3e-4, 5e-4, 3e-3, 3e-3]), worst


@pytest.mark.parametrize("name", list(UNEVEN))
def test_noise_free_the_faster_channel_averaged_is_the_slower_rate(name):
    """No sensor noise and no IMU error, 10 s: with one channel at 100 Hz, the filter's
    `nav_state` is at every step that of the filter with both channels at 50 Hz and both
    at the longer latency (the mean of two 10 ms means is the 20 ms mean, the frontier
    the same), and within 0.2 mm and 1 urad of the truth at its frontier."""
    params = load_platform(IMU_FILE, UNEVEN[name])
    imu = params.sensors.imu
    latency = max(imu.gyro.latency_s, imu.accelerometer.latency_s)
    slow = load_platform(
        IMU_FILE,
        {
            **UNEVEN[name],
            **{f"sensors.imu.{c}.rate_hz": 50.0 for c in ("gyro", "accelerometer")},
            **{f"sensors.imu.{c}.latency_s": latency for c in ("gyro", "accelerometer")},
        },
    )
    (flight,) = fly(params, 7, 1000, [(InertialEstimator(params), 0.0)], noise=False)
    (reference,) = fly(slow, 7, 1000, [(InertialEstimator(slow), 0.0)], noise=False)
    np.testing.assert_array_equal(flight.truths, reference.truths)
    np.testing.assert_allclose(flight.nav_states, reference.nav_states, rtol=0, atol=1e-12)
    frontier = interval_ends(params, 1000)[1]
    worst = np.abs(errors(flight.nav_states, flight.truths[frontier])).max(axis=0)
    assert np.all(worst[:3] < [2e-4, 2e-4, 1e-6]), worst


@pytest.mark.parametrize("name", list(UNEVEN))
def test_two_rates_give_a_consistent_estimate(name):
    """5 seeded runs of 5 s with noise on, the channels at 100 and 50 Hz: the NEES of
    `state` and `covariance` against the truth at the end of the latest interval,
    averaged, lies within its 95% bounds."""
    params = load_platform(IMU_FILE, UNEVEN[name])
    flights = [fly(params, seed, 500, [(InertialEstimator(params), 0.0)])[0] for seed in range(5)]
    low, high = average_bounds(5, len(flights))
    value = anees(flights, interval_ends(params, 500)[0])
    assert low <= value <= high, value


def test_channels_whose_intervals_are_not_multiples_are_refused_in_one_line():
    params = load_platform(
        IMU_FILE,
        {
            "sensors.imu.gyro.rate_hz": 50.0,
            "sensors.imu.accelerometer.rate_hz": 100.0 / 3,
            "sensors.pose.rate_hz": 10.0 / 3,
        },
    )
    with pytest.raises(ValueError) as refused:
        InertialEstimator(params)
    message = str(refused.value)
    assert "gyro at 50 Hz" in message and "accelerometer at 33.3333 Hz" in message
    assert "\n" not in message
    with pytest.raises(ValueError, match=r"buffer_s \(0.01 s\) must cover the IMU's latency"):
        InertialEstimator(load_platform(IMU_FILE, LATE_IMU), buffer_s=0.01)


def test_a_readout_older_than_its_channel_allows_is_refused():
    """The gyro 20 ms late: its readout can be 2 steps old, not 3."""
    estimator = InertialEstimator(load_platform(IMU_FILE, LATE_IMU))
    estimator.reset((0.1, 0.2, 0.3, 27.2))
    estimator.step((0, 0, 0, 27.2), [0.0] * 9, (0, 0.01, 0, 0, 0.01))
    before = estimator.nav_state
    with pytest.raises(ValueError, match="imu ages"):
        estimator.step((0, 0, 0, 27.2), [0.0] * 9, (0, 0.03, 0, 0, 0.02))
    np.testing.assert_array_equal(estimator.nav_state, before)
