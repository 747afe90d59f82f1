"""A hardware env in its own process, for the signal tests of tests/hardware/test_env.py.

Connects to the emulator (router) on ``--port``, resets, then steps forever with every
valve commanded open (``--valves open``) or closed, logging to ``--log``. Prints
``stepping`` once it has sent its first open command, ``terminated: REASON`` when an
episode ends (``--once``: then it stops), and on exit the pose link's stats as one JSON
line. ``--clock-step-s S``
steps this process's wall clock (``time.time_ns``, what stamps and arrivals use) by S
seconds 0.5 s after it starts stepping, as an NTP step would. ``--steps N``: after N steps
the script returns without closing the env (a script that forgets ``close``), printing
``leaving``. SIGTERM or SIGKILL ends it.
"""

import argparse
import json
import sys
import threading
import time

import numpy as np

from hardware.env import HardwareFloatingPlatformEnv


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--log", default=None)
    parser.add_argument("--valves", choices=("open", "closed"), default="open")
    parser.add_argument("--clock-step-s", type=float, default=0.0)
    parser.add_argument("--config", default=None, help="link TOML (e.g. with security on)")
    parser.add_argument("--once", action="store_true", help="stop after the first episode")
    parser.add_argument("--steps", type=int, default=0, help="leave, env open, after N steps")
    args = parser.parse_args()
    wall_clock = time.time_ns
    offset_ns = [0]
    time.time_ns = lambda: wall_clock() + offset_ns[0]
    env = HardwareFloatingPlatformEnv(
        link_config=args.config,
        link_overrides={"safety.max_speed_m_s": 10.0},
        connect_port=args.port,
        log_path=args.log,
    )
    if args.steps:
        leave_open(env, args.steps, args.valves == "open")
        return
    try:
        env.reset()
        action = valve_action(args.valves == "open")
        *_, info = env.step(action)
        print("stepping", flush=True)
        if args.clock_step_s:
            step = int(args.clock_step_s * 1e9)
            threading.Timer(0.5, lambda: offset_ns.__setitem__(0, step)).start()
        while True:
            *_, terminated, _, info = env.step(action)
            if terminated:
                print(f"terminated: {info['safety_stop']}", flush=True)
                if args.once:
                    break
                env.reset()
    finally:
        env.close()
        print(json.dumps(info["link"]["pose"]), flush=True)


def valve_action(open_valves: bool) -> np.ndarray:
    """Every valve open (or closed), no wheel torque."""
    action = np.full(9, 1.0 if open_valves else -1.0, dtype=np.float32)
    action[0] = 0.0
    return action


def leave_open(env: HardwareFloatingPlatformEnv, steps: int, open_valves: bool) -> None:
    action = valve_action(open_valves)
    env.reset()
    print("stepping", flush=True)
    for _ in range(steps):
        env.step(action)
    print("leaving", flush=True)


if __name__ == "__main__":
    sys.exit(main())
