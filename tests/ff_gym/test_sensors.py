"""Sensor noise has the paper's variances; latency and dropouts behave as documented."""

import math

import numpy as np
import pytest

from ff_gym.params import load_platform
from ff_gym.sensors import SensorOptions, Sensors, wrap_angle

PARAMS = load_platform()
DT = PARAMS.rates.physics_dt_s


def sample(sensors, truth, count):
    return np.array([sensors.measure(truth) for _ in range(count)])


def test_sample_variances_match_the_parameters():
    """n = 20000 samples: the sample variance has a relative standard error sqrt(2/n) = 1%;
    a 5% band is five standard errors."""
    sensors = Sensors(PARAMS.sensors, SensorOptions(), DT)
    truth = (1.0, -2.0, 0.5, 27.2)
    sensors.reset(np.random.default_rng(0), truth)
    samples = sample(sensors, truth, 20000)
    errors = samples - np.array(truth)
    variances = errors.var(axis=0, ddof=1)
    s = PARAMS.sensors
    expected = [
        s.pose_position_variance_m2,
        s.pose_position_variance_m2,
        s.pose_yaw_variance_rad2,
        s.wheel_speed_variance_rad2_s2,
    ]
    np.testing.assert_allclose(variances, expected, rtol=0.05)
    mean_bound = 4 * np.sqrt(np.array(expected) / 20000)  # four standard errors
    assert np.all(np.abs(errors.mean(axis=0)) < mean_bound)
    assert abs(np.corrcoef(errors[:, 0], errors[:, 1])[0, 1]) < 0.03  # independent axes


def test_noise_off_gives_the_truth_with_wrapped_yaw():
    sensors = Sensors(PARAMS.sensors, SensorOptions(noise=False), DT)
    sensors.reset(np.random.default_rng(0), (0, 0, 0, 0))
    assert sensors.measure((0.5, 0.25, 3 * math.pi / 2, 20.0)) == pytest.approx(
        (0.5, 0.25, -math.pi / 2, 20.0)
    )


def test_yaw_noise_wraps_across_pi():
    sensors = Sensors(PARAMS.sensors, SensorOptions(), DT)
    truth = (0.0, 0.0, math.pi - 1e-4, 0.0)
    sensors.reset(np.random.default_rng(1), truth)
    yaws = sample(sensors, truth, 2000)[:, 2]
    assert np.all((yaws >= -math.pi) & (yaws < math.pi))
    assert np.any(yaws < 0) and np.any(yaws > 0)  # some samples crossed pi
    wrapped_errors = [wrap_angle(y - truth[2]) for y in yaws]
    assert np.std(wrapped_errors) == pytest.approx(
        math.sqrt(PARAMS.sensors.pose_yaw_variance_rad2), rel=0.1
    )


def test_latency_delays_by_whole_steps():
    sensors = Sensors(PARAMS.sensors, SensorOptions(noise=False, latency_s=0.03), DT)
    sensors.reset(np.random.default_rng(0), (0.0, 0, 0, 0))
    seen = [sensors.measure((float(k), 0.0, 0.0, 0.0))[0] for k in range(1, 8)]
    assert seen == [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0]


def test_dropouts_repeat_the_last_sample_and_flag_it():
    sensors = Sensors(PARAMS.sensors, SensorOptions(noise=False, dropout_probability=0.3), DT)
    sensors.reset(np.random.default_rng(2), (0.0, 0, 0, 0))
    fresh, values = [], []
    for k in range(1, 5001):
        values.append(sensors.measure((float(k), 0.0, 0.0, 0.0))[0])
        fresh.append(sensors.fresh)
    fresh = np.array(fresh)
    assert fresh.mean() == pytest.approx(0.7, abs=0.03)
    values = np.array(values)
    steps = np.arange(1, 5001)
    np.testing.assert_array_equal(values[fresh], steps[fresh])  # fresh samples are current
    stale = np.flatnonzero(~fresh)
    stale = stale[stale > 0]
    np.testing.assert_array_equal(values[stale], values[stale - 1])  # stale ones repeat


def test_seeded_measurements_repeat_bit_for_bit():
    def run(seed):
        sensors = Sensors(PARAMS.sensors, SensorOptions(dropout_probability=0.1), DT)
        sensors.reset(np.random.default_rng(seed), (0, 0, 0, 0))
        return sample(sensors, (1.0, 2.0, 3.0, 4.0), 5000)

    np.testing.assert_array_equal(run(5), run(5))
    assert not np.array_equal(run(5), run(6))


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"latency_s": -0.1}, "latency_s"),
        ({"dropout_probability": 1.0}, "dropout_probability"),
        ({"latency_s": math.nan}, "latency_s"),
    ],
)
def test_bad_sensor_options_raise(options, message):
    with pytest.raises(ValueError, match=message):
        SensorOptions(**options)
