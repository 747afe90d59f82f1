"""ff-gym: Gymnasium environments of air-bearing floating platforms (ESA's REACSA by default).

`gym.make("FloatingPlatform-v0")` after `import ff_gym`; see `ff_gym.env` for the contract.
"""

from gymnasium.envs.registration import register

from ff_gym.env import FloatingPlatformEnv, RewardWeights
from ff_gym.model import PlatformModel
from ff_gym.params import PlatformParams, load_platform

__all__ = [
    "FloatingPlatformEnv",
    "PlatformModel",
    "PlatformParams",
    "RewardWeights",
    "load_platform",
]

PHYSICS_STEPS_PER_SECOND = 100  # the registered limits below assume the default 100 Hz

register(
    id="FloatingPlatform-v0",
    entry_point="ff_gym.env:FloatingPlatformEnv",
    max_episode_steps=150 * PHYSICS_STEPS_PER_SECOND,
    kwargs={"task": "goal"},
)
register(
    id="FloatingPlatformStabilize-v0",
    entry_point="ff_gym.env:FloatingPlatformEnv",
    max_episode_steps=120 * PHYSICS_STEPS_PER_SECOND,
    kwargs={"task": "stabilize"},
)
register(
    id="FloatingPlatformTracking-v0",
    entry_point="ff_gym.env:FloatingPlatformEnv",
    max_episode_steps=150 * PHYSICS_STEPS_PER_SECOND,
    kwargs={"task": "tracking"},
)
