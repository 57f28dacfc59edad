"""GAE as a parallel prefix scan (``jax.lax.associative_scan``).

Brax's ``compute_gae`` runs the backward recursion ``acc_t = delta_t + c_t acc_{t+1}``
as a ``lax.scan`` of ``T`` steps. PPO recomputes it in every minibatch loss (20 times
an iteration at the paper's 5 epochs x 4 minibatches), and on a GPU each scan step is a
loop trip with its own kernel launches, so the recursion costs ``20 x T`` launches for
a few thousand multiply-adds. The recursion is a first-order linear one, so it is also
a prefix scan under the associative composition of affine maps ``x -> c x + delta``:
``log2(T)`` levels of whole-array operations instead of ``T`` trips. Same arguments and
results as Brax's (``tests/test_ppo_core.py`` checks both against a plain loop).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _compose(earlier, later):
    # The prefix `earlier` (y = a1 y0 + b1) followed by the step `later` (y' = a2 y +
    # b2). The scan runs on time-reversed arrays: its "earlier" is later in time.
    a1, b1 = earlier
    a2, b2 = later
    return a1 * a2, a2 * b1 + b2


def compute_gae(
    truncation: jax.Array,
    termination: jax.Array,
    rewards: jax.Array,
    values: jax.Array,
    bootstrap_value: jax.Array,
    lambda_: float = 1.0,
    discount: float = 0.99,
) -> tuple[jax.Array, jax.Array]:
    """Generalized Advantage Estimation, Brax's conventions.

    Args:
        truncation, termination, rewards, values: (T, B) float arrays; a truncated
            transition is masked out and the recursion restarts there.
        bootstrap_value: (B,) value estimate of the state after step T-1.
        lambda_: GAE lambda. discount: gamma.

    Returns:
        (vs, advantages), each (T, B), gradients stopped: vs are the value targets,
        advantages the one-step advantages against vs.
    """
    truncation_mask = 1 - truncation
    values_t_plus_1 = jnp.concatenate([values[1:], bootstrap_value[None]], axis=0)
    deltas = (rewards + discount * (1 - termination) * values_t_plus_1 - values) * (
        truncation_mask
    )
    coeff = discount * (1 - termination) * truncation_mask * lambda_
    _, vs_minus_v = jax.lax.associative_scan(
        _compose, (coeff[::-1], deltas[::-1]), axis=0
    )
    vs = vs_minus_v[::-1] + values
    vs_t_plus_1 = jnp.concatenate([vs[1:], bootstrap_value[None]], axis=0)
    advantages = (
        rewards + discount * (1 - termination) * vs_t_plus_1 - values
    ) * truncation_mask
    return jax.lax.stop_gradient(vs), jax.lax.stop_gradient(advantages)
