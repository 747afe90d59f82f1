"""Timing of the hardware env's 100 Hz loop against the emulator, with and without TLS.

For each mode (``plain``: tcp, security off; ``tls``: mutual TLS with the router's access
control, TEST certificates from `hardware.link.certificates.make_test_certificates`), starts the
emulator as the router on a free loopback port, resets the env as the controller identity
and steps it ``--steps`` times with every valve commanded open on even valve slots and
closed on odd ones. Prints one JSON object: per mode, the p50, p99 and max of
``info["loop"]["jitter_s"]`` (wake minus deadline) and of
``info["loop"]["measurement_age_s"]``, in milliseconds, and the safety stop if any.

Run: ``python benchmarks/link_security.py [--steps 500]`` (about 20 s).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from hardware.emulator import emulator_process, free_port
from hardware.env import HardwareFloatingPlatformEnv
from hardware.link.certificates import make_test_certificates

START = (0.15, 0.1, 0.0)


def percentiles_ms(values: list[float]) -> dict[str, float]:
    data = np.asarray(values) * 1e3
    return {
        "p50": round(float(np.percentile(data, 50)), 3),
        "p99": round(float(np.percentile(data, 99)), 3),
        "max": round(float(data.max()), 3),
    }


def run(steps: int, emulator_config: Path | None, env_config: Path | None) -> dict[str, Any]:
    """Step the env `steps` times against a fresh emulator; the loop's timing."""
    port = free_port()
    with emulator_process(port, START, config=emulator_config):
        env = HardwareFloatingPlatformEnv(
            link_config=env_config, connect_port=port, link_overrides={"safety.max_speed_m_s": 10}
        )
        try:
            env.reset(options={"start_state": START, "goal_state": (0.0, 0.0, 0.0)})
            jitter, age, stop = [], [], None
            for step in range(steps):
                action = np.full(9, 1.0 if (step // 10) % 2 == 0 else -1.0, dtype=np.float32)
                action[0] = 0.0
                *_, terminated, _, info = env.step(action)
                jitter.append(info["loop"]["jitter_s"])
                age.append(info["loop"]["measurement_age_s"])
                if terminated:
                    stop = info["safety_stop"]
                    break
        finally:
            env.close()
    return {
        "steps": len(jitter),
        "jitter_ms": percentiles_ms(jitter),
        "measurement_age_ms": percentiles_ms(age),
        "safety_stop": stop,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=500)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as directory:
        certs = Path(directory)
        make_test_certificates(certs)
        print("plain link, then TLS", file=sys.stderr, flush=True)
        results = {
            "plain": run(args.steps, None, None),
            "tls": run(
                args.steps, certs / "test-link-mocap.toml", certs / "test-link-controller.toml"
            ),
        }
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
