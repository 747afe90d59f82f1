"""A hardware env in its own process, for the signal tests of tests/test_hardware.py.

Connects to the emulator (router) on ``--port``, resets, then steps forever with every
valve commanded open (``--valves open``) or closed, logging to ``--log``. Prints
``stepping`` once it has sent its first open command. SIGTERM or SIGKILL ends it.
"""

import argparse
import sys

import numpy as np

from hardware.env import HardwareFloatingPlatformEnv


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--log", default=None)
    parser.add_argument("--valves", choices=("open", "closed"), default="open")
    args = parser.parse_args()
    env = HardwareFloatingPlatformEnv(
        connect_port=args.port, log_path=args.log, link_overrides={"safety.max_speed_m_s": 10.0}
    )
    try:
        env.reset()
        action = np.full(9, 1.0 if args.valves == "open" else -1.0, dtype=np.float32)
        action[0] = 0.0
        env.step(action)
        print("stepping", flush=True)
        while True:
            *_, terminated, _, info = env.step(action)
            if terminated:
                print(f"terminated: {info['safety_stop']}", flush=True)
                env.reset()
    finally:
        env.close()
        print("closed", flush=True)


if __name__ == "__main__":
    sys.exit(main())
