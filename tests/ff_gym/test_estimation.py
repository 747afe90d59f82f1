"""The state estimator (paper sec. III-C-3) and the EstimatedState wrapper, on the real env.

Bounds below refer to the default REACSA file: pose noise std sqrt(1e-5) = 3.16 mm and
3.16 mrad, wheel-speed noise std sqrt(1e-4) = 0.01 rad/s. With the default tuning the
filter's own steady-state standard deviations are about 0.7 mm and 2 mm/s per axis,
0.9 mrad and 4 mrad/s in yaw (see `test_covariance_reaches_a_steady_state`).
"""

import copy
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from ff_gym.disturbance_estimation import DisturbanceEstimator
from ff_gym.env import FloatingPlatformEnv
from ff_gym.estimation import EstimatorTuning, StateEstimator
from ff_gym.params import PLATFORMS_DIR, load_platform
from ff_gym.wrappers import EstimatedState

SENSORS = load_platform().sensors  # the paper's noise (sec. IV-A)
POSITION_STD = math.sqrt(SENSORS.pose_position_variance_m2)  # m
YAW_STD = math.sqrt(SENSORS.pose_yaw_variance_rad2)  # rad
WHEEL_STD = math.sqrt(SENSORS.wheel_speed_variance_rad2_s2)  # rad/s
CONVERGED_AFTER = 500  # steps (5 s): the slowest filter pole is ~3 rad/s, e^-15 of the prior

# Valve pairs that push along one body axis with no torque, and pure torque couples.
PUSH = {"+x": (3, 6), "-x": (2, 7), "+y": (0, 5), "-y": (1, 4)}
COUPLE = {+1: (0, 4), -1: (1, 5)}


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def valve_action(torque_fraction, valves):
    action = -np.ones(9, dtype=np.float32)
    action[0] = torque_fraction
    for valve in valves:
        action[1 + valve] = 1.0
    return action


def drive(env, seconds, seed, options=None):
    """Run `env` under a seeded exciting policy; returns (measurements, inputs, fresh, states).

    Every 100 ms slot: a PD on the true state toward a target redrawn every 3 s (within
    1 m of the start and of the floor's edge), bang-bang with force pairs; yaw damped
    with couples; a random valve now and then. The wheel gets seeded random torque
    (about 0.05 N m) pulled back toward its start speed. The true state only drives the
    excitation: it keeps the platform on the floor and the wheel off its rated speed.
    """
    rng = np.random.default_rng(seed)
    observation, info = env.reset(seed=seed, options=options)
    start = info["state"]
    measurements, inputs, fresh, states = [observation[:4]], [], [True], [info["state"]]
    target = start[:2]
    inside = np.array(env.params.floor.size_m) / 2 - 1.0  # targets 1 m inside the edge
    valves: set[int] = set()
    for k in range(round(seconds / env.dt)):
        state = info["state"]
        if k % 10 == 0:
            if k % 300 == 0:
                target = np.clip(start[:2] + rng.uniform(-1.0, 1.0, 2), -inside, inside)
            force = -0.5 * (state[:2] - target) - 3.0 * state[3:5]
            c, s = math.cos(state[2]), math.sin(state[2])
            body_x, body_y = c * force[0] + s * force[1], -s * force[0] + c * force[1]
            valves = set()
            for value, plus, minus in ((body_x, "+x", "-x"), (body_y, "+y", "-y")):
                if abs(value) > 0.02:
                    valves.update(PUSH[plus if value > 0 else minus])
            if abs(state[5]) > 0.05:
                valves.update(COUPLE[-1 if state[5] > 0 else 1])
            elif rng.random() < 0.1:
                valves.add(int(rng.integers(8)))
        torque = np.clip(0.05 * (start[6] - state[6]) + rng.normal(0.0, 0.1), -1.0, 1.0)
        observation, _, terminated, truncated, info = env.step(valve_action(torque, valves))
        assert not (terminated or truncated), f"the excitation ended the episode at step {k}"
        measurements.append(observation[:4])
        inputs.append(info["commanded_input"])
        fresh.append(info["measurement_fresh"])
        states.append(info["state"])
    return measurements, inputs, fresh, np.array(states)


