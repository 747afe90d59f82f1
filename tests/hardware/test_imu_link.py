"""The IMU over the link: the emulator (a second process, zenoh on loopback) emulating the
platform file with an IMU publishes ``sensor_msgs/msg/Imu``; the hardware env observes it
with ``observe_sensors=True`` and the reference stack's inertial loop flies on it; a bad
IMU sample ends the episode with a fault naming it; the MCAP log, the flight log and the
replay read the IMU back."""

import math
import threading
import time
from dataclasses import replace

import numpy as np
import pytest
from link_support import SHARED_MACHINE_TIMING, START

from baselines.planning.planner import PlannerSettings
from baselines.policies.reference import ReferencePolicy
from ff_gym.params import PLATFORMS_DIR, ParameterError, load_platform
from ff_gym.sysid.replay import replay
from hardware.emulator import emulator_process, free_port
from hardware.env import HardwareFloatingPlatformEnv, SafetyStopError
from hardware.link import messages
from hardware.link.config import load_link_config
from hardware.logs.flight_log import read_flight_log
from hardware.logs.mcap_log import read_messages

IMU_FILE = PLATFORMS_DIR / "reacsa_imu.toml"
OUTAGE = (2.0, 0.8)  # s after the emulator starts, s: no pose; the IMU and the wheel go on
POSE_RATE_HZ = 50.0  # the emulator's --pose-rate-hz: the file's 20 Hz replaced
IDLE = np.array([0.0] + [-1.0] * 8, dtype=np.float32)
SENSORS = 7  # the observe_sensors entries with an IMU: fresh, age, gyro, age, fx, fy, age


@pytest.fixture(scope="module")
def imu_emulator():
    port = free_port()
    with emulator_process(port, START, platform=IMU_FILE, pose_rate_hz=POSE_RATE_HZ) as process:
        yield port, process


def test_the_reference_stack_flies_on_the_imu_over_the_link_and_the_log_keeps_it(
    imu_emulator, tmp_path
):
    params = load_platform(IMU_FILE)
    dt = params.rates.physics_dt_s
    log = tmp_path / "imu.mcap"
    env = HardwareFloatingPlatformEnv(
        platform=IMU_FILE,
        observe_sensors=True,
        connect_port=imu_emulator[0],
        link_overrides=SHARED_MACHINE_TIMING,
        log_path=log,
    )
    try:
        observation, _ = env.reset(options={"start_state": START, "goal_state": (0.0, 0.0, 0.3)})
        # A coarse plan (20 knots, not the paper's 100) builds in a fraction of the time;
        # the stack's inertial loop, follower and modulation are the same.
        policy = ReferencePolicy(env, planner_settings=PlannerSettings(knots=20))
        assert type(policy._loop).__name__ == "InertialLoop"
        policy.reset(observation)
        sensors, yaws = [], []
        for _ in range(200):
            observation, _, terminated, truncated, info = env.step(policy(observation))
            assert env.observation_space.contains(observation)
            sensors.append(observation[-SENSORS:])
            yaws.append(observation[2])
            assert not (terminated or truncated), info["safety_stop"]
    finally:
        env.close()
    sensors = np.array(sensors)
    fresh, pose_age, gyro, gyro_age, fx, fy, accel_age = sensors.T
    # The emulator follows its pose schedule: a pose every other step at 50 Hz (2% lost;
    # the two loops' jitter moves an arrival to the next step now and then).
    assert 0.4 < fresh.mean() < 0.6
    latency = params.sensors.pose.latency_s
    after = np.arange(len(fresh)) >= round(latency / dt)  # an age is at most the episode's
    assert np.allclose(pose_age[after & (fresh == 1.0)], latency)  # the file's latency
    # An IMU sample every step (100 Hz), aged 0 (its latency), the gyro and accelerometer
    # in one message.
    assert np.all(gyro_age == 0.0) and np.all(accel_age == 0.0)
    # Two unsynchronized 100 Hz loops: with their phases close, a sample often comes just
    # after its step (held: the previous one again), but most come in time.
    assert info["link"]["imu"]["accepted"] >= 150 and info["link"]["imu"]["held"] < 100
    # The gyro measures the yaw rate the poses show, within its noise, bias and scale
    # error over 2 s (the stack turns the platform toward the goal's 0.3 rad).
    pose_rate = (yaws[-1] - yaws[0]) / ((len(yaws) - 1) * dt)
    assert pose_rate > 0.02
    assert abs(gyro[1:].mean() - pose_rate) < 0.01 + 0.01 * abs(pose_rate)
    assert np.all(np.abs(np.concatenate([fx, fy])) < 1.0)  # m/s^2: gentle thrusts
    # The log keeps every IMU sample the env took, and the flight log reads them back.
    topics = load_link_config().topics
    codec = messages.default_codec()
    logged = [
        messages.imu_reading(codec.decode(m.typename, m.data))
        for m in read_messages(log)
        if m.topic == topics.imu
    ]
    assert {g for g, *_ in logged} >= set(gyro.tolist())
    record = read_flight_log(log, params, topics)
    samples = record.imu[np.isfinite(record.imu[:, 0])]
    assert len(samples) >= 150
    assert {tuple(s) for s in samples.tolist()} <= set(logged)
    # The replay holds the logged gyro against the model's yaw rate, to within the gyro's
    # turn-on bias bound and noise plus its scale error on the rates flown.
    gyro_fit = replay(record, params).summary()["residuals"]["gyro_rad_s"]
    bias = params.sensors.imu.gyro.turn_on_bias_bound_rad_s
    assert 0 < gyro_fit["rms"] < bias + 3 * gyro_fit["noise_rms"] + 0.01 * abs(pose_rate)


