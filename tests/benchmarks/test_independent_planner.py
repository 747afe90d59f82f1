"""benchmarks.independent_planner: written apart from the planner (it imports nothing of
baselines.planning), posing the planner's numbers, and finding the planner's t_f* within
0.5% on benchmarks.stack_speed's problems."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from baselines.planning.planner import PlannerSettings, cached_planner
from benchmarks.independent_planner import IndependentPlanner, IndependentSettings
from benchmarks.stack_speed import independent_settings, monte_carlo_problems
from ff_gym.params import load_platform

PARAMS = load_platform()


def test_it_imports_nothing_of_the_planner():
    code = (
        "import sys, benchmarks.independent_planner; "
        "print([m for m in sys.modules if m.startswith('baselines')])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_its_numbers_are_the_planners_defaults():
    resolved = PlannerSettings().resolved(PARAMS)
    assert IndependentSettings() == independent_settings(resolved, PARAMS.wheel.rated_speed_rad_s)


@pytest.fixture(scope="module")
def independent():
    return IndependentPlanner(PARAMS)


# Three of the benchmark's first five problems: the ones both solve in well under a second.
@pytest.mark.parametrize("index", [0, 3, 4])
def test_it_finds_the_planners_min_time(independent, index):
    starts, goal = monte_carlo_problems(PARAMS, 5)
    plan = cached_planner(PARAMS, PlannerSettings()).plan(starts[index], goal)
    other = independent.plan(starts[index], goal)
    assert other.converged
    assert other.min_time_s == pytest.approx(plan.min_time_s, rel=5e-3)
    assert np.allclose(other.states[[0, -1]], plan.states[[0, -1]], atol=1e-9)