def run_estimator(env, measurements, inputs, fresh, tuning=None, variances=None):
    """Estimates after each step (estimator reset on the first measurement).

    Appends the diagonal of the covariance after each step to `variances` if given.
    """
    estimator = StateEstimator(env.params, tuning)
    estimator.reset(measurements[0])
    estimates = [estimator.state]
    if variances is not None:
        variances.append(np.diag(estimator.covariance))
    for measurement, u, is_fresh in zip(measurements[1:], inputs, fresh[1:]):
        estimator.step(measurement, u, is_fresh)
        estimates.append(estimator.state)
        if variances is not None:
            variances.append(np.diag(estimator.covariance))
    return estimator, np.array(estimates)


def errors_of(estimates, states):
    errors = estimates - states
    errors[:, 2] = wrap(errors[:, 2])
    return errors


# ------------------------------------------------------------------------- convergence


@pytest.mark.parametrize("seed", [3, 11])
def test_estimator_converges_on_a_simulated_run(seed):
    env = FloatingPlatformEnv(task="goal")  # noise on, random uneven floor
    measurements, inputs, fresh, states = drive(env, 25.0, seed)
    assert np.abs(states[:, 3:5]).max() > 0.05, "the run should move the platform"
    variances = []
    _, estimates = run_estimator(env, measurements, inputs, fresh, variances=variances)
    errors = errors_of(estimates, states)[CONVERGED_AFTER:]
    variances = np.array(variances)[CONVERGED_AFTER:]
    rms = np.sqrt((errors**2).mean(axis=0))
    worst = np.abs(errors).max(axis=0)
    # Position: the filter's std is ~0.7 mm (it averages ~1/(3 rad/s * 10 ms) = 30
    # samples); 0.4 of the raw noise std (1.3 mm) leaves room for the slope force it does
    # not model, and no sample may be off by more than one raw std.
    assert rms[0] < 0.4 * POSITION_STD and rms[1] < 0.4 * POSITION_STD, rms
    assert worst[0] < POSITION_STD and worst[1] < POSITION_STD, worst
    # Velocity: no sensor measures it. Filter std ~2 mm/s plus the lag behind the
    # unmodelled slope force (sqrt(2) b / omega = 2.2 mm/s for the default tilt's
    # b = 4.9 mm/s^2 at omega = 3.2 rad/s): 3.5 mm/s rms, 10 mm/s at worst.
    assert rms[3] < 3.5e-3 and rms[4] < 3.5e-3, rms
    assert worst[3] < 10e-3 and worst[4] < 10e-3, worst
    # Yaw: the filter's std is ~0.9 mrad and nothing in the default env torques the body
    # unmodelled: 0.4 of the raw noise std, 1.5 of it at worst (a 4.5 sigma excursion of
    # the filter over 2000 correlated samples).
    assert rms[2] < 0.4 * YAW_STD, rms
    assert worst[2] < 1.5 * YAW_STD, worst
    # Yaw rate: filter std ~4 mrad/s (tuned for thrust errors this env leaves out):
    # 4 mrad/s rms, 12 at worst.
    assert rms[5] < 4e-3, rms
    assert worst[5] < 12e-3, worst
    # Wheel: the model is exact (no friction by default) and the commanded torque known,
    # so the filter averages over many samples: 0.3 of the raw noise std, one at worst.
    assert rms[6] < 0.3 * WHEEL_STD, rms
    assert worst[6] < WHEEL_STD, worst
    # The filter is not overconfident: the mean squared error normalized by its own
    # variance (1 for a perfectly tuned filter) stays below 3 for every component (the
    # unmodelled slope force adds its lag to the velocity errors: up to ~2 on 20 seeds).
    normalized = (errors**2 / variances).mean(axis=0)
    assert np.all(normalized < 3.0), normalized


