"""PPO on Brax's components: one jitted program trains many (seed, reward) runs.

from fars_jax.ppo import PPOConfig, Trainer, make_train, preset
"""

from fars_jax.ppo.config import PRESETS, PPOConfig, preset
from fars_jax.ppo.train import RunState, Trainer, make_train

__all__ = ["PRESETS", "PPOConfig", "RunState", "Trainer", "make_train", "preset"]
