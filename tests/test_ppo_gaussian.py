"""rl_games' policy parameterisation (``policy_distribution="normal"``): a Gaussian
with a state-independent log std, no squashing, and the bounds loss."""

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
from fars_jax.ppo.gaussian import BOUND, GaussianDistribution, bounds_loss
from fars_jax.ppo.loss import ppo_loss
from fars_jax.ppo.probe import TargetProbe
from fars_jax.ppo.train import Trainer

NORMAL = probe_config(policy_distribution="normal", init_action_std=0.5)


def test_std_is_one_parameter_the_same_in_every_state():
    trainer = Trainer(NORMAL, TargetProbe())
    state = trainer.init_runs(jax.random.PRNGKey(0)[None], jnp.array([0]))
    one = jax.tree_util.tree_map(lambda a: a[0], state)
    layers = one.params.policy["params"]
    assert set(layers) == {"hidden_0", "hidden_1", "hidden_2", "log_std"}
    np.testing.assert_allclose(np.asarray(layers["log_std"]), np.log(0.5), rtol=1e-6)
    obs = jax.random.normal(jax.random.PRNGKey(1), (5, 3)) * 3.0
    logits = trainer.networks.policy_network.apply(
        one.normalizer, one.params.policy, obs
    )
    assert logits.shape == (5, 4)  # (mean, std) of 2 actions
    np.testing.assert_allclose(np.asarray(logits[:, 2:]), 0.5, rtol=1e-6)
    # the output layer starts scaled by policy_last_layer_scale: mean near 0 (hover)
    assert float(jnp.max(jnp.abs(logits[:, :2]))) < 0.1
    # no squashing: samples leave [-1, 1] (the env clips); the mode is the mean
    action, extras = trainer.policy(one, deterministic=False)(
        jnp.zeros((4096, 3)), jax.random.PRNGKey(2)
    )
    assert float(jnp.std(action)) == pytest.approx(0.5, rel=0.05)
    np.testing.assert_array_equal(np.asarray(action), np.asarray(extras["raw_action"]))


def test_bounds_loss_known_answer():
    logits = jnp.array([[1.2, -1.5, 0.5, 1.0, 1.0, 1.0]])  # means 1.2, -1.5, 0.5
    assert float(bounds_loss(logits)) == pytest.approx(0.1**2 + 0.4**2, rel=1e-5)
    inside = jnp.array([[BOUND, -BOUND, 0.0, 9.0, 9.0, 9.0]])
    assert float(bounds_loss(inside)) == 0.0  # the std half never counts


def test_gaussian_log_prob_and_kl_are_the_plain_normal_ones():
    dist = GaussianDistribution(2)
    logits = jnp.array([[0.3, -0.2, 0.5, 2.0]])
    x = jnp.array([[1.0, 0.0]])
    expected = sum(
        -0.5 * ((xi - m) / s) ** 2 - np.log(s) - 0.5 * np.log(2 * np.pi)
        for xi, m, s in ((1.0, 0.3, 0.5), (0.0, -0.2, 2.0))
    )
    assert float(dist.log_prob(logits, x)[0]) == pytest.approx(expected, rel=1e-5)
    assert float(dist.postprocess(x)[0, 0]) == 1.0  # no tanh


def test_bounds_loss_enters_the_total_with_its_weight():
    """ppo_loss with bounds_loss_coef c equals Brax's loss plus c times the bounds
    loss of the minibatch's policy means (here pushed out of range), on a real
    rollout of the Gaussian policy."""
    cfg = dataclasses.replace(NORMAL, num_envs=8, num_minibatches=2, discount=0.9)
    trainer, state, data = probe_minibatch(cfg)
    layers = state.params.policy["params"]
    last = dict(layers["hidden_2"], bias=layers["hidden_2"]["bias"] + 3.0)
    params = state.params.replace(policy={"params": {**layers, "hidden_2": last}})
    args = (params, state.normalizer, data, jax.random.PRNGKey(3), trainer.networks)
    with_c, _ = ppo_loss(*args, **LOSS_KWARGS, bounds_loss_coef=0.5)
    brax, _ = brax_losses.compute_ppo_loss(*args, **LOSS_KWARGS)
    logits = trainer.networks.policy_network.apply(
        state.normalizer, params.policy, jnp.swapaxes(data.observation, 0, 1)
    )
    b = float(bounds_loss(logits))
    assert b > 1.0  # means near 3: well outside +-1.1
    assert float(with_c) == pytest.approx(float(brax) + 0.5 * b, rel=1e-5)


def test_normal_policy_learns_the_probe():
    _, metrics = train_probe(NORMAL)
    assert_learned_the_probe(metrics["reward/total"])
    std = np.asarray(metrics["policy_std"])
    assert np.all(np.isfinite(std)) and std[0, 0] == pytest.approx(0.5, rel=0.05)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="policy_distribution.*tanh_normal.*normal"):
        PPOConfig(policy_distribution="beta")
    with pytest.raises(ValueError, match="init_action_std must be > 0"):
        PPOConfig(policy_distribution="normal", init_action_std=0.0)
    with pytest.raises(ValueError, match="bounds_loss_coef must be >= 0"):
        PPOConfig(bounds_loss_coef=-1.0)
    with pytest.raises(ValueError, match="brax_scan.*without the bounds loss"):
        PPOConfig(policy_distribution="normal", gae="brax_scan")
    PPOConfig(policy_distribution="normal", gae="brax_scan", bounds_loss_coef=0.0)
    # a folder's config from before the field trained the tanh-normal policy
    old = PPOConfig().to_dict()
    for name in ("policy_distribution", "init_action_std", "bounds_loss_coef"):
        del old[name]
    assert PPOConfig.from_dict(old).policy_distribution == "tanh_normal"


def test_export_flies_the_gaussian_mean_clipped(tmp_path):
    """fars-export of rl_games' Gaussian: ONNX and numpy give the JAX policy's mode
    clipped to [-1, 1] (what the env applies), within 1e-5; the std is not part of
    the deterministic policy."""
    from fars_jax.export import load_npz, load_policy, policy_weights, save

    trainer = Trainer(NORMAL, TargetProbe())
    state = trainer.init(jax.random.PRNGKey(0), 0)
    params = jax.tree_util.tree_map(
        lambda p: p + 0.1 * jax.random.normal(jax.random.PRNGKey(1), p.shape),
        state.params,
    )
    layers = params.policy["params"]  # a mean offset, so that some actions clip
    last = dict(layers["hidden_2"], bias=layers["hidden_2"]["bias"] + 0.9)
    params = params.replace(policy={"params": {**layers, "hidden_2": last}})
    state = state.replace(params=params)
    obs = np.random.default_rng(0).normal(size=(1000, 3)).astype(np.float32) * 3
    mode = np.asarray(trainer.policy(state)(jnp.asarray(obs), jax.random.key(0))[0])
    want = np.clip(mode, -1.0, 1.0)
    assert np.abs(mode).max() > 1.0  # some means lie outside: the clip matters
    weights = policy_weights(trainer, state, {"note": "test"})
    assert weights.output == "clip" and weights.action_size == 2
    for fmt in ("npz", "onnx"):
        path = tmp_path / f"p.{fmt}"
        save(weights, path, fmt)
        np.testing.assert_allclose(load_policy(path)(obs), want, atol=1e-5, rtol=0)
    assert load_npz(tmp_path / "p.npz").output == "clip"