def test_covariance_reaches_a_steady_state():
    env = FloatingPlatformEnv(task="goal")
    measurements, inputs, fresh, _ = drive(env, 8.0, seed=5)
    estimator, _ = run_estimator(env, measurements, inputs, fresh)
    covariance = estimator.covariance
    std = np.sqrt(np.diag(covariance))
    np.testing.assert_allclose(covariance, covariance.T)
    assert np.all(np.linalg.eigvalsh(covariance) > 0)
    # Every measured quantity ends better known than one measurement.
    assert std[0] < POSITION_STD and std[1] < POSITION_STD and std[2] < YAW_STD
    assert std[6] < WHEEL_STD
    # Analytic steady state of the continuous filter (white acceleration q, measurement
    # density r = R dt): P_pp = sqrt(2) q^(1/4) r^(3/4), P_vv = sqrt(2) q^(3/4) r^(1/4).
    tuning, params = estimator.tuning, env.params
    dt = params.rates.physics_dt_s
    r = params.sensors.pose_position_variance_m2 * dt
    q = tuning.force_noise_density_n2_s / params.body.mass_kg**2
    assert covariance[0, 0] == pytest.approx(math.sqrt(2) * q**0.25 * r**0.75, rel=0.1)
    assert covariance[3, 3] == pytest.approx(math.sqrt(2) * q**0.75 * r**0.25, rel=0.1)


def test_commanded_input_drives_the_prediction_without_lag():
    """Noise off, flat floor: a thruster pulse at yaw 0.5 shows at once in the estimate."""
    env = EstimatedState(FloatingPlatformEnv(task="goal", floor="flat", sensor_noise=False))
    env.reset(seed=0, options={"start_state": [0.0, 0.0, 0.5]})
    push = valve_action(0.0, PUSH["+x"])
    idle = valve_action(0.0, ())
    errors = []
    for k in range(40):
        _, _, _, _, info = env.step(push if k < 10 else idle)
        errors.append(info["estimated_state"][3:6] - info["state"][3:6])
    # One slot of two valves: 20 N * 0.1 s / 221.67 kg = 9 mm/s along the body x axis,
    # which at yaw 0.5 points into both world axes. With the input the prediction is exact
    # but for pymunk's position, which responds to a step's force one step late (it lags
    # eq. 3 by v dt / 2): that leaves 0.4 mm/s. Ignoring u leaves 4.7 mm/s, and u one step
    # late (early) 0.9 (1.3) mm/s.
    final = info["state"]
    assert math.hypot(final[3], final[4]) > 8e-3
    errors = np.array(errors)
    assert np.hypot(errors[:, 0], errors[:, 1]).max() < 0.6e-3
    assert np.abs(errors[:, 2]).max() < 1e-9  # no torque, none estimated


def test_wheel_at_rated_speed_gets_no_motor_torque_in_the_prediction():
    """The motor gives nothing past rated speed: the estimate must not run away with u."""
    env = FloatingPlatformEnv(task="goal")
    rated = env.params.wheel.rated_speed_rad_s
    estimator = StateEstimator(env.params)
    observation, _ = env.reset(seed=6, options={"start_state": [1, 1, 0, 0, 0, 0, rated - 3.0]})
    estimator.reset(observation[:4])
    errors = []
    for _ in range(300):  # full torque for 3 s: rated after 0.3 s, then the motor idles
        observation, _, _, _, info = env.step(valve_action(1.0, ()))
        estimator.step(observation[:4], info["commanded_input"], info["measurement_fresh"])
        errors.append(estimator.state - info["state"])
    errors = np.abs(np.array(errors)[100:])
    assert info["state"][6] == pytest.approx(rated)
    # Fed the full 0.5 N m past rated, the filter would run ahead by (tau / I_w) / 6.7 rad/s
    # = 1.6 rad/s on the wheel and 12 mrad/s in yaw rate; it stays at its noise level.
    assert errors[:, 6].max() < WHEEL_STD
    assert errors[:, 5].max() < 12e-3


