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

# Each task's time limit is the env's, in seconds (`ff_gym.tasks.Task.episode_s`).
register(
    id="FloatingPlatform-v0",
    entry_point="ff_gym.env:FloatingPlatformEnv",
    vector_entry_point="ff_gym.vector.env:FloatingPlatformVectorEnv",
    kwargs={"task": "goal"},
)
register(
    id="FloatingPlatformStabilize-v0",
    entry_point="ff_gym.env:FloatingPlatformEnv",
    vector_entry_point="ff_gym.vector.env:FloatingPlatformVectorEnv",
    kwargs={"task": "stabilize"},
)
register(
    id="FloatingPlatformTracking-v0",
    entry_point="ff_gym.env:FloatingPlatformEnv",
    kwargs={"task": "tracking"},
)
