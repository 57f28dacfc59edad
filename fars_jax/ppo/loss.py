"""The PPO loss: Brax's ``compute_ppo_loss`` with GAE as a prefix scan.

Term for term Brax 0.14's loss (clipped surrogate on normalised advantages, value
MSE against GAE targets recomputed with the current critic, tanh-normal entropy bonus,
KL of the pre-tanh Gaussians for the adaptive learning rate), with two changes that do
not alter its value: GAE goes through ``fars_jax.ppo.gae.compute_gae`` (no ``T``-step
loop; why in that module), and only the metrics the trainer logs are returned.
``tests/test_ppo_core.py`` checks loss, metrics and gradients against Brax's.
Two options leave Brax's loss (both off by default): rl_games' bounds loss
(``bounds_loss_coef``) and value normalisation (``value_stats``,
``tests/test_ppo_value_norm.py``).

With ``env_axis`` (a run's envs sharded over devices, ``fars_jax.ppo.shard_envs``)
the minibatch is this device's share of the columns of a global one: the advantages
are normalised with the global mean and std, and the entropy's sample uses this
device's slice of the global minibatch's noise. The returned loss and metrics are
still this device's means (the trainer averages them and the gradients across
devices, which is the global mean as every device holds equally many envs).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from brax.training import types
from brax.training.agents.ppo import losses as brax_losses
from brax.training.agents.ppo import networks as ppo_networks

from fars_jax.ppo.gae import compute_gae
from fars_jax.ppo.value_norm import denormalize_value, normalize_value


def ppo_loss(
    params: brax_losses.PPONetworkParams,
    normalizer_params: Any,
    data: types.Transition,
    rng: jax.Array,
    ppo_network: ppo_networks.PPONetworks,
    entropy_cost: float,
    discounting: float,
    reward_scaling: float,
    gae_lambda: float,
    clipping_epsilon: float,
    normalize_advantage: bool,
    vf_coefficient: float,
    env_axis: str | None = None,
    bounds_loss_coef: float = 0.0,
    value_stats: Any = None,
    noise_scale: Any = None,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Scalar loss and metrics for a minibatch ``data`` with leading dims [B, T]
    (extras: ``state_extras.truncation``, ``policy_extras.raw_action``,
    ``log_prob`` and ``distribution_params``, as Brax's loss needs). ``env_axis``:
    the mesh axis the minibatch's B envs are split over (None: all here).
    ``bounds_loss_coef``: weight of rl_games' bounds loss on the policy mean
    (`fars_jax.ppo.gaussian.bounds_loss`; 0, Brax's loss, leaves it out).
    ``value_stats``: rl_games' value normalisation (`fars_jax.ppo.value_norm`): the
    critic's outputs are denormalised for GAE and regressed on the normalised
    targets (None, Brax's loss: raw values). ``noise_scale``: the factor the
    behaviour policy's std had (`scale_policy_noise`; None, Brax's loss: the
    network's std)."""
    dist = ppo_network.parametric_action_distribution
    data = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), data)  # [T, B]
    logits = ppo_network.policy_network.apply(
        normalizer_params, params.policy, data.observation
    )
    if noise_scale is not None:
        logits = scale_policy_noise(logits, noise_scale)
    value_apply = ppo_network.value_network.apply
    baseline = value_apply(normalizer_params, params.value, data.observation)
    bootstrap = value_apply(normalizer_params, params.value, data.next_observation[-1])
    output = baseline  # the critic's own units, which the value loss regresses
    if value_stats is not None:
        baseline = denormalize_value(baseline, value_stats)
        bootstrap = denormalize_value(bootstrap, value_stats)

    rewards = data.reward * reward_scaling
    truncation = data.extras["state_extras"]["truncation"]
    termination = (1 - data.discount) * (1 - truncation)
    vs, advantages = compute_gae(
        truncation, termination, rewards, baseline, bootstrap, gae_lambda, discounting
    )
    if normalize_advantage and env_axis is None:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    elif normalize_advantage:  # two passes, as jnp.std: the global mean, then spread
        mean = jax.lax.pmean(advantages.mean(), env_axis)
        std = jnp.sqrt(jax.lax.pmean(jnp.mean(jnp.square(advantages - mean)), env_axis))
        advantages = (advantages - mean) / (std + 1e-8)

    log_prob = dist.log_prob(logits, data.extras["policy_extras"]["raw_action"])
    rho = jnp.exp(log_prob - data.extras["policy_extras"]["log_prob"])
    clipped = jnp.clip(rho, 1 - clipping_epsilon, 1 + clipping_epsilon)
    policy_loss = -jnp.mean(jnp.minimum(rho * advantages, clipped * advantages))
    if value_stats is not None:
        vs = normalize_value(vs, value_stats)
    v_loss = jnp.mean(jnp.square(vs - output)) * 0.5 * vf_coefficient
    if env_axis is None:
        entropy = dist.entropy(logits, rng)
    else:
        entropy = _sharded_entropy(dist, logits, rng, env_axis)
    entropy_loss = -entropy_cost * jnp.mean(entropy)
    total = policy_loss + v_loss + entropy_loss
    if bounds_loss_coef:  # a static 0 compiles Brax's loss exactly
        from fars_jax.ppo.gaussian import bounds_loss

        total = total + bounds_loss_coef * bounds_loss(logits)

    old_logits = data.extras["policy_extras"]["distribution_params"]
    return total, {
        "total_loss": total,
        "policy_loss": policy_loss,
        "v_loss": v_loss,
        "entropy_loss": entropy_loss,
        "kl_mean": policy_kl(ppo_network, logits, old_logits),
        "policy_dist_mean_std": jnp.mean(dist.create_dist(logits).scale),
    }


