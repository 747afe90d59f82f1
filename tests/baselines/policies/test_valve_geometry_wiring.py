"""Every part of the reference stack takes the valve geometry of the platform file it flies
(an identified file's fitted directions and mount points), none the shipped file's."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import ff_gym  # noqa: F401  (registers the ids)
from baselines.policies.loader import load_policy
from ff_gym.model import PlatformModel
from ff_gym.params import PlatformParams, load_platform, platform_toml
from ff_gym.sysid.valve_geometry import with_geometry

TURNED_RAD = np.radians([3.0, -1.0, -2.0, 0.5, 1.5, -2.5, -3.0, 1.0])
MOVED_M = np.array([0.0, 0.01, 0.0, -0.01, 0.0, 0.005, 0.0, 0.0])


def _reachable(root: object, depth: int = 5) -> list[object]:
    """The objects reachable from `root` through attributes, dicts, lists and tuples."""
    seen: set[int] = set()
    found: list[object] = []
    frontier = [root]
    for _ in range(depth):
        following = []
        for item in frontier:
            if id(item) in seen or isinstance(item, (str, bytes, int, float)):
                continue
            seen.add(id(item))
            found.append(item)
            if isinstance(item, dict):
                following += list(item.values())
            elif isinstance(item, (list, tuple)):
                following += list(item)
            elif hasattr(item, "__dict__") and not isinstance(item, type):
                following += list(vars(item).values())
            elif dataclasses.is_dataclass(item):
                following += [getattr(item, f.name) for f in dataclasses.fields(item)]
        frontier = following
    return found


def _holding(arrays: list[np.ndarray], params: PlatformParams) -> list[np.ndarray]:
    """The arrays equal to `params`' valve wrench matrix (3, n) or its pseudo-inverse."""
    wrench = PlatformModel(params).body_wrench_matrix[:, 1:]
    forms = (wrench, np.linalg.pinv(wrench))
    return [a for a in arrays for f in forms if a.shape == f.shape and np.allclose(a, f)]


@pytest.mark.parametrize(
    "spec", ["reference", "reference:mpc", "reference:bimpc", "reference:mimpc"]
)
def test_every_part_of_the_stack_flies_the_files_geometry(tmp_path, spec):
    shipped = load_platform()
    turned = with_geometry(shipped, TURNED_RAD, MOVED_M)
    path = tmp_path / "identified.toml"
    path.write_text(platform_toml(turned, "valves turned and moved"))
    env = gym.make("FloatingPlatform-v0", platform=path)
    policy = load_policy(spec, env)
    observation, info = env.reset(seed=3)
    policy.reset(observation, info)  # plans, and builds the follower and its modulator
    policy(observation)
    objects = _reachable(policy)
    models = [item for item in objects if isinstance(item, PlatformModel)]
    params = [item for item in objects if isinstance(item, PlatformParams)]
    assert len(models) >= 4 and params  # planner, follower, modulator, estimator at least
    for model in models:
        np.testing.assert_array_equal(
            model.thruster_directions, PlatformModel(turned).thruster_directions
        )
        np.testing.assert_array_equal(
            model.thruster_torque_arms_m, PlatformModel(turned).thruster_torque_arms_m
        )
    assert all(item.thrusters.units == turned.thrusters.units for item in params)
    # the modulators keep the body wrench per newton of each valve (3, n), the TVLQR its
    # pseudo-inverse: the identified file's, never the shipped one's
    arrays = [item for item in objects if isinstance(item, np.ndarray)]
    assert _holding(arrays, turned) and not _holding(arrays, shipped)
    env.close()