def _feeder(link, stop, mode, gyro_range):
    """Publish IMU samples of a platform at rest at 100 Hz, stamped now, until `stop`;
    ``mode["bad"]`` ("non_finite", "old_stamp" or "saturated": the gyro at `gyro_range`)
    makes the next sample bad once; ``mode["gyro"]`` (rad/s) is every sample's gyro."""
    topic = load_link_config().topics.imu
    publisher = link.publisher(topic, messages.IMU_TYPE, reliable=True)
    codec = link.codec
    while not stop.is_set():
        stamp = time.time_ns()
        bad = mode.pop("bad", None)
        gyro = gyro_range if bad == "saturated" else mode.get("gyro", 0.0)
        sample = messages.imu(gyro, (0.0, 0.0), stamp)
        if bad == "non_finite":
            sample.angular_velocity.z = math.nan
        elif bad == "old_stamp":
            sample.header.stamp = messages.ns_to_stamp(stamp - 10**8)  # 0.1 s back
        publisher.publish_bytes(codec.encode(messages.IMU_TYPE, sample))
        time.sleep(0.01)


def _steps_to_fault(env, steps=60):
    for _ in range(steps):
        *_, terminated, _, info = env.step(IDLE)
        if terminated:
            return info["safety_stop"]
    return None


def test_a_bad_or_late_imu_sample_ends_the_episode_with_a_fault_naming_it(emulator, observer):
    """The shipped REACSA's emulator publishes no IMU: the test's own publisher is the
    IMU of a platform file that has one, here at 50 Hz (a sample every other step)."""
    rates = {f"sensors.imu.{c}.rate_hz": 50.0 for c in ("gyro", "accelerometer")}
    env = HardwareFloatingPlatformEnv(
        platform=IMU_FILE,
        platform_overrides=rates,
        observe_sensors=True,
        connect_port=emulator[0],
        link_overrides=SHARED_MACHINE_TIMING,
        data_timeout_s=0.5,  # the first reset waits for an IMU that is not there yet
    )
    stop, mode = threading.Event(), {}
    try:
        with pytest.raises(SafetyStopError, match="nothing received on \\['/ff_gym/imu'\\]"):
            env.reset()
        gyro_range = env.unwrapped.params.sensors.imu.gyro.range_rad_s
        feeder = threading.Thread(
            target=_feeder, args=(observer, stop, mode, gyro_range), daemon=True
        )
        feeder.start()
        # The readout is on the env's step grid: a sample at every other step, aged 0 there
        # and one step between; a pose (every step here) captured at a sample's step.
        env.reset()
        entries = []
        for _ in range(10):
            observation, _, terminated, _, info = env.step(IDLE)
            assert not terminated, info["safety_stop"]
            entries.append(observation[-SENSORS:])
        entries = np.array(entries)
        steps = np.arange(1, 11)
        assert np.allclose(entries[:, 3], np.where(steps % 2, 0.01, 0.0))
        assert np.all(np.round(steps - entries[:, 1] / 0.01) % 2 == 0)
        for bad, reason in (
            ("non_finite", f"imu_non_finite: {messages.IMU_TYPE}: angular_velocity.z is nan"),
            ("old_stamp", "imu_stamp: a sample is stamped no later than the one before it"),
            ("saturated", f"imu_range: the gyro reads {gyro_range:.3f} rad/s, at its range"),
        ):
            env.reset()
            mode["bad"] = bad
            fault = _steps_to_fault(env)
            assert fault is not None and fault.startswith(reason), fault
        # A gyro that reads beyond its turn-on bias bound and noise at rest: reset refuses.
        bound = env.unwrapped.plant.imu_rest_bound()
        mode["gyro"] = 2.0 * bound
        time.sleep(0.05)  # the newest sample reads it
        with pytest.raises(SafetyStopError, match=f"imu_bias: the gyro reads {2 * bound:.4f}"):
            env.reset()
        mode["gyro"] = 0.5 * bound
        time.sleep(0.05)
        env.reset()
        stop.set()  # the IMU falls silent while the poses go on
        fault = _steps_to_fault(env)
        assert fault is not None and fault.startswith("stale_imu: the newest IMU sample is"), fault
    finally:
        stop.set()
        env.close()


