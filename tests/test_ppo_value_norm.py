"""rl_games' value normalisation (``value_normalization=True``,
`fars_jax.ppo.value_norm`): the statistics, the loss, training and its refusals."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.agents.ppo import losses as brax_losses
from conftest import (
    LOSS_KWARGS,
    assert_learned_the_probe,
    probe_config,
    probe_minibatch,
    train_probe,
)

from fars_jax.ppo.config import PPOConfig
from fars_jax.ppo.loss import ppo_loss
from fars_jax.ppo.probe import TargetProbe
from fars_jax.ppo.train import Trainer, make_train
from fars_jax.ppo.value_norm import VALUE_METRICS, VALUE_STD_EPS

VALUE_NORM = dataclasses.replace(
    probe_config(), value_normalization=True, discount=0.9, num_envs=16
)


def _reference_values_and_returns(trainer, state, data):
    """The behaviour critic's raw values and Brax's GAE returns of folded data."""
    out = trainer.networks.value_network.apply(
        state.normalizer, state.params.value, data.observation
    )
    last = trainer.networks.value_network.apply(
        state.normalizer, state.params.value, data.next_observation[-1]
    )
    stats = state.value_stats
    values, last = (np.clip(x, -5, 5) * stats.std + stats.mean for x in (out, last))
    cfg = trainer.config
    returns, _ = brax_losses.compute_gae(
        truncation=data.extras["state_extras"]["truncation"],
        termination=1 - data.discount,
        rewards=data.reward,
        values=jnp.asarray(values),
        bootstrap_value=jnp.asarray(last),
        lambda_=cfg.gae_lambda,
        discount=cfg.discount,
    )
    return np.asarray(values), np.asarray(returns)


def test_statistics_are_those_of_the_values_then_the_returns_of_every_iteration():
    """Each update takes in the behaviour critic's values and Brax's GAE returns
    (rl_games' prepare_dataset); two iterations' updates equal the mean and std of
    all four arrays at once (Welford), the std with rl_games' epsilon."""
    trainer = Trainer(VALUE_NORM, TargetProbe(episode_length=5))
    state = trainer.init(jax.random.PRNGKey(0), 0)
    # a critic that is not ~0 everywhere, so values and returns differ
    state = state.replace(
        params=state.params.replace(
            value=jax.tree.map(
                lambda p: p + 0.3 * jax.random.normal(jax.random.PRNGKey(3), p.shape),
                state.params.value,
            )
        )
    )
    samples = []
    for seed in (1, 2):
        _, _, _, data, _, _ = trainer._rollout(state, jax.random.PRNGKey(seed))
        folded = trainer._bootstrap_truncation(state, data)  # [T, N]
        samples += _reference_values_and_returns(trainer, state, folded)
        _, value_stats = trainer._update_batch(state, data)
        state = state.replace(value_stats=value_stats)
    pooled = np.concatenate([s.ravel() for s in samples])
    assert np.std(samples[0]) > 0.05 and not np.allclose(samples[0], samples[1])
    stats = state.value_stats
    assert float(stats.mean) == pytest.approx(pooled.mean(), rel=1e-4, abs=1e-5)
    want = np.sqrt(pooled.var() + VALUE_STD_EPS)
    assert float(stats.std) == pytest.approx(want, rel=1e-4)


def test_loss_is_brax_loss_of_the_critic_in_normalised_units():
    """With statistics (mean m, std s), a critic whose output is (V - m) / s (its last
    layer rescaled) gives Brax's loss of the raw critic V: the same policy loss,
    entropy, KL and actor gradient (GAE sees V), and the value loss / s^2 (it
    regresses (targets - m) / s). Wrong-way (de)normalisation fails this."""
    cfg = dataclasses.replace(VALUE_NORM, num_envs=8, horizon=16)
    trainer, state, data = probe_minibatch(cfg)
    params = jax.tree_util.tree_map(
        lambda p: p + 0.05 * jax.random.normal(jax.random.PRNGKey(2), p.shape),
        state.params,
    )
    m, s = 0.7, 2.0
    stats = state.value_stats.replace(mean=jnp.float32(m), std=jnp.float32(s))
    layers = params.value["params"]
    last = max(layers, key=lambda n: int(n.split("_")[-1]))
    scaled = {
        "kernel": layers[last]["kernel"] / s,
        "bias": (layers[last]["bias"] - m) / s,
    }
    normalised = params.replace(value={"params": {**layers, last: scaled}})
    kwargs = LOSS_KWARGS
    args = (state.normalizer, data, jax.random.PRNGKey(3), trainer.networks)

    def ours(p):
        return ppo_loss(p, *args, **kwargs, value_stats=stats)

    def brax(p):
        return brax_losses.compute_ppo_loss(p, *args, **kwargs)

    (_, m1), g1 = jax.value_and_grad(ours, has_aux=True)(normalised)
    (_, m2), g2 = jax.value_and_grad(brax, has_aux=True)(params)
    for k in ("policy_loss", "entropy_loss", "kl_mean"):
        np.testing.assert_allclose(float(m1[k]), float(m2[k]), rtol=1e-4, atol=1e-6)
    assert float(m2["v_loss"]) > 1e-3
    np.testing.assert_allclose(float(m1["v_loss"]), float(m2["v_loss"]) / s**2, 1e-4)
    actor = (jax.tree.leaves(g.policy) for g in (g1, g2))
    for a, b in zip(*actor, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-3, atol=1e-6)
    # without the statistics the same critic is read as raw values: another loss
    (_, m3), _ = jax.value_and_grad(
        lambda p: ppo_loss(p, *args, **kwargs), has_aux=True
    )(normalised)
    assert abs(float(m3["policy_loss"]) - float(m2["policy_loss"])) > 1e-4


def test_value_normalisation_learns_the_probe_and_logs_its_statistics():
    cfg = dataclasses.replace(VALUE_NORM, num_envs=64)
    final, metrics = train_probe(cfg)
    assert_learned_the_probe(metrics["reward/total"])
    mean, std = (np.asarray(metrics[k]) for k in VALUE_METRICS)
    # returns of ~1 a step at discount 0.9 approach 10: the statistics follow them
    assert np.all(np.isfinite(mean)) and np.all(std > 0)
    assert np.all(mean[:, -1] > mean[:, 0])
    assert np.all(np.asarray(final.value_stats.mean) == mean[:, -1])
    # raw values would not carry the metrics
    raw = dataclasses.replace(cfg, value_normalization=False, iterations=1)
    plain = make_train(raw, TargetProbe())
    _, plain_metrics = jax.jit(plain)(jax.random.PRNGKey(0))
    assert not set(VALUE_METRICS) & set(plain_metrics)


def test_brax_scan_is_refused_with_value_normalisation():
    with pytest.raises(ValueError, match="value_normalization=true needs gae=prefix"):
        PPOConfig(value_normalization=True, gae="brax_scan")
    # a folder's config from before the field trained with raw values
    old = PPOConfig().to_dict()
    del old["value_normalization"]
    assert PPOConfig.from_dict(old).value_normalization is False
