"""ff-gym: Gymnasium environments of air-bearing floating platforms (ESA's REACSA by default).

`gym.make("FloatingPlatform-v0")` after `import ff_gym`; see `ff_gym.env` for the contract.
"""

from gymnasium.envs.registration import register

from ff_gym.env import FloatingPlatformEnv, RewardWeights
from ff_gym.model import PlatformModel
from ff_gym.params import PlatformParams, load_platform
from ff_gym.tasks.docking import PROBE_OVERRIDES

__all__ = [
    "TASK_IDS",
    "UNBATCHED_TASKS",
    "FloatingPlatformEnv",
    "PlatformModel",
    "PlatformParams",
    "RewardWeights",
    "load_platform",
]

# One id per task (`ff_gym.tasks.TASKS`); each task's time limit is the env's, in seconds
# (`ff_gym.tasks.Task.episode_s`, or the episode's course's).
TASK_IDS = {
    "FloatingPlatform-v0": "goal",
    "FloatingPlatformPosition-v0": "position",
    "FloatingPlatformStabilize-v0": "stabilize",
    "FloatingPlatformHold-v0": "hold",
    "FloatingPlatformWaypoints-v0": "waypoints",
    "FloatingPlatformPoses-v0": "poses",
    "FloatingPlatformObstacles-v0": "obstacles",
    "FloatingPlatformTracking-v0": "tracking",
    "FloatingPlatformVelocity-v0": "velocity",
    "FloatingPlatformDock-v0": "dock",
    "FloatingPlatformDebris-v0": "debris",
}
UNBATCHED_TASKS = ("dock", "debris")  # the batched simulator (`ff_gym.vector`): no other bodies
# The docking tasks' REACSA carries a probe (`ff_gym.tasks.docking.PROBE_OVERRIDES`).
_TASK_KWARGS = {task: {"platform_overrides": PROBE_OVERRIDES} for task in UNBATCHED_TASKS}
for _id, _task in TASK_IDS.items():
    register(
        id=_id,
        entry_point="ff_gym.env:FloatingPlatformEnv",
        vector_entry_point=None
        if _task in UNBATCHED_TASKS
        else "ff_gym.vector.env:FloatingPlatformVectorEnv",
        kwargs={"task": _task, **_TASK_KWARGS.get(_task, {})},
    )
