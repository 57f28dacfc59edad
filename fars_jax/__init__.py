"""fars_jax: fuzzy-logic adaptive reward shaping for PPO drone racing in JAX + MJX."""

__version__ = "0.1.0"
