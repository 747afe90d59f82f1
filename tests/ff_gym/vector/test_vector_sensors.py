"""The batched simulator's pose schedule and IMU held against the pymunk env's.

Noise off, both sims run `reacsa_imu.toml` (its schedule made denser so that a few
seconds cross an outage and an occlusion zone, its IMU channels at rates and latencies
that differ from the physics') under the same scripted valves, wheel torques and push,
and every ``observe_sensors`` entry is compared step by step: the pose's deliveries and
ages exactly, the samples to rounding (the physics differ in the last bits, see
test_vector.py). Noise on, the statistics: the dropout share, the white noise's standard
deviation, the per-episode draws within their bounds; a seed reproducing a run bit for
bit; platforms that reset at other times keeping their own schedules.
"""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from vector_support import random_inputs

import ff_gym  # noqa: F401  (registers the envs)
from ff_gym.disturbances import ImpulseDisturbance
from ff_gym.params import PLATFORMS_DIR, load_platform
from ff_gym.vector import FloatingPlatformVectorEnv
from ff_gym.vector.learning import LearningVectorEnv

IMU_FILE = PLATFORMS_DIR / "reacsa_imu.toml"
PLATFORM = load_platform(IMU_FILE)
DT = PLATFORM.rates.physics_dt_s
SLOT = PLATFORM.rates.steps_per_valve_slot
BOUND = 1e-11
FRESH, AGE, GYRO, GYRO_AGE, ACCELEROMETER, ACCELEROMETER_AGE = 11, 12, 13, 14, 15, 17
SCHEDULE = {  # no dropouts (their draws differ between the sims), an outage, a zone
    "sensors.pose.dropout_probability": 0.0,
    "sensors.pose.outages": [{"start_s": 0.5, "duration_s": 0.4}],
    "sensors.pose.occlusion_zones": [{"min_m": [-0.5, -0.5], "max_m": [0.5, 0.5]}],
    "sensors.imu.gyro.rate_hz": 50.0,
    "sensors.imu.gyro.latency_s": 0.02,
    "sensors.imu.accelerometer.rate_hz": 25.0,
    "sensors.imu.accelerometer.latency_s": 0.0,  # the channel without a delivery line
}
# The first crosses the zone (0.3 m/s along x: inside from 1.7 s to 5 s); the second
# stays out of it; the third starts spinning.
STARTS = [
    (-1.0, 0.0, 0.2, 0.3, 0.0, 0.0, 27.2),
    (-0.8, 2.0, -2.5, 0.0, 0.0, 0.0, 27.2),
    (1.2, -1.5, 3.0, 0.0, 0.0, 0.4, 27.2),
]
PUSH = ImpulseDisturbance(force_n=(60.0, -40.0), torque_nm=8.0, start_s=1.0, duration_s=0.3)


def env_kwargs(noise: bool, **overrides) -> dict:
    return {
        "platform": IMU_FILE,
        "platform_overrides": {**SCHEDULE, **overrides},
        "observe_sensors": True,
        "sensor_noise": noise,
        "floor": "random",
        "max_episode_s": 100.0,
        "disturbances": [PUSH],
    }


def pymunk_run(kwargs: dict, start: tuple, actions: np.ndarray) -> np.ndarray:
    """Observations (1 + steps, 18) of the pymunk env from its reset through `actions`."""
    env = gym.make("FloatingPlatform-v0", **kwargs)
    observations = [env.reset(seed=0, options={"start_state": start})[0]]
    for action in actions:
        observation, _, terminated, truncated, _ = env.step(action)
        assert not (terminated or truncated)
        observations.append(observation)
    env.close()
    return np.array(observations)


