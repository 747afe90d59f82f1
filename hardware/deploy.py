"""``ff-gym deploy``: run any policy on the hardware env, against the emulator or the lab.

`run_deploy` runs one `DeploySpec`. Its ``target`` ``"emulator"`` starts `hardware.emulator`
in a second process on a free loopback port and connects to it (in a secured rehearsal,
each role on its own identity: `hardware.rehearsal`); any other target is the lab's
link TOML. Its ``policy`` is anything `baselines.policies.load_policy` resolves
(``reference``, ``reference:mpc``, a shipped agent's name such as ``ppo-goal``, an agent
directory), loaded with everything it runs behind; this module, `hardware.excite` and
`hardware.logs.sysid` are where ``hardware`` imports ``baselines``.

A pre-run checklist is printed first, then a progress line at least every
`PROGRESS_EVERY_S` seconds. The episode ends by the task (success), a safety stop, the time
limit (``max_seconds``, default the task's), an error, or SIGINT / SIGTERM: the valves
close at once, the episode ends at the next step (before the first step, the run stops
where it is). In every case ``out`` receives ``summary.json`` (``end_reason``; the
metrics of `baselines.evaluation.episode.EpisodeLog.summary` once an episode ran; ``signal``,
``safety_stop`` or ``error`` when one ended it; ``docking`` on a docking task: its
``info["docking"]``, the capture and what failed; ``certificate_warnings``: the link's
certificates that expire within ``expiry_warning_days``; ``identities``: in a secured
rehearsal, each role's certificate common name); once the platform is connected also the
complete MCAP log, and once the policy is loaded ``trace.npz`` (each step's observation
and action). Exit status: 0 when the episode ended by success or its time limit, 128 +
the signal's number after a signal (130 for Ctrl-C, 143 for SIGTERM), 1 otherwise (a
safety stop, leaving the floor, an error), each but 0 with one line on stderr
(`exit_line`).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.evaluation.episode import run_episode
from baselines.evaluation.results import write_summary
from baselines.policies import load_policy
from baselines.policies.reference import PAPER_STACK, StackConfig
from ff_gym.arguments import FloorOptions
from ff_gym.files import written_whole
from ff_gym.params import PlatformParams
from ff_gym.scene import BodyState
from hardware.emulator import FLAT_FLOOR, SCENE_TASKS, Pose, emulator_process, free_port
from hardware.env import HardwareFloatingPlatformEnv
from hardware.link.config import load_link_config
from hardware.link.identity import check_files
from hardware.rehearsal import RehearsalIdentities

PROGRESS_EVERY_S = 5.0
NORMAL_ENDS = ("success", "time_limit")  # the episode ends that exit with status 0


class StopRequestedError(BaseException):
    """A signal arrived before the episode's first step (while connecting, loading the
    policy or resetting); a BaseException, so that no ``except Exception`` swallows it."""


@dataclass(frozen=True)
class DeploySpec:
    """One deploy run.

    - ``target``: "emulator" (started here on a free loopback port) or a lab's link TOML;
    - ``policy``: what `baselines.policies.load_policy` resolves, with ``stack``; named in
      the summary and the checklist also when `run_deploy` is handed the policy;
    - ``platform``: the parameters the env and the policy are built on (with an IMU, the
      env observes its sensors, ``observe_sensors``, as the reference stack reads them);
    - ``start``, ``goal``: poses (m, m, rad), the goal at rest; ``out``: the output folder;
    - with the emulator: ``config`` (the rehearsal's link TOML; None: the lab's) or
      ``identities`` (a secured rehearsal: each role's link TOML, `hardware.rehearsal`),
      ``emulator_platform`` (the file it emulates; None: the shipped REACSA), ``floor``
      (the floor it emulates, on that platform) and ``pose_outages`` ((start s after the
      emulator starts, duration s) each: `hardware.emulator.with_pose_schedule`);
    - ``max_seconds``: the time limit (None: the task's); ``dry_run``: no valve ever
      opens; ``task``: the env's task (a docking task, `hardware.emulator.SCENE_TASKS`:
      the emulator runs its scene, its target at ``body_start`` or drawn after the start
      from ``seed``, the emulator's generator; ``goal`` is not the task's, so not given).
    """

    target: str
    policy: str
    platform: PlatformParams
    start: Pose
    goal: Pose
    out: Path
    stack: StackConfig = PAPER_STACK
    config: Path | None = None
    identities: RehearsalIdentities | None = None
    emulator_platform: Path | None = None
    floor: FloorOptions = FLAT_FLOOR
    pose_outages: tuple[tuple[float, float], ...] = ()
    max_seconds: float | None = None
    dry_run: bool = False
    task: str = "goal"
    body_start: BodyState | None = None
    seed: int = 0

    @property
    def link_file(self) -> Path | None:
        """The env's link TOML (None: the lab's default file)."""
        if self.target != "emulator":
            return Path(self.target)
        return self.identities.controller if self.identities else self.config


class RecordingPolicy:
    """Passes a policy through and keeps each observation it saw and action it gave."""

    def __init__(self, policy: Any, env: HardwareFloatingPlatformEnv):
        self.policy = policy
        self._sizes = (env.observation_space.shape[0], env.action_space.shape[0])
        self.observations: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []

    def __getattr__(self, name: str) -> Any:  # trajectory, estimator, describe, ...
        return getattr(self.policy, name)

    def reset(self, observation: np.ndarray, info: dict[str, Any]) -> None:
        self.policy.reset(observation, info)

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        action = self.policy(observation)
        self.observations.append(np.array(observation, dtype=np.float64))
        self.actions.append(np.array(action, dtype=np.float32))
        return action

    def save(self, path: Path) -> None:
        """Observations (T, observation size) and actions (T, action size) as an ``.npz``
        file, atomically (T may be 0)."""
        observation_size, action_size = self._sizes
        steps = len(self.actions)
        with written_whole(path) as partial:
            np.savez(
                partial,
                observations=np.array(self.observations, np.float64).reshape(
                    steps, observation_size
                ),
                actions=np.array(self.actions, np.float32).reshape(steps, action_size),
            )


class SignalStop:
    """SIGINT and SIGTERM close the valves at once and end the episode at its next step;
    before the first step (connecting, loading, resetting) they raise `StopRequestedError`.
    Installed before anything starts; `attach` gives it the env (and takes the handlers
    back from the env's plant, which installs its own); `restore` puts the previous
    handlers back."""

    def __init__(self) -> None:
        self.env: HardwareFloatingPlatformEnv | None = None
        self.signum: int | None = None
        self.stepping = False
        self._previous = {
            signum: signal.signal(signum, self._on_signal)
            for signum in (signal.SIGINT, signal.SIGTERM)
        }

    def attach(self, env: HardwareFloatingPlatformEnv) -> None:
        self.env = env
        for signum in self._previous:
            signal.signal(signum, self._on_signal)

    def _on_signal(self, signum: int, frame: Any) -> None:
        if self.env is not None:
            self.env.stop()
        if self.signum is None:
            self.signum = signum
        if not self.stepping:
            self.stepping = True  # raise once; a second signal only closes the valves again
            raise StopRequestedError

    def __call__(self) -> bool:
        """Whether the episode must end (polled by the runner before each step)."""
        self.stepping = True
        return self.signum is not None

    def restore(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)


class ProgressLine:
    """Prints time, distance to goal, valve time and link health every `every_s` seconds."""

    def __init__(self, every_s: float = PROGRESS_EVERY_S):
        self.every_s = every_s
        self._next = time.monotonic() + every_s
        self.last: dict[str, Any] = {}

    def __call__(self, info: dict[str, Any]) -> None:
        self.last = info
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.every_s
        pose = info["link"]["pose"]
        dropped = sum(v for k, v in pose.items() if k.startswith("dropped"))
        loop = info["loop"]
        print(
            f"t {info['time_s']:6.1f} s  distance {info['position_error_m']:.3f} m  "
            f"valve time {float(np.sum(info['valve_open_time_s'])):.1f} s  "
            f"link: pose {pose['accepted']} accepted, {dropped} dropped, "
            f"age {loop['measurement_age_s'] * 1e3:.0f} ms, overruns {loop['overruns']}",
            file=sys.stderr,
            flush=True,
        )


def checklist(env: HardwareFloatingPlatformEnv, policy: str, target: str) -> str:
    config = env.link_config
    safety = config.safety
    params = env.unwrapped.params
    lines = [
        "Pre-run checklist",
        f"  target:            {target} (domain {config.link.domain_id}, mode {config.link.mode},"
        f" endpoints {list(config.link.connect or config.link.listen)})",
        f"  platform:          {params.body.mass_kg} kg, {params.thrusters.count} valves",
        f"  policy:            {policy}",
        f"  dry run:           {env.dry_run} (true: no valve ever opens)",
        f"  time limit:        {env.unwrapped.max_episode_s} s",
        f"  topics:            pose {config.topics.pose}, valves {config.topics.valve_command},"
        f" e-stop {config.topics.estop}",
        *(
            [
                f"  scene:             bodies {dict(config.scene.bodies)}, latch "
                f"{config.scene.latch}, contact {config.scene.contact} (a contact stops)"
            ]
            if env.unwrapped.task.name in SCENE_TASKS
            else []
        ),
        f"  deadman:           {safety.deadman_s} s (the driver closes valves without commands)",
        f"  staleness bound:   pose {env.plant.pose_age_bound_s:g} s"
        + (" (max_pose_gap_s: the IMU carries the gaps)" if params.sensors.imu else "")
        + f"; geofence margin {safety.stopping_distance_m} m; "
        f"speed limit {safety.max_speed_m_s} m/s; "
        f"propellant budget {safety.propellant_budget_valve_s} valve-s",
        "  operator:          floor clear, e-stop in reach, tank pressure checked",
    ]
    return "\n".join(lines)


def certificate_warnings(link_file: Path | None) -> list[str]:
    """The expiry warnings of `link_file`'s certificates (`hardware.link.identity.check_files`;
    none with security off or the lab's default file)."""
    config = load_link_config(link_file)
    return check_files(config.link.security) if config.link.security.enabled else []


def run_deploy(
    spec: DeploySpec, make_policy: Callable[[HardwareFloatingPlatformEnv], Any] | None = None
) -> tuple[dict[str, Any], int]:
    """Run one episode; returns the summary and the exit status (see the module docstring).
    The policy is ``spec.policy`` (`baselines.policies.load_policy`), or ``make_policy(env)``
    if given."""
    stop = SignalStop()  # first: a signal from here on ends the run with its summary
    spec.out.mkdir(parents=True, exist_ok=True)
    log_path = spec.out / f"deploy_{time.strftime('%Y%m%d_%H%M%S')}_{os.getpid()}.mcap"
    summary: dict[str, Any] = {
        "target": spec.target,
        "policy": spec.policy,
        "dry_run": spec.dry_run,
        "mcap_log": None,
    }
    recorder: RecordingPolicy | None = None
    try:
        summary["certificate_warnings"] = certificate_warnings(spec.link_file)
        if spec.identities is not None:
            summary["identities"] = spec.identities.common_names()
        with contextlib.ExitStack() as stack:
            stack.callback(stop.restore)  # last: after the env has closed its log
            env_kwargs: dict[str, Any] = {"link_config": spec.link_file}
            if spec.target == "emulator":
                env_kwargs["connect_port"] = port = free_port()
                identities = spec.identities
                emulator = emulator_process(
                    port,
                    spec.start,
                    spec.floor,
                    spec.emulator_platform,
                    identities.router if identities else spec.config,
                    identities.emulator_roles() if identities else None,
                    pose_outages=spec.pose_outages,
                    task=spec.task if spec.task in SCENE_TASKS else None,
                    body_start=spec.body_start,
                    seed=spec.seed,
                )
                stack.enter_context(emulator)
            env = HardwareFloatingPlatformEnv(
                dry_run=spec.dry_run,
                log_path=log_path,
                platform=spec.platform,
                max_episode_s=spec.max_seconds,
                task=spec.task,
                observe_sensors=spec.platform.sensors.imu is not None,  # the stack reads them
                **env_kwargs,
            )
            stack.callback(env.close)
            stop.attach(env)
            summary["mcap_log"] = str(log_path)
            progress = ProgressLine()
            policy = (
                make_policy(env)
                if make_policy is not None
                else load_policy(spec.policy, env, spec.stack)
            )
            recorder = RecordingPolicy(policy, env)
            summary.update(recorder.describe())
            print(checklist(env, spec.policy, spec.target), file=sys.stderr, flush=True)
            options: dict[str, Any] = {"start_state": spec.start}
            if spec.task not in SCENE_TASKS:  # a docking task's goal is its target's port
                options["goal_state"] = spec.goal
            log = run_episode(env, recorder, options=options, on_step=progress, should_stop=stop)
            env.stop()
            summary.update(log.summary(), safety_stop=progress.last.get("safety_stop"))
            if "docking" in progress.last:
                summary["docking"] = progress.last["docking"]
    except StopRequestedError:
        summary["end_reason"] = "stopped"
    except Exception as error:  # the env has closed the valves; say why, keep what was logged
        summary.update(end_reason="error", error=f"{type(error).__name__}: {error}")
    if stop.signum is not None:
        summary["signal"] = signal.Signals(stop.signum).name
        status = 128 + stop.signum
    else:
        status = 0 if summary.get("end_reason") in NORMAL_ENDS else 1
    write_summary(spec.out, summary)
    if recorder is not None:
        recorder.save(spec.out / "trace.npz")
    return summary, status


def exit_line(
    summary: dict[str, Any], status: int, out: Path, command: str = "deploy"
) -> str | None:
    """The one stderr line of ``ff-gym COMMAND`` for a run that did not end normally (None
    if it did)."""
    if status == 0:
        return None
    if "signal" in summary:
        why = f"stopped by {summary['signal']}"
    elif summary.get("end_reason") == "safety_stop":
        why = f"safety stop ({summary.get('safety_stop')})"
    elif summary.get("end_reason") == "error":
        why = summary["error"]
    else:
        why = f"the episode ended by {summary.get('end_reason')}"
    return f"ff-gym {command}: {why}; valves closed; summary in {out / 'summary.json'}"