def test_a_pose_gap_is_flown_on_the_imu_and_ends_the_episode_on_its_schedule_without():
    """Two envs on one emulator of the file's 20 Hz pose, stepped in turn through an
    outage: the one with the IMU flies through it, its pose's age in ``info``; the one
    whose file has no IMU (the same pose schedule) flies on the 20 Hz poses past
    ``max_measurement_age_s`` and ends in the outage, on the bound its schedule adds. The
    age bound is 0.5 s here, under the outage's 0.8 s: two envs stepped in one process on a
    shared machine have stalled for ~0.3 s at the emulator's start, past 0.25 s."""
    timing = {**SHARED_MACHINE_TIMING, "safety.max_measurement_age_s": 0.5}
    params = load_platform(IMU_FILE)
    pose_only = replace(params, sensors=replace(params.sensors, imu=None))
    safety = load_link_config(overrides=timing).safety
    schedule = params.sensors.pose
    stale_s = 1.0 / schedule.rate_hz + schedule.latency_s + safety.max_measurement_age_s
    port = free_port()
    with emulator_process(port, START, platform=IMU_FILE, pose_outages=[OUTAGE]):
        started = time.monotonic()
        envs = {
            name: HardwareFloatingPlatformEnv(
                platform=platform,
                observe_sensors=True,
                connect_port=port,
                link_overrides=timing,
            )
            for name, platform in (("imu", params), ("pose only", pose_only))
        }
        ages = {name: [] for name in envs}  # (s since the emulator started, info's age s)
        sensed_age, faults, infos = [], {}, {}
        try:
            for env in envs.values():
                env.reset()
            assert time.monotonic() - started < OUTAGE[0], "the resets took the outage's start"
            gap_seen = back = False
            while not back and time.monotonic() - started < sum(OUTAGE) + 2.0:
                for name, env in envs.items():
                    if name in faults:
                        continue
                    observation, _, terminated, _, info = env.step(IDLE)
                    age = info["loop"]["measurement_age_s"]
                    ages[name].append((time.monotonic() - started, age))
                    infos[name] = info
                    if name == "imu":
                        sensed_age.append(observation[-SENSORS + 1])  # the pose's age entry
                        gap_seen |= age > OUTAGE[1] - 0.2
                        back = gap_seen and age < stale_s  # the poses came back
                    if terminated:
                        faults[name] = (time.monotonic() - started, info["safety_stop"])
        finally:
            for env in envs.values():
                env.close()
    # With the IMU: no fault; the pose's age, in info and in the sensor entries, grew over
    # the outage well past the schedule's bound, and the poses came back.
    assert "imu" not in faults, faults["imu"]
    imu_ages = np.array(ages["imu"])
    assert infos["imu"]["loop"]["measurement_age_bound_s"] == safety.max_pose_gap_s
    assert back and max(sensed_age) > OUTAGE[1] - 0.2
    assert imu_ages[:, 1].max() < safety.max_pose_gap_s
    # Without it: the 20 Hz poses flew past max_measurement_age_s alone, the outage ended it.
    assert "pose only" in faults, "no fault without the IMU through the outage"
    when, fault = faults["pose only"]
    assert OUTAGE[0] < when < sum(OUTAGE), (when, fault)
    assert fault.startswith("stale_measurement: "), fault  # the newest pose, or one acted on
    assert f"(bound {stale_s * 1000:.0f} ms: the pose's interval and latency" in fault
    before = np.array(ages["pose only"][:-1])[:, 1]
    assert safety.max_measurement_age_s < before.max() <= stale_s


def test_a_pose_gap_bound_shorter_than_the_pose_schedule_is_refused_before_connecting():
    """0.1 s is below the file's 20 Hz interval, 30 ms latency and the 50 ms age: every
    pose would be a gap. Refused in one line before any session opens (no router here)."""
    with pytest.raises(ParameterError, match=r"^safety.max_pose_gap_s: 0.1 s is shorter"):
        HardwareFloatingPlatformEnv(
            platform=IMU_FILE, link_overrides={"safety.max_pose_gap_s": 0.1}, connect_port=9
        )