def assert_same_sensors(pymunk: np.ndarray, batched: np.ndarray) -> None:
    """Deliveries and ages exactly, the measurement and samples to rounding, step by step."""
    for k, (mine, theirs) in enumerate(zip(batched, pymunk)):
        assert mine[FRESH] == theirs[FRESH], k
        assert mine[[AGE, GYRO_AGE, ACCELEROMETER_AGE]] == pytest.approx(
            theirs[[AGE, GYRO_AGE, ACCELEROMETER_AGE]], abs=1e-12
        ), k
        assert np.max(np.abs(mine[:4] - theirs[:4])) < BOUND, k
        samples = [GYRO, ACCELEROMETER, ACCELEROMETER + 1]
        assert np.max(np.abs(mine[samples] - theirs[samples])) < 1e-9, k


def test_with_noise_off_every_sensor_entry_is_the_pymunk_envs_sample_for_sample():
    """Three platforms, 6 s of scripted valves and torques and a push; the third platform
    resets again at step 213 (mid-capture, mid-sample) and is then held against a pymunk
    env started there: each keeps its own schedule from its own reset."""
    steps, again = 600, 213
    kwargs = env_kwargs(noise=False)
    actions = random_inputs(0, steps, len(STARTS), SLOT)
    vector = FloatingPlatformVectorEnv(num_envs=len(STARTS), **kwargs)
    batched = [vector.reset(seed=0, options={"start_state": STARTS})[0]]
    for k in range(steps):
        observation, _, terminated, truncated, _ = vector.step(actions[k])
        assert not (terminated.any() or truncated.any())
        if k + 1 == again:
            mask = np.array([False, False, True])
            observation = vector.reset(options={"reset_mask": mask, "start_state": STARTS[2]})[0]
        batched.append(observation)
    batched = np.array(batched)
    for env in range(2):
        assert_same_sensors(pymunk_run(kwargs, STARTS[env], actions[:, env]), batched[:, env])
    third = batched[:, 2]
    before = pymunk_run(kwargs, STARTS[2], actions[:again, 2])
    assert_same_sensors(before[:again], third[:again])  # row `again`: the new episode's
    assert_same_sensors(pymunk_run(kwargs, STARTS[2], actions[again:, 2]), third[again:])
    # What the runs went through: the zone hid the first one's pose for seconds, the
    # outage everyone's; the samples moved.
    fresh = batched[:, :, FRESH]
    assert fresh[:, 1].sum() == pytest.approx((steps - 40) / 5, abs=1)  # 20 Hz, the outage
    assert fresh[:, 0].sum() < fresh[:, 1].sum() - 20
    assert batched[:, 0, AGE].max() > 1.0
    assert np.ptp(batched[:, :, GYRO]) > 0.1 and np.ptp(batched[:, :, ACCELEROMETER]) > 0.1


def test_with_noise_on_the_draws_and_the_noise_have_their_statistics():
    """32 platforms at rest on a flat floor, noise on, the file's IMU at 100 Hz and the
    pose's dropouts: the delivered share, the pose noise's and each channel's white
    noise's standard deviation (N sqrt(rate)), and the per-episode draws within their
    bounds, spread over them."""
    count, steps = 32, 500
    kwargs = env_kwargs(noise=True) | {"floor": "flat", "disturbances": []}
    kwargs["platform_overrides"] = {
        "sensors.pose.dropout_probability": 0.2,
        "sensors.pose.occlusion_zones": [],
    }
    vector = FloatingPlatformVectorEnv(num_envs=count, **kwargs)
    vector.reset(seed=1, options={"start_state": (1.0, -1.0, 0.5)})  # off the goal
    rest = np.zeros((count, 9), dtype=np.float32)
    rest[:, 1:] = -1.0
    observations, states = [], []
    for _ in range(steps):
        observation, *_, info = vector.step(rest)
        observations.append(observation)
        states.append(info["state"])
    observations, states = np.array(observations), np.array(states)
    fresh = observations[:, :, FRESH] == 1.0
    assert fresh.sum() / (count * steps / 5) == pytest.approx(0.8, abs=0.03)  # 3200 captures
    errors = observations[:, :, 0][fresh] - states[:, :, 0][fresh]  # at rest: no motion
    assert errors.std() == pytest.approx(PLATFORM.sensors.pose_position_variance_m2**0.5, rel=0.1)
    imu = vector.simulation.imu
    for channel, column in ((imu.gyro, GYRO), (imu.accelerometer, ACCELEROMETER)):
        params, constants = channel.params, channel.constants
        samples = observations[:, :, column]
        white = (samples - samples.mean(axis=0)).std()  # less each episode's constant bias
        assert white == pytest.approx(params.figures.noise_density * params.rate_hz**0.5, rel=0.05)
        for drawn, bound in (
            (channel.turn_on_bias, constants.bias_bound),
            (channel.scale_factor_error, params.scale_factor_bound),
            (channel.misalignment_rad, params.misalignment_bound_rad),
        ):
            assert np.abs(drawn).max() <= bound
            assert np.abs(drawn).max() > 0.8 * bound  # uniform over the bound
            assert drawn.std() == pytest.approx(bound / 3**0.5, rel=0.3)


