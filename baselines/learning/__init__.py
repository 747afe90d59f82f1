"""RL on stable-baselines3: the training config (`config`), one registry entry per algorithm
(`algorithms`), training (`train`, `data_parallel`, `sb3_vector_env`), saved agents (`agent`).

The shipped agents are the folders of `SHIPPED_AGENTS` (``agents/NAME/``). All but
`sb3_vector_env` import without the rl extra (SB3, torch), which a training or an agent
imports when it runs.
"""

from pathlib import Path

SHIPPED_AGENTS = Path(__file__).parent / "agents"  # name/ -> model.zip, vecnormalize.pkl, ...
