"""N floating platforms stepped at once with array operations (the batched simulator).

- `FloatingPlatformVectorEnv`: `FloatingPlatform-v0` for N platforms, through
  ``gym.make_vec("FloatingPlatform-v0", num_envs=N, vectorization_mode="vector_entry_point")``.

The pymunk env stays the reference implementation; tests/ff_gym/vector/test_vector.py holds the two
against each other.
"""

from ff_gym.vector.env import FloatingPlatformVectorEnv

__all__ = ["FloatingPlatformVectorEnv"]