def test_a_seed_reproduces_every_sensor_entry_bit_for_bit():
    """Noise and dropouts on, platforms reset at different steps: two runs, one seed."""
    count, steps = 6, 300
    actions = random_inputs(4, steps, count, SLOT)
    kwargs = env_kwargs(noise=True, **{"sensors.pose.dropout_probability": 0.1})
    runs = []
    for _ in range(2):
        vector = FloatingPlatformVectorEnv(num_envs=count, **kwargs)
        observations = [vector.reset(seed=9, options={"start_state": STARTS[1]})[0]]
        for k in range(steps):
            observations.append(vector.step(actions[k])[0])
            if k % 97 == 40:
                mask = np.arange(count) == k % count
                observations.append(vector.reset(options={"reset_mask": mask})[0])
        runs.append(np.array(observations))
    assert data_equivalence(runs[0], runs[1], exact=True)
    assert np.ptp(runs[0][:, :, GYRO]) > 0.0


def test_without_the_tables_observe_sensors_appends_to_the_same_run():
    """The default file, latency and dropouts on: the first 11 entries are bit for bit
    those without the option; the pose's age counts the steps since its last delivery
    plus the latency."""
    count, steps = 4, 200
    kwargs = {"sensor_dropout": 0.3, "sensor_latency_s": 0.02, "floor": "flat"}
    actions = random_inputs(5, steps, count, SLOT)
    runs = []
    for observe in (False, True):
        vector = FloatingPlatformVectorEnv(num_envs=count, observe_sensors=observe, **kwargs)
        observations = [vector.reset(seed=2)[0]]
        observations += [vector.step(action)[0] for action in actions]
        runs.append(np.array(observations))
    plain, observed = runs
    assert observed.shape == (steps + 1, count, 13)
    assert data_equivalence(plain, observed[:, :, :11], exact=True)
    since = np.zeros(count)
    for k, row in enumerate(observed):
        since = np.where(row[:, FRESH] == 1.0, 0, since + 1)
        assert row[:, AGE] == pytest.approx(np.minimum(since + 2, k) * DT, abs=1e-12), k
    assert 0.6 < observed[1:, :, FRESH].mean() < 0.8


def test_the_learning_stack_runs_on_the_schedule_without_an_imu():
    """`LearningVectorEnv` on the IMU file's pose schedule without its IMU: the paper's
    estimator corrects on the scheduled poses (the file with its IMU: `test_vector_inertial`)."""
    params = dataclasses.replace(PLATFORM, sensors=dataclasses.replace(PLATFORM.sensors, imu=None))
    envs = LearningVectorEnv(num_envs=2, platform=params)
    envs.reset(seed=0)
    for _ in range(20):
        observation, *_ = envs.step(np.zeros((2, 9), dtype=np.float32))
    assert np.all(np.isfinite(observation))