# ------------------------------------------------------------------------ yaw crossing


@pytest.mark.parametrize(
    ("direction", "slots", "seconds"),
    [(+1, 4, 4.0), (-1, 4, 4.0), (+1, 20, 8.0)],
    ids=["through+pi", "through-pi", "spinning-twice"],
)
def test_yaw_estimate_is_continuous_through_pi(direction, slots, seconds):
    # The wrapped env and a bare twin run in lockstep (same seed, same actions): the
    # twin shows the raw measurement the wrapper consumed.
    env, twin = EstimatedState(FloatingPlatformEnv(task="goal")), FloatingPlatformEnv(task="goal")
    options = {"start_state": [0.0, 0.0, direction * (math.pi - 0.4)]}
    env.reset(seed=7, options=options)
    twin.reset(seed=7, options=options)
    couple = valve_action(0.0, COUPLE[direction])
    idle = valve_action(0.0, ())
    true_yaw, estimated, observed, measured = [], [], [], []
    for k in range(round(seconds / env.unwrapped.dt)):
        action = couple if k < 10 * slots else idle
        observation, _, _, _, info = env.step(action)
        raw, *_ = twin.step(action)
        true_yaw.append(info["state"][2])
        estimated.append(info["estimated_state"][2])
        observed.append(observation[2])
        measured.append(raw[2])
    true_yaw, estimated = np.array(true_yaw), np.array(estimated)
    observed, measured = np.array(observed), np.array(measured)
    crossings = np.count_nonzero(np.abs(np.diff(measured)) > math.pi)
    assert crossings >= (2 if slots == 20 else 1), "the run should pass through +-pi"
    # The estimate is continuous: per step it moves by thetadot * dt (< 0.02 rad here),
    # never by 2 pi; and it follows the true (unwrapped) yaw without any 2 pi offset.
    assert np.abs(np.diff(estimated)).max() < 0.03
    unwrapped_error = estimated - true_yaw
    assert np.abs(unwrapped_error).max() < 5 * YAW_STD
    assert np.abs(unwrapped_error[100:]).max() < 1.5 * YAW_STD
    # The observation carries the same estimate wrapped to [-pi, pi).
    assert np.all((observed >= -math.pi) & (observed < math.pi))
    assert np.abs(wrap(observed - true_yaw)).max() < 5 * YAW_STD
    # The yaw rate, driven by the known couple, stays right throughout.
    rate_error = info["estimated_state"][5] - info["state"][5]
    assert abs(rate_error) < 5e-3


# ------------------------------------------------------------------------ dropped data


def test_predict_only_over_a_gap_stays_bounded_and_grows_the_covariance():
    env = FloatingPlatformEnv(task="goal")
    measurements, inputs, _, states = drive(env, 12.0, seed=21)
    gap = range(800, 850)  # 0.5 s without a sample
    estimator = StateEstimator(env.params)
    estimator.reset(measurements[0])
    variances = []
    for k in range(1, len(measurements)):
        estimator.step(measurements[k], inputs[k - 1], fresh=k not in gap)
        if k in gap:
            variances.append(np.diag(estimator.covariance))
        if k == gap[-1]:
            error = errors_of(estimator.state[None], states[k][None])[0]
            std = np.sqrt(np.diag(estimator.covariance))
        if k == gap[-1] + 100:
            recovered = np.sqrt(np.diag(estimator.covariance))
    variances = np.array(variances)
    # Without updates the variance of every component grows step after step (for the
    # measured ones too, since the velocities integrate into them).
    assert np.all(np.diff(variances, axis=0) > 0)
    assert np.all(std > np.sqrt(variances[0]))
    # Predict-only error after 0.5 s: the velocity error (~2 mm/s) and the unmodelled
    # slope acceleration (< 10 mm/s^2) integrate to ~2 mm; bound it by 1 cm, and by four
    # of the filter's own standard deviations (it knows how uncertain it became).
    assert np.all(np.abs(error[:3]) < 1e-2), error
    assert np.all(np.abs(error) < 4 * std + 1e-3), (error, std)
    # One second of samples later the covariance is back near its steady state.
    assert np.all(recovered < 1.2 * np.sqrt(variances[0]))


