"""``ff-gym deploy``: run a policy on the hardware env, against the emulator or the lab.

``--target emulator`` starts `hardware.emulator` in a second process on a free loopback
port and connects to it; ``--target CONFIG`` uses the lab's link TOML. ``--policy
reference`` is the paper's stack (`baselines.reference_policy`; the one place where
``hardware`` imports ``baselines``); a PATH is a stable-baselines3 model zip (PPO or SAC).
A pre-run checklist is printed first; the summary (same metrics as the simulated runs)
goes to ``--out/summary.json`` with the MCAP log beside it.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from hardware.env import HardwareFloatingPlatformEnv


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@contextlib.contextmanager
def emulator_process(
    port: int, start: tuple[float, float, float] = (0.0, 0.0, 0.0), floor: str = "flat"
) -> Iterator[subprocess.Popen]:
    """The emulator in its own process, listening on ``tcp/127.0.0.1:port``; stopped after."""
    command = [
        sys.executable,
        "-m",
        "hardware.emulator",
        "--listen-port",
        str(port),
        "--start",
        *(str(v) for v in start),
        "--floor",
        floor,
    ]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    try:
        line = process.stdout.readline()
        if line.strip() != "ready":
            raise RuntimeError(f"the emulator did not start (it printed {line!r})")
        yield process
    finally:
        if process.poll() is None:
            process.terminate()
            try:
                process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


class ModelPolicy:
    """A saved stable-baselines3 model as a policy: ``reset(observation, trajectory)``,
    ``policy(observation) -> action`` (deterministic)."""

    def __init__(self, path: Path):
        from stable_baselines3 import PPO, SAC

        errors = []
        for algorithm in (PPO, SAC):
            try:
                self.model = algorithm.load(path, device="cpu")
                break
            except Exception as error:  # try the next algorithm
                errors.append(f"{algorithm.__name__}: {error}")
        else:
            raise ValueError(f"{path} is not a PPO or SAC model zip ({'; '.join(errors)})")
        self.trajectory = None
        self.plan_time_s = 0.0

    def reset(self, observation: np.ndarray, trajectory: Any = None) -> None:
        del observation, trajectory

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        action, _ = self.model.predict(observation, deterministic=True)
        return action


def checklist(env: HardwareFloatingPlatformEnv, policy_name: str, target: str) -> str:
    config = env.link_config
    safety = config.safety
    lines = [
        "Pre-run checklist",
        f"  target:            {target} (domain {config.link.domain_id}, mode {config.link.mode},"
        f" endpoints {list(config.link.connect or config.link.listen)})",
        f"  policy:            {policy_name}",
        f"  dry run:           {env.dry_run} (true: no valve ever opens)",
        f"  topics:            pose {config.topics.pose}, valves {config.topics.valve_command},"
        f" e-stop {config.topics.estop}",
        f"  deadman:           {safety.deadman_s} s (the driver closes valves without commands)",
        f"  staleness bound:   {safety.max_measurement_age_s} s; geofence margin "
        f"{safety.stopping_distance_m} m; speed limit {safety.max_speed_m_s} m/s; "
        f"propellant budget {safety.propellant_budget_valve_s} valve-s",
        "  operator:          floor clear, e-stop in reach, tank pressure checked",
    ]
    return "\n".join(lines)


def run_deploy(args: argparse.Namespace) -> dict[str, Any]:
    """Run one episode; see the module docstring."""
    from baselines.cli import stack_config
    from baselines.episode import run_episode
    from baselines.experiments import write_summary
    from baselines.reference_policy import PAPER_STACK

    stack_setup = stack_config(args)
    if args.policy != "reference" and stack_setup != PAPER_STACK:
        raise ValueError(
            "--follower, --disturbance-feedforward and --modulation apply to --policy reference"
        )

    args.out.mkdir(parents=True, exist_ok=True)
    start = tuple(args.start)
    goal = tuple(args.goal)
    log_path = args.out / f"deploy_{time.strftime('%Y%m%d_%H%M%S')}_{os.getpid()}.mcap"
    with contextlib.ExitStack() as stack:
        if args.target == "emulator":
            port = free_port()
            stack.enter_context(emulator_process(port, start, args.floor))
            env_kwargs: dict[str, Any] = {"connect_port": port}
        else:
            env_kwargs = {"link_config": Path(args.target)}
        env = HardwareFloatingPlatformEnv(dry_run=args.dry_run, log_path=log_path, **env_kwargs)
        stack.callback(env.close)
        policy = stack_setup.policy(env) if args.policy == "reference" else ModelPolicy(args.policy)
        print(checklist(env, str(args.policy), args.target), flush=True)
        log = run_episode(env, policy, options={"start_state": start, "goal_state": goal})
        summary = {
            "target": args.target,
            "policy": str(args.policy),
            **(stack_setup.describe() if args.policy == "reference" else {}),
            "dry_run": args.dry_run,
            **log.summary(),
            "mcap_log": str(log_path),
        }
        write_summary(args.out, summary)
    return summary
