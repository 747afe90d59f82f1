"""Demo: the paper's push on the uneven floor, with no controller (the paper's Fig. 5, right).

The platform starts at rest at the origin, takes the paper's impulse (5000 N, 5000 N,
1000 N m for 1 ms) and floats with every valve closed and the wheel idle, until it leaves
the floor or the time runs out. Prints the metrics as JSON and writes to ``--out``:
``ground_track.png`` (the track over the floor's heightmap), ``coordinates.png`` (x, y,
yaw and speeds against time), ``top_view.png`` (the env's own rendering of the last step)
and ``summary.json``.

    python -m ff_gym.demo [--out DIR] [--seconds S] [--seed N]

The paper's classical controller that would hold the platform (planner, TVLQR,
Sigma-Delta, Kalman filter) is the reference stack in `baselines`.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from ff_gym.env import FloatingPlatformEnv


def run(seconds: float, seed: int) -> tuple[dict, np.ndarray, np.ndarray, FloatingPlatformEnv]:
    """Simulate the uncontrolled push; returns (metrics, times, true states, env)."""
    env = FloatingPlatformEnv(task="stabilize", render_mode="rgb_array")
    idle = env.action_form.encode(0.0, (False,) * env.params.thrusters.count)
    _, info = env.reset(seed=seed)
    times, states = [0.0], [info["state"]]
    steps = round(seconds / env.dt)
    start = time.perf_counter()
    terminated = False
    for _ in range(steps):
        _, _, terminated, _, info = env.step(idle)
        times.append(info["time_s"])
        states.append(info["state"])
        if terminated:
            break
    wall_s = time.perf_counter() - start
    states = np.array(states)
    displacement = np.hypot(states[:, 0], states[:, 1])
    metrics = {
        "scenario": "paper impulse at t=0, uneven floor, no controller",
        "simulated_s": round(times[-1], 3),
        "left_floor": bool(terminated and info["off_floor"]),
        "final_distance_m": round(float(displacement[-1]), 4),
        "max_distance_m": round(float(displacement.max()), 4),
        "rotation_turns": round(float((states[-1, 2] - states[0, 2]) / (2 * math.pi)), 3),
        "speed_after_push_m_s": round(float(np.hypot(*states[1, 3:5])), 5),
        "final_speed_m_s": round(float(np.hypot(*states[-1, 3:5])), 5),
        "floor_max_slope_mm_per_m": round(env.heightmap.max_slope * 1e3, 3),
        "sim_steps_per_wall_s": round(len(times) / wall_s),
    }
    return metrics, np.array(times), states, env


def write_figures(
    out: Path, times: np.ndarray, states: np.ndarray, env: FloatingPlatformEnv
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    heightmap = env.heightmap
    x_min, x_max, y_min, y_max = heightmap.extent_m
    half_x, half_y = (s / 2 for s in env.params.floor.size_m)
    figure, axes = plt.subplots(figsize=(4.5, 7.5))
    image = axes.imshow(
        heightmap.heights_m * 1e3,
        origin="lower",
        extent=(x_min, x_max, y_min, y_max),
        cmap="terrain",
    )
    figure.colorbar(image, ax=axes, label="floor height (mm)", shrink=0.7)
    axes.add_patch(plt.Rectangle((-half_x, -half_y), 2 * half_x, 2 * half_y, fill=False, lw=1.5))
    axes.plot(states[:, 0], states[:, 1], "k-", lw=1.5, label="ground track")
    axes.plot(states[0, 0], states[0, 1], "go", label="start (push)")
    axes.plot(states[-1, 0], states[-1, 1], "rx", label="end")
    axes.set(
        xlabel="x (m)",
        ylabel="y (m)",
        aspect="equal",
        xlim=(-half_x, half_x),
        ylim=(-half_y, half_y),
    )
    axes.legend(loc="upper right", fontsize=7)
    axes.set_title("Uncontrolled after the paper's push", fontsize=9)
    figure.tight_layout()
    figure.savefig(out / "ground_track.png", dpi=120)
    plt.close(figure)

    figure, (position_axes, velocity_axes) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    position_axes.plot(times, states[:, 0], label="x (m)")
    position_axes.plot(times, states[:, 1], label="y (m)")
    position_axes.plot(times, states[:, 2], label="yaw (rad)")
    position_axes.legend(fontsize=8)
    position_axes.grid(alpha=0.3)
    velocity_axes.plot(times, states[:, 3], label="xdot (m/s)")
    velocity_axes.plot(times, states[:, 4], label="ydot (m/s)")
    velocity_axes.plot(times, states[:, 5], label="yaw rate (rad/s)")
    velocity_axes.set_xlabel("time (s)")
    velocity_axes.legend(fontsize=8)
    velocity_axes.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(out / "coordinates.png", dpi=120)
    plt.close(figure)

    import pygame

    frame = env.render()
    pygame.image.save(
        pygame.surfarray.make_surface(frame.swapaxes(0, 1)), str(out / "top_view.png")
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/demo"))
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    metrics, times, states, env = run(args.seconds, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    write_figures(args.out, times, states, env)
    env.close()
    (args.out / "summary.json").write_text(json.dumps(metrics, indent=2) + "\n")
    print(json.dumps(metrics, indent=2))
    print(f"figures and summary.json written to {args.out}/")


if __name__ == "__main__":
    main()