def test_stale_measurement_is_ignored():
    env = FloatingPlatformEnv(task="goal")
    measurements, inputs, fresh, _ = drive(env, 3.0, seed=2)
    estimator, _ = run_estimator(env, measurements, inputs, fresh)
    predicted = copy.deepcopy(estimator)
    predicted.predict(inputs[-1])
    estimator.step([9.0, 9.0, 3.0, 0.0], inputs[-1], fresh=False)  # wrong, but stale
    np.testing.assert_array_equal(estimator.state, predicted.state)
    np.testing.assert_array_equal(estimator.covariance, predicted.covariance)
    estimator.step(None, inputs[-1], fresh=False)  # no sample at all
    estimator.step([9.0, 9.0, 3.0, 0.0], inputs[-1], fresh=True)
    assert estimator.state[0] > predicted.state[0] + 0.01  # a fresh one is used


def test_wrapper_with_sensor_dropouts():
    env = EstimatedState(FloatingPlatformEnv(task="goal", sensor_dropout=0.3))
    env.reset(seed=4, options={"start_state": [0.5, -1.0, 1.0]})
    errors, stale = [], 0
    for k in range(1500):
        valves = PUSH["+y"] if k % 400 < 10 else PUSH["-y"] if 200 <= k % 400 < 210 else ()
        _, _, _, _, info = env.step(valve_action(0.1 * math.sin(k / 50), valves))
        stale += not info["measurement_fresh"]
        errors.append(errors_of(info["estimated_state"][None], info["state"][None])[0])
    errors = np.array(errors)[CONVERGED_AFTER:]
    assert 300 < stale < 600  # ~30 % of 1500 samples were dropped
    # With 70 % of the samples the filter still averages well below the raw noise, and
    # the velocity stays within a few mm/s (the predictions bridge the gaps).
    rms = np.sqrt((errors**2).mean(axis=0))
    assert rms[0] < 0.6 * POSITION_STD and rms[1] < 0.6 * POSITION_STD, rms
    assert rms[2] < 0.6 * YAW_STD, rms
    assert rms[3] < 5e-3 and rms[4] < 5e-3 and rms[5] < 6e-3, rms


def test_wrapper_predicts_only_on_dropped_samples():
    """Noise off, coasting at constant velocity, half the samples dropped (repeated)."""
    env = FloatingPlatformEnv(task="goal", floor="flat", sensor_noise=False, sensor_dropout=0.5)
    moving_start = EstimatorTuning(initial_speed_std_m_s=0.2, initial_yaw_rate_std_rad_s=0.5)
    env = EstimatedState(env, moving_start)
    env.reset(seed=3, options={"start_state": [0.0, 0.0, 0.3, 0.1, -0.05, 0.2, 27.2]})
    errors, stale = [], 0
    for _ in range(500):
        _, _, _, _, info = env.step(valve_action(0.0, ()))
        stale += not info["measurement_fresh"]
        errors.append(info["estimated_state"] - info["state"])
    assert stale > 100
    # Exact samples and an exact coasting model: after 3 s (nine filter time constants)
    # the estimate is exact to 1e-5. Taking a repeated sample as fresh would pull it back
    # by v dt = 1 mm and leave errors of millimetres and mm/s.
    assert np.abs(np.array(errors)[300:]).max() < 1e-5


# --------------------------------------------------------------------------- wrapper

KNOWN_CHECKER_WARNINGS = ("is different from the unwrapped version",)  # meant for bare envs


