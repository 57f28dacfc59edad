"""The evaluation's mean action (`expected_action`) against Monte Carlo, for Brax's
tanh-normal and rl_games' clipped Gaussian, and the policy names' one list."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training import distribution

from fars_jax.ppo import gaussian
from fars_jax.ppo.evaluate import EVAL_POLICIES, check_policy, expected_action


@pytest.mark.parametrize(
    "dist",
    [distribution.NormalTanhDistribution(4), gaussian.GaussianDistribution(4)],
    ids=["tanh_normal", "normal"],
)
def test_expected_action_is_the_mean_of_the_squashed_samples(dist):
    k_loc, k_scale, k_noise = jax.random.split(jax.random.PRNGKey(0), 3)
    loc = 1.5 * jax.random.normal(k_loc, (8, 4))  # means in and beyond [-1, 1]
    raw = jax.random.uniform(k_scale, (8, 4), minval=-1.0, maxval=1.0)
    if isinstance(dist, gaussian.GaussianDistribution):
        raw = 0.1 + jnp.abs(raw)  # its std parameter is the std itself
    logits = jnp.concatenate([loc, raw], axis=-1)
    mean = expected_action(dist, logits)
    normal = dist.create_dist(logits)
    x = normal.loc + normal.scale * jax.random.normal(k_noise, (200_000, 8, 4))
    monte_carlo = jnp.mean(jnp.clip(dist.postprocess(x), -1.0, 1.0), axis=0)
    np.testing.assert_allclose(mean, monte_carlo, atol=5e-3)
    # the mean action is not the mode where the noise is wide: tanh(loc) differs
    mode = jnp.clip(dist.postprocess(normal.loc), -1.0, 1.0)
    assert float(jnp.max(jnp.abs(mean - mode))) > 0.05


def test_unknown_policy_names_the_valid_ones():
    assert EVAL_POLICIES[0] == "mode"  # fars-eval's default, the protocol's
    with pytest.raises(ValueError, match="valid: mode, mean, sample"):
        check_policy("median")
