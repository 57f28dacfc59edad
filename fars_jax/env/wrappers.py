"""Training wrappers. Brax's AutoResetWrapper restores a cached first state (the track
would never change), so this one draws a new track and start state on every reset."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from brax.envs import base as brax_base


class AutoReset(brax_base.Wrapper):
    """Resets done environments with a fresh track and start state.

    After a terminal step (done == 1) the returned state holds the *reset* obs,
    pipeline_state and info, but the *terminal step's* reward, done and metrics, and
    the terminal step's info["truncation"] (so PPO can still tell a time limit from a
    crash).

    Two ways to step:

    - ``step(state, action)``, the Brax API: the reset state is drawn from a key split
      from info["rng"]. Under ``vmap`` that reset is computed for every env on every
      step and selected where an episode ended (``where`` cannot skip work).
    - ``step_from(state, action, fresh)``: the caller supplies the reset state. The
      trainer draws one ``fresh`` per env per rollout (``vmap(reset)`` once per
      ``horizon`` steps) and passes it to every step of that rollout: an env whose
      episode ends twice within one rollout restarts from the same track and start
      both times (early in training only; episodes soon outlast a rollout).
      ``batched_step`` builds that stepper.
    """

    def reset(self, rng: jax.Array) -> brax_base.State:
        return self.env.reset(rng)

    def with_reward(self, reward) -> AutoReset:
        """AutoReset around `env.with_reward(reward)` (stays wrapped)."""
        return AutoReset(self.env.with_reward(reward))

    def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
        rng, sub = jax.random.split(state.info["rng"])
        state = state.replace(info={**state.info, "rng": rng})
        return self.step_from(state, action, self.env.reset(sub))

    def step_from(
        self, state: brax_base.State, action: jax.Array, fresh: brax_base.State
    ) -> brax_base.State:
        """``step``, restarting a finished episode from ``fresh`` (a reset state)."""
        state = self.env.step(state, action)
        done = state.done > 0.5

        def sel(a, b):
            return jnp.where(done, a, b)

        pipeline_state = jax.tree.map(sel, fresh.pipeline_state, state.pipeline_state)
        obs = sel(fresh.obs, state.obs)
        info = jax.tree.map(sel, fresh.info, state.info)
        info["truncation"] = state.info["truncation"]
        return state.replace(pipeline_state=pipeline_state, obs=obs, info=info)


def batched_step(
    env: Any,
    key: jax.Array,
    num_envs: int,
    select: Callable[[jax.Array], jax.Array] | None = None,
) -> Callable[[brax_base.State, jax.Array], brax_base.State]:
    """The step of ``num_envs`` batched envs for one rollout.

    For an env with ``step_from`` (AutoReset) it draws the rollout's reset states once,
    from ``key``, and every call restarts finished episodes from them; any other env
    is stepped with ``vmap(env.step)`` (``key`` unused). ``select`` maps the
    ``num_envs`` reset keys to those of the envs stepped here (a device's share when
    a run's envs are sharded; None: all).

    Returns:
        ``(state [N], action [N, A]) -> state [N]``.
    """
    if not hasattr(env, "step_from"):
        return jax.vmap(env.step)
    keys = jax.random.split(key, num_envs)
    spare = jax.vmap(env.reset)(keys if select is None else select(keys))

    def step(state: brax_base.State, action: jax.Array) -> brax_base.State:
        return jax.vmap(env.step_from)(state, action, spare)

    return step
