"""Mamdani inference: fire rules, imply onto output sets, aggregate, defuzzify."""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp

from fars_jax.fuzzy import defuzzify as _defuzzify
from fars_jax.fuzzy.system import (
    AGGREGATIONS,
    IMPLICATIONS,
    MamdaniSystem,
    firing_strengths,
    normalized_inputs,
)


def _check(system: MamdaniSystem) -> None:
    if system.implication not in IMPLICATIONS:
        raise ValueError(
            f"unknown implication {system.implication!r}; choose from {IMPLICATIONS}"
        )
    if system.aggregation not in AGGREGATIONS:
        raise ValueError(
            f"unknown aggregation {system.aggregation!r}; choose from {AGGREGATIONS}"
        )
    if system.resolution < 2:
        raise ValueError(f"resolution must be >= 2, got {system.resolution}")


def aggregate(
    system: MamdaniSystem, xs: Sequence[jax.Array]
) -> tuple[jax.Array, jax.Array]:
    """Aggregated output membership curve.

    Args:
      system: the Mamdani system.
      xs: one physical-unit array per input, broadcastable to a batch shape (...).
    Returns:
      universe (U,) and curve (..., U).
    """
    _check(system)
    u = normalized_inputs(system.inputs, xs)  # (..., n)
    alpha = firing_strengths(
        system.inputs, system.rules, u, system.and_method, system.or_method
    )  # (..., R)
    grid = system.universe()  # (U,)
    sets = system.output.memberships(grid)  # (U, K)
    rule_sets = jnp.take(sets, system.rules.consequents, axis=-1).T  # (R, U)
    a = alpha[..., None]  # (..., R, 1)
    if system.implication == "min":
        implied = jnp.minimum(a, rule_sets)
    else:
        implied = a * rule_sets  # (..., R, U)
    if system.aggregation == "max":
        curve = jnp.max(implied, axis=-2)
    elif system.aggregation == "sum":
        curve = jnp.sum(implied, axis=-2)
    else:
        curve = 1.0 - jnp.prod(1.0 - implied, axis=-2)
    return grid, curve


def mamdani(system: MamdaniSystem, *xs: jax.Array) -> jax.Array:
    """Crisp Mamdani output.

    Args:
      system: the Mamdani system (a pytree; may be traced / vmapped).
      *xs: one physical-unit array per input, broadcastable to (...).
    Returns:
      (...,) defuzzified output; ``system.default`` where no rule fires.
    """
    grid, curve = aggregate(system, xs)
    return _defuzzify.defuzz(grid, curve, system.defuzzify, system.default)
