"""``ff-gym evaluate``: any policy on the Monte Carlo's seeded scenarios, the same metrics.

The reference stack runs through `baselines.experiments.run_montecarlo`; a saved agent
(a directory written by `baselines.rl.train`) runs on `ff_gym.wrappers.make_learning_env`.
Both reset the env with the seeds of `experiments.montecarlo_seeds(episodes, seed)`, so
episode i starts from the same pose (and, at a randomization level, the same draws) for
every policy. Both summaries carry `experiments.outcome_summary`'s keys (success rate,
time to success, final goal errors, valve open time, wheel saturation); the reference's
adds the plan-based metrics (tracking errors, propellant ratio), which an agent without a
plan does not have.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from baselines import experiments
from baselines.reference_policy import PAPER_STACK, StackConfig
from baselines.rl import AgentPolicy
from ff_gym.wrappers import make_learning_env


def _agent_episode(env: Any, agent: AgentPolicy, seed: int) -> dict[str, Any]:
    observation, info = env.reset(seed=seed)
    base = env.unwrapped
    rated = base.params.wheel.rated_speed_rad_s
    slot_s = base.params.rates.steps_per_valve_slot * base.dt
    start = info["state"][:3]
    saturated_s = shielded_s = 0.0
    terminated = truncated = False
    started = time.perf_counter()
    while not (terminated or truncated):
        observation, _, terminated, truncated, info = env.step(agent(observation))
        wheel = abs(info["state"][6])
        saturated_s += slot_s if wheel >= rated - 1e-6 or wheel <= 1e-6 else 0.0
        shielded_s += slot_s * int(np.sum(info.get("valves_shielded", 0)))
    success = bool(terminated and info["is_success"])
    return {
        "seed": seed,
        "start": [float(v) for v in start],
        "plan_duration_s": 0.0,
        "time_to_success_s": info["time_s"] if success else math.nan,
        "success": success,
        "off_floor": bool(info["off_floor"]),
        "errors": {
            "final_position_error_m": float(info["position_error_m"]),
            "final_yaw_error_rad": abs(float(info["yaw_error_rad"])),
        },
        "propellant": {
            "valve_open_time_s": [float(v) for v in info["valve_open_time_s"]],
            "valve_open_time_total_s": float(np.sum(info["valve_open_time_s"])),
            "valve_impulse_total_n_s": float(np.sum(info["valve_impulse_n_s"])),
        },
        "wheel_saturated_s": saturated_s,
        "valve_time_shielded_s": shielded_s,  # commanded valve time the SpeedShield closed
        "simulated_s": float(info["time_s"]),
        "wall_s": time.perf_counter() - started,
    }


def evaluate_agent(
    directory: Path,
    episodes: int,
    seed: int,
    out: Path,
    level: int | None = None,
    progress: Callable[[Iterable], Iterable] = lambda it: it,
    thrust_spread: bool = False,
) -> dict[str, Any]:
    """A saved agent on the Monte Carlo scenarios (its training level unless given)."""
    started = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    agent = AgentPolicy.load(directory)
    level = agent.config.level if level is None else level
    env = make_learning_env(
        agent.config.env_id, level, agent.config.speed_limit_m_s, thrust_spread=thrust_spread
    )
    records = [
        _agent_episode(env, agent, s)
        for s in progress(experiments.montecarlo_seeds(episodes, seed))
    ]
    env.close()
    summary = {
        "scenario": "paper Monte Carlo: start x~U[-2,2], y~U[-4,4], theta~U[-pi,pi] to the origin",
        "policy": str(directory),
        "algo": agent.config.algo,
        "level": level,
        "seed": seed,
        "thrust_spread": thrust_spread,
        "speed_limit_m_s": agent.config.speed_limit_m_s,
        **experiments.outcome_summary(records),
        "tracking_error_m_mean": None,  # no plan to track
        "tracking_error_rad_mean": None,
        "wall_s": time.perf_counter() - started,
        "episodes_detail": records,
    }
    experiments.write_summary(out, summary)
    return summary


SHIPPED_AGENTS = Path(__file__).parent / "agents"  # name/ -> model.zip, vecnormalize.pkl, ...


def resolve_policy(policy: str) -> str:
    """ "reference", a shipped agent's name (a directory under baselines/agents), or a path."""
    if policy != "reference" and (SHIPPED_AGENTS / policy / "model.zip").exists():
        return str(SHIPPED_AGENTS / policy)
    if policy != "reference" and not Path(policy).is_dir():
        shipped = sorted(p.name for p in SHIPPED_AGENTS.glob("*") if (p / "model.zip").exists())
        raise FileNotFoundError(
            f"policy {policy!r} is neither 'reference', a shipped agent {shipped}, nor a "
            "directory written by `ff-gym train`"
        )
    return policy


def run_evaluation(
    policy: str,
    episodes: int,
    seed: int,
    out: Path,
    level: int | None = None,
    workers: int | None = None,
    progress: Callable[[Iterable], Iterable] = lambda it: it,
    stack: StackConfig = PAPER_STACK,
    thrust_spread: bool = False,
) -> dict[str, Any]:
    """``policy``: "reference" (assembled as `stack`), a shipped agent's name, or the
    directory of a saved agent; `thrust_spread` draws per-valve thrusts for either."""
    policy = resolve_policy(policy)
    if policy == "reference":
        return experiments.run_montecarlo(
            episodes,
            seed,
            out,
            "random",
            workers,
            progress,
            level=level or 0,
            stack=stack,
            thrust_spread=thrust_spread,
        )
    if stack != PAPER_STACK:
        raise ValueError(
            "--follower, --disturbance-feedforward and --modulation apply to the reference policy"
        )
    return evaluate_agent(Path(policy), episodes, seed, out, level, progress, thrust_spread)
