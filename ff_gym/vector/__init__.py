"""N floating platforms stepped at once with array operations (the batched simulator).

- `FloatingPlatformVectorEnv`: every task's env for N platforms, through
  ``gym.make_vec(ID, num_envs=N, vectorization_mode="vector_entry_point")`` for each id of
  `ff_gym.TASK_IDS`.

The pymunk env stays the reference implementation; tests/ff_gym/vector/test_vector.py
(the physics, sensors and learning stack), tests/ff_gym/vector/test_vector_tasks.py
(every task), tests/ff_gym/vector/test_vector_sensors.py (the pose schedule and the
IMU) and tests/ff_gym/vector/test_vector_inertial.py (the inertial filter and the
learning stack on it) hold the two against each other.
"""

from ff_gym.vector.env import FloatingPlatformVectorEnv

__all__ = ["FloatingPlatformVectorEnv"]