@pytest.mark.parametrize("imu", [False, True])
def test_wrapper_reports_the_estimates_covariance_which_grows_through_an_outage(imu):
    """``info["estimated_covariance"]`` is the filter's (7, 7), symmetric, and its position
    variance grows through a 2 s outage of the poses (both filters: the paper's, and the
    inertial one on the IMU's file)."""
    outage = {"sensors.pose": {"rate_hz": 100.0, "outages": [{"start_s": 0.5, "duration_s": 2.0}]}}
    platform = load_platform(PLATFORMS_DIR / ("reacsa_imu.toml" if imu else "reacsa.toml"), outage)
    env = EstimatedState(FloatingPlatformEnv(platform=platform, observe_sensors=imu))
    _, info = env.reset(seed=1, options={"start_state": (0.2, 0.1, 0.0)})
    variances = []
    for _ in range(250):
        _, _, _, _, info = env.step(valve_action(0.0, ()))
        covariance = info["estimated_covariance"]
        assert covariance.shape == (7, 7) and np.allclose(covariance, covariance.T)
        assert np.array_equal(covariance, env.estimator.covariance)
        variances.append(covariance[0, 0])
    assert variances[240] > 10 * variances[40]  # late in the outage against before it


def test_wrapper_passes_gymnasium_and_sb3_env_checkers():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(EstimatedState(FloatingPlatformEnv()), skip_render_check=True)
        sb3_check_env(EstimatedState(FloatingPlatformEnv()), warn=True)
    # The checkers' own warnings (not another test's background threads, e.g. a closing log).
    checkers = [w for w in caught if "gymnasium" in w.filename or "stable_baselines3" in w.filename]
    unexpected = [
        str(w.message)
        for w in checkers
        if not any(known in str(w.message) for known in KNOWN_CHECKER_WARNINGS)
    ]
    assert not unexpected


def test_wrapper_observation_layout():
    inner = FloatingPlatformEnv(task="goal")
    env = EstimatedState(FloatingPlatformEnv(task="goal"))
    assert env.observation_space.shape == (14,)
    assert env.observation_space.dtype == np.float64
    assert env.action_space == inner.action_space
    options = {"start_state": [1.0, 2.0, -2.0], "goal_state": [0.5, 0.2, 3.0]}
    raw, _ = inner.reset(seed=9, options=options)
    observation, info = env.reset(seed=9, options=options)
    rng = np.random.default_rng(0)
    for _ in range(300):
        assert env.observation_space.contains(observation)
        np.testing.assert_array_equal(observation[7:], raw[4:])  # the reference, unchanged
        assert observation[2] == pytest.approx(wrap(info["estimated_state"][2]))
        np.testing.assert_array_equal(
            np.delete(observation[:7], 2), np.delete(info["estimated_state"], 2)
        )
        action = env.action_space.sample() if rng.random() < 0.5 else valve_action(0.0, ())
        raw, raw_reward, *_ = inner.step(action)
        observation, reward, *_, info = env.step(action)
        assert reward == raw_reward
    assert np.abs(observation[:2] - info["state"][:2]).max() < 2 * POSITION_STD


def test_wrapper_under_gym_make():
    env = EstimatedState(gym.make("FloatingPlatform-v0"))
    observation, _ = env.reset(seed=1)
    assert observation.shape == (14,)
    observation, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(observation)


def test_wrapper_rejects_another_observation_layout():
    env = gym.wrappers.FlattenObservation(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="observation"):
        EstimatedState(env)


# ------------------------------------------------------------------------- bad input


@pytest.fixture
def running_estimator():
    env = FloatingPlatformEnv(task="goal")
    measurements, inputs, fresh, _ = drive(env, 1.0, seed=8)
    estimator, _ = run_estimator(env, measurements, inputs, fresh)
    return estimator, measurements[-1], inputs[-1]


