"""rl_games' policy parameterisation for ``PPOConfig.policy_distribution = "normal"``.

rl_games' ``continuous_a2c_logstd`` with ``fixed_sigma`` (the paper's PPO, through
IsaacLab): a Gaussian whose mean is the MLP's output and whose log std is one
parameter per action dimension, the same in every state, starting at
``log(init_action_std)``; samples are not squashed (the env clips actions to [-1, 1]),
and a bounds loss keeps the mean inside that range (`bounds_loss`).

The network's output keeps the array interface of Brax's tanh-normal logits,
``[..., 2 * action_size]`` = (mean, std), so rollouts, the loss, the KL and the
checkpoints treat both alike. The MLP's layers are named as Brax's (``hidden_<i>``),
beside the parameter ``log_std``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
from brax.training import distribution, networks, types
from flax import linen

BOUND = 1.1
"""rl_games' ``soft_bound``: the bounds loss is zero while every mean lies within
+-BOUND."""


class GaussianPolicy(linen.Module):
    """Observation -> (mean, std) concatenated, [..., 2 * layer_sizes[-1]]."""

    layer_sizes: Sequence[int]  # hidden sizes, then action_size
    activation: Callable[[jax.Array], jax.Array]
    init_std: float
    kernel_init: Any = jax.nn.initializers.lecun_uniform()

    @linen.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        last = len(self.layer_sizes) - 1
        for i, size in enumerate(self.layer_sizes):
            x = linen.Dense(size, name=f"hidden_{i}", kernel_init=self.kernel_init)(x)
            if i < last:
                x = self.activation(x)
        log_std = self.param(
            "log_std",
            lambda key: jnp.full((self.layer_sizes[-1],), jnp.log(self.init_std)),
        )
        return jnp.concatenate([x, jnp.broadcast_to(jnp.exp(log_std), x.shape)], -1)


def policy_network(
    observation_size: int,
    action_size: int,
    preprocess_observations_fn: types.PreprocessObservationFn,
    hidden_layer_sizes: Sequence[int],
    activation: Callable[[jax.Array], jax.Array],
    init_std: float,
) -> networks.FeedForwardNetwork:
    """Brax's ``make_policy_network`` with `GaussianPolicy` as the module."""
    module = GaussianPolicy(
        layer_sizes=[*hidden_layer_sizes, action_size],
        activation=activation,
        init_std=init_std,
    )

    def apply(processor_params, policy_params, obs):
        obs = preprocess_observations_fn(obs, processor_params)
        return module.apply(policy_params, obs)

    def init(key):
        return module.init(key, jnp.zeros((1, observation_size)))

    return networks.FeedForwardNetwork(init=init, apply=apply)


class GaussianDistribution(distribution.ParametricDistribution):
    """A Gaussian with no squashing, parameters [..., 2A] = (mean, std)."""

    def __init__(self, event_size: int) -> None:
        super().__init__(
            param_size=2 * event_size,
            postprocessor=distribution.IdentityPostprocessor(),
            event_ndims=1,
            reparametrizable=True,
        )

    def create_dist(self, parameters: jax.Array):
        loc, scale = jnp.split(parameters, 2, axis=-1)
        return distribution._NormalDistribution(loc=loc, scale=scale)


def bounds_loss(logits: jax.Array) -> jax.Array:
    """rl_games' bounds loss on the means of ``logits`` [..., 2A]: the mean over
    samples of ``sum_a relu(mu_a - BOUND)^2 + relu(-BOUND - mu_a)^2``."""
    mu = jnp.split(logits, 2, axis=-1)[0]
    high = jnp.square(jnp.maximum(mu - BOUND, 0.0))
    low = jnp.square(jnp.minimum(mu + BOUND, 0.0))
    return jnp.mean(jnp.sum(high + low, axis=-1))
