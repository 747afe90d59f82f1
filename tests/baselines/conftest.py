"""Policies for the tests of the evaluation on every task: one that pushes toward the
observation's reference, one that cannot run a task, and a fixture that lets the engine and
the commands load them by name (in this process: ``workers=1``)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from baselines import experiments
from baselines.commands import simulation
from baselines.evaluation import montecarlo
from baselines.policies import ScriptedPolicy, load_policy
from baselines.policies.slot import SlotPolicy
from ff_gym.env import MEASUREMENT_SIZE
from ff_gym.geometry import world_to_body, wrap_angle

PUSH_GAIN_PER_S, PUSH_DAMPING = 0.2, 1.2  # the push's direction: gain * error + damping * rate
OPEN_ABOVE = 0.02  # a valve opens when the push along it exceeds this
YAW_GAIN, YAW_RATE_GAIN = 2.0, 5.0  # the wheel's torque fraction per rad and per rad/s


class PushPolicy(SlotPolicy):
    """At each valve slot, opens the valves whose thrust points along a PD push of the
    Kalman estimate toward the observation's reference (the target being judged, or the
    reference state now), and turns the wheel toward its heading: no plan, no course
    seen beyond the current target."""

    def __init__(self, env: Any):
        base = env.unwrapped
        super().__init__(env, base.nominal_params)
        self._directions = np.array([unit.direction for unit in base.params.thrusters.units])
        self._torque_nm = base.params.wheel.torque_limit_nm

    def describe(self) -> dict[str, Any]:
        return {"policy": "push"}

    def episode_stats(self) -> dict[str, Any]:
        return {}

    def _decide(self, observation: np.ndarray, time_s: float) -> tuple[float, tuple, np.ndarray]:
        x, y, yaw, vx, vy, yaw_rate, _ = self.estimator.state
        rx, ry, ryaw, rvx, rvy, ryaw_rate = observation[MEASUREMENT_SIZE : MEASUREMENT_SIZE + 6]
        push_x = PUSH_GAIN_PER_S * (rx - x) + PUSH_DAMPING * (rvx - vx)
        push_y = PUSH_GAIN_PER_S * (ry - y) + PUSH_DAMPING * (rvy - vy)
        along = self._directions @ np.array(world_to_body(push_x, push_y, yaw))
        valves = tuple(bool(value > OPEN_ABOVE) for value in along)
        turn = -YAW_GAIN * wrap_angle(yaw - ryaw) - YAW_RATE_GAIN * (yaw_rate - ryaw_rate)
        torque = float(np.clip(turn, -1.0, 1.0)) * self._torque_nm
        return torque, valves, self.action_form.encode(torque, valves)


class RefusingPolicy(ScriptedPolicy):
    """A policy that cannot run the episode it is reset for."""

    def reset(self, observation: np.ndarray, info: dict[str, Any] | None = None) -> None:
        raise ValueError(f"observation of {len(observation)} entries, not the goal task's 11")


TEST_POLICIES = {"push": PushPolicy, "idle": ScriptedPolicy, "refuses": RefusingPolicy}


def load_test_policies(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make `load_policy` of the engine, the experiments and the commands also load the
    TEST_POLICIES by name (episodes must then run in this process: one worker)."""

    def load(spec: str, env: Any, stack: Any = None, trajectory: Any = None) -> Any:
        if spec in TEST_POLICIES:
            return TEST_POLICIES[spec](env)
        return load_policy(spec, env, stack, trajectory)

    for module in (montecarlo, experiments, simulation):
        monkeypatch.setattr(module, "load_policy", load)


@pytest.fixture
def test_policies(monkeypatch: pytest.MonkeyPatch) -> dict[str, type]:
    """The TEST_POLICIES, loadable by name during the test (`load_test_policies`)."""
    load_test_policies(monkeypatch)
    return TEST_POLICIES


@pytest.fixture(scope="module")
def module_test_policies() -> Iterator[dict[str, type]]:
    """The TEST_POLICIES, loadable by name for a whole test module (`load_test_policies`)."""
    with pytest.MonkeyPatch.context() as monkeypatch:
        load_test_policies(monkeypatch)
        yield TEST_POLICIES