@pytest.mark.parametrize(
    ("measurement", "message"),
    [
        ([0.1, 0.2, math.nan, 27.0], r"measurement\[2\] \(theta\) is nan"),
        ([0.1, math.inf, 0.3, 27.0], r"measurement\[1\] \(y\) is inf"),
        (np.array([0.1, 0.2, 0.3, math.nan]), r"measurement\[3\] \(omega_rw\)"),
        ([0.1, 0.2, 0.3], r"shape \(4,\), got shape \(3,\)"),
        (np.zeros((4, 1)), r"shape \(4,\), got shape \(4, 1\)"),
        (np.zeros(5), r"shape \(4,\), got shape \(5,\)"),
        (None, "measurement is None"),
        ("abcd", "measurement must be 4 numbers"),
    ],
)
def test_bad_measurement_raises_and_leaves_the_filter_unchanged(
    running_estimator, measurement, message
):
    estimator, _, u = running_estimator
    state, covariance = estimator.state, estimator.covariance
    with pytest.raises(ValueError, match=message):
        estimator.update(measurement)
    with pytest.raises(ValueError, match=message):
        estimator.step(measurement, u, fresh=True)  # must not predict before it fails
    with pytest.raises(ValueError, match=message):
        estimator.reset(measurement)
    np.testing.assert_array_equal(estimator.state, state)
    np.testing.assert_array_equal(estimator.covariance, covariance)


@pytest.mark.parametrize(
    ("u", "dt", "message"),
    [
        ([0.0, 10.0, math.nan, 0, 0, 0, 0, 0, 0], None, r"input u\[2\] is nan"),
        (np.zeros(8), None, r"input u must have shape \(9,\), got shape \(8,\)"),
        (np.zeros(9), 0.0, "dt must be finite and > 0"),
        (np.zeros(9), math.nan, "dt must be finite and > 0"),
        (np.zeros(9), "0.01", "dt must be a number"),
    ],
)
def test_bad_input_or_dt_raises_and_leaves_the_filter_unchanged(running_estimator, u, dt, message):
    estimator, measurement, _ = running_estimator
    state, covariance = estimator.state, estimator.covariance
    with pytest.raises(ValueError, match=message):
        estimator.predict(u, dt)
    with pytest.raises(ValueError, match=message):
        estimator.step(measurement, u, fresh=True, dt=dt)
    np.testing.assert_array_equal(estimator.state, state)
    np.testing.assert_array_equal(estimator.covariance, covariance)


@pytest.mark.parametrize("estimator_class", [StateEstimator, DisturbanceEstimator])
def test_a_reset_may_start_moving_and_bad_rates_leave_the_filter_unchanged(
    running_estimator, estimator_class
):
    """Started at known rates (a docked stack's first estimate), the estimate holds them
    with the prior's spread; NaN or a wrong length is refused before anything changes."""
    _, measurement, _ = running_estimator
    estimator = estimator_class(FloatingPlatformEnv().params)
    estimator.reset(measurement, rates=(0.03, -0.02, 0.01))
    np.testing.assert_array_equal(estimator.state[3:6], [0.03, -0.02, 0.01])
    state, covariance = estimator.state, estimator.covariance
    for rates, message in (((0.0, math.nan, 0.0), "rates must be finite"), ((0.0,), "rates")):
        with pytest.raises(ValueError, match=message):
            estimator.reset(measurement, rates=rates)
    np.testing.assert_array_equal(estimator.state, state)
    np.testing.assert_array_equal(estimator.covariance, covariance)


def test_estimator_needs_a_reset_first():
    estimator = StateEstimator(FloatingPlatformEnv().params)
    with pytest.raises(RuntimeError, match="reset"):
        estimator.predict(np.zeros(9))
    with pytest.raises(RuntimeError, match="reset"):
        _ = estimator.state


def test_bad_tuning_is_rejected():
    with pytest.raises(ValueError, match="force_noise_density_n2_s"):
        EstimatorTuning(force_noise_density_n2_s=-1.0)
    with pytest.raises(ValueError, match="initial_speed_std_m_s"):
        EstimatorTuning(initial_speed_std_m_s=math.nan)
