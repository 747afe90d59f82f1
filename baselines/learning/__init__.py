"""RL on stable-baselines3: the training config, the algorithms, training, saved agents.

The shipped agents are the folders of `SHIPPED_AGENTS` (``agents/NAME/``).
"""

from pathlib import Path

SHIPPED_AGENTS = Path(__file__).parent / "agents"  # name/ -> model.zip, vecnormalize.pkl, ...