BRAX_MIN_STD = 0.001
"""The std floor of Brax's ``NormalTanhDistribution`` (its default, which
``make_ppo_networks`` keeps): scale = (softplus(raw) + min_std) * var_scale."""


def scale_policy_noise(logits: jax.Array, factor: Any) -> jax.Array:
    """Tanh-normal logits [..., 2A] (mean, raw scale) whose Gaussian std is
    ``factor`` times that of ``logits`` (the mean unchanged): the raw half becomes
    softplus^-1(factor * (softplus(raw) + min_std) - min_std). The std never falls
    under Brax's floor ``BRAX_MIN_STD * var_scale`` (where factor * std would)."""
    loc, raw = jnp.split(logits, 2, axis=-1)
    target = factor * (jax.nn.softplus(raw) + BRAX_MIN_STD) - BRAX_MIN_STD
    target = jnp.maximum(target, 1e-6)
    # softplus^-1(y) = y + log(1 - exp(-y)), stable for small and large y
    return jnp.concatenate([loc, target + jnp.log(-jnp.expm1(-target))], axis=-1)


def policy_kl(
    ppo_network: ppo_networks.PPONetworks, new_logits: jax.Array, old_logits: jax.Array
) -> jax.Array:
    """Mean KL(old || new) of the pre-tanh Gaussians, as Brax's loss reports it
    (``new_logits``, ``old_logits``: [..., 2 * action_size]; Brax's KL adds
    ``log(1 + 1e-5)`` per action dimension, so identical logits give ~4e-5)."""
    dist = ppo_network.parametric_action_distribution
    new, old = dist.create_dist(new_logits), dist.create_dist(old_logits)
    return jnp.mean(new.kl_divergence(old))


def own_slice(x: jax.Array, axis_name: str, axis: int = 0) -> jax.Array:
    """This device's equal part of ``x`` along ``axis``, the ``axis_index``-th of
    ``axis_size(axis_name)`` (for arrays every device computes whole, e.g. the noise
    of all envs, so that an env's draw does not depend on the device count)."""
    size = x.shape[axis] // jax.lax.axis_size(axis_name)
    start = jax.lax.axis_index(axis_name) * size
    return jax.lax.dynamic_slice_in_dim(x, start, size, axis)


def sharded_sample(
    normal: Any, key: jax.Array, axis_name: str, axis: int = 0
) -> jax.Array:
    """A sample of the Gaussian ``normal`` (Brax's ``_NormalDistribution``) whose
    ``axis`` is this device's part of a global one ``axis_size(axis_name)`` times as
    long: the noise is drawn for the global shape and sliced (`own_slice`), so it
    equals the unsharded draw."""
    shape = list(normal.loc.shape)
    shape[axis] *= jax.lax.axis_size(axis_name)
    noise = own_slice(jax.random.normal(key, tuple(shape)), axis_name, axis)
    return noise * normal.scale + normal.loc  # as _NormalDistribution.sample


def _sharded_entropy(
    dist: Any, logits: jax.Array, rng: jax.Array, env_axis: str
) -> jax.Array:
    """Brax's ``NormalTanhDistribution.entropy`` (Gaussian entropy plus the tanh
    log-Jacobian at one sample) on logits [T, b, 2A] that are this device's columns
    of a global [T, b * devices, 2A], with the global draw (`sharded_sample`)."""
    normal = dist.create_dist(logits)
    sample = sharded_sample(normal, rng, env_axis, axis=1)
    entropy = normal.entropy() + dist._postprocessor.forward_log_det_jacobian(sample)
    return jnp.sum(entropy, axis=-1)
