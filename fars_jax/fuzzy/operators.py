"""Fuzzy operators: t-norms (AND), t-conorms (OR), complement (NOT), rule weights.

All reduce over an axis so a rule's antecedents (..., n_inputs) combine into one
firing strength (...,). Names follow MATLAB / scikit-fuzzy: AND is ``"min"`` or
``"prod"``, OR is ``"max"`` or ``"probsum"`` (a + b - a b).

Rule weights follow scikit-fuzzy and MATLAB: the weight *scales the firing
strength* before implication, so a Mamdani rule of weight 0.5 clips its
output set at half the height, and a Sugeno rule enters both the numerator and
the denominator of the weighted average with w * alpha. (simpful differs: its
Sugeno applies the weight to the numerator only, sum(w alpha z) / sum(alpha).)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

AND_METHODS: tuple[str, ...] = ("min", "prod")
OR_METHODS: tuple[str, ...] = ("max", "probsum")


def _check(name: str, valid: tuple[str, ...], what: str) -> None:
    if name not in valid:
        raise ValueError(f"unknown {what} {name!r}; choose from {valid}")


def fuzzy_not(mu: jax.Array) -> jax.Array:
    """Complement 1 - mu, elementwise."""
    return 1.0 - mu


def fuzzy_and(mu: jax.Array, method: str = "min", axis: int = -1) -> jax.Array:
    """T-norm over ``axis``: minimum or product.

    Args:
      mu: memberships in [0, 1], e.g. (..., n_inputs).
      method: "min" or "prod" (static).
      axis: axis to reduce.
    Returns:
      (...,) combined membership.
    """
    _check(method, AND_METHODS, "AND method")
    return jnp.min(mu, axis=axis) if method == "min" else jnp.prod(mu, axis=axis)


def probsum(a: jax.Array, b: jax.Array) -> jax.Array:
    """Probabilistic sum a + b - a b, elementwise."""
    return a + b - a * b


def fuzzy_or(mu: jax.Array, method: str = "max", axis: int = -1) -> jax.Array:
    """T-conorm over ``axis``: maximum or probabilistic sum.

    The probabilistic sum of many terms is 1 - prod(1 - mu), which is the same
    as folding a + b - a b pairwise.
    """
    _check(method, OR_METHODS, "OR method")
    if method == "max":
        return jnp.max(mu, axis=axis)
    return 1.0 - jnp.prod(1.0 - mu, axis=axis)


def weighted(firing: jax.Array, weights: jax.Array) -> jax.Array:
    """Scale firing strengths (..., R) by rule weights (R,) (MATLAB semantics)."""
    return firing * weights
