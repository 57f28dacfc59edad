"""A probe environment with a known optimum, to test that the learner learns.

``TargetProbe``: each episode draws targets ``x ~ U(-0.8, 0.8)^A``; the observation is
the current target and the reward ``1 - mean((a - s x)^2)`` per step, where ``s`` is +1
for reward formulation 0 and -1 for formulation 1 (so vmapped formulations must learn
different policies). The optimal return per step is exactly 1. Episodes are truncated
after ``episode_length`` steps and auto-reset, as the racing env does.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from brax.envs.base import State


@dataclasses.dataclass(frozen=True)
class TargetProbe:
    action_size: int = 2
    episode_length: int = 16
    reward_index: jax.Array | int = 0

    @property
    def observation_size(self) -> int:
        return self.action_size + 1

    def with_reward(self, index: jax.Array | int) -> TargetProbe:
        return dataclasses.replace(self, reward_index=index)

    def _obs(self, target: jax.Array, steps: jax.Array) -> jax.Array:
        return jnp.concatenate([target, (steps / self.episode_length)[None]])

    def reset(self, key: jax.Array) -> State:
        key, k = jax.random.split(key)
        target = jax.random.uniform(k, (self.action_size,), minval=-0.8, maxval=0.8)
        steps = jnp.zeros((), jnp.float32)
        zero = jnp.zeros((), jnp.float32)
        info = {"target": target, "steps": steps, "rng": key, "truncation": zero}
        return State(
            pipeline_state=None,
            obs=self._obs(target, steps),
            reward=zero,
            done=zero,
            metrics={"reward/total": zero, "success": zero},
            info=info,
        )

    def step(self, state: State, action: jax.Array) -> State:
        sign = jnp.where(jnp.asarray(self.reward_index) == 1, -1.0, 1.0)
        target = state.info["target"]
        reward = 1.0 - jnp.mean((action - sign * target) ** 2)
        steps = state.info["steps"] + 1.0
        done = (steps >= self.episode_length).astype(jnp.float32)
        success = (jnp.max(jnp.abs(action - sign * target)) < 0.1).astype(jnp.float32)
        fresh = self.reset(state.info["rng"])
        keep = {"target": target, "steps": steps, "rng": state.info["rng"]}
        info = jax.tree_util.tree_map(
            lambda r, k: jnp.where(done > 0, r, k),
            {k: fresh.info[k] for k in keep},
            keep,
        )
        info["truncation"] = done
        obs = jnp.where(done > 0, fresh.obs, self._obs(target, steps))
        metrics = {"reward/total": reward, "success": success}
        return State(None, obs, reward, done, metrics, info)
