"""Mamdani inference: fire rules, imply onto output sets, aggregate, defuzzify.

The output sets are sampled on ``resolution`` points of the output universe and
treated as piecewise linear between samples. With min implication, a clipped
set has a corner where its edge crosses the cut level, usually between two
samples; like scikit-fuzzy's ControlSystem, :func:`aggregate` inserts those
crossing points, so centroid and bisector integrate the clipped curve exactly
(without them the centroid is off by up to ~h/4 for low cuts, h the spacing).
Crossings *between* two different sets are not inserted (nor by scikit-fuzzy).
"""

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


def _cuts(system: MamdaniSystem, alpha: jax.Array, sets: jax.Array):
    """Per implied set: its level (..., C) and its sampled membership (U, C).

    With max aggregation, rules sharing a consequent merge first, since
    max_r imp(a_r, mu) == imp(max_r a_r, mu) for min and prod: C = K terms.
    Otherwise every rule is its own implied set: C = R.
    """
    if system.aggregation == "max":
        k = sets.shape[-1]
        onehot = system.rules.consequents[:, None] == jnp.arange(k)  # (R, K)
        level = jnp.max(jnp.where(onehot, alpha[..., None], 0.0), axis=-2)  # (..., K)
        return level, sets
    return alpha, jnp.take(sets, system.rules.consequents, axis=-1)  # (..., R), (U, R)


def _imply_aggregate(system: MamdaniSystem, level: jax.Array, mu: jax.Array):
    """Levels (..., 1, C) and sets (..., P, C) -> aggregated curve (..., P)."""
    lv = level
    implied = jnp.minimum(lv, mu) if system.implication == "min" else lv * mu
    if system.aggregation == "max":
        return jnp.max(implied, axis=-1)
    if system.aggregation == "sum":
        return jnp.sum(implied, axis=-1)
    return 1.0 - jnp.prod(1.0 - implied, axis=-1)


def _sort_last(a: jax.Array) -> jax.Array:
    """Sort a short last axis with a transposition network of min/max.

    XLA's general sort is slow for millions of 4-element rows (about 40 ms for
    2048 x 100 rows on CPU); n(n-1)/2 compare-exchanges fuse into one kernel.
    """
    n = a.shape[-1]
    if n > 6:  # the network grows as n^2; XLA's sort is fine for long rows
        return jnp.sort(a, axis=-1)
    cols = [a[..., i] for i in range(n)]
    for p in range(n):
        for i in range(p % 2, n - 1, 2):
            lo, hi = (
                jnp.minimum(cols[i], cols[i + 1]),
                jnp.maximum(cols[i], cols[i + 1]),
            )
            cols[i], cols[i + 1] = lo, hi
    return jnp.stack(cols, axis=-1)


def aggregate(
    system: MamdaniSystem, xs: Sequence[jax.Array], refine: bool = True
) -> tuple[jax.Array, jax.Array]:
    """Aggregated output membership curve.

    Args:
      system: the Mamdani system.
      xs: one physical-unit array per input, broadcastable to a batch shape (...).
      refine: insert the cut crossing points (min implication only). Then the
        curve has P = (U - 1)(C + 1) + 1 points with C = K output terms (max
        aggregation) or R rules; otherwise P = U.
    Returns:
      points and curve, both (..., P) (points is (U,) when not refined).
    """
    _check(system)
    u = normalized_inputs(system.inputs, xs)  # (..., n)
    alpha = firing_strengths(
        system.inputs, system.rules, u, system.and_method, system.or_method
    )  # (..., R)
    grid = system.universe()  # (U,)
    level, sets = _cuts(system, alpha, system.output.memberships(grid))
    if not (refine and system.implication == "min"):
        return grid, _imply_aggregate(system, level[..., None, :], sets)

    x1, h = grid[:-1], grid[1:] - grid[:-1]  # (U-1,)
    y1, dy = sets[:-1], sets[1:] - sets[:-1]  # (U-1, C)
    lv = level[..., None, :]  # (..., 1, C)
    sloped = dy != 0
    t = (lv - y1) / jnp.where(sloped, dy, 1.0)  # crossing as a fraction of h
    t = jnp.where(sloped & (t > 0) & (t < 1), t, 0.0)  # else a duplicate of x1
    frac = jnp.concatenate([jnp.zeros_like(t[..., :1]), t], axis=-1)
    frac = _sort_last(frac)  # (..., U-1, C+1) sorted within the segment
    # Sampled sets are linear inside a segment: evaluate them at the new points.
    mu = y1[:, None, :] + frac[..., None] * dy[:, None, :]  # (..., U-1, C+1, C)
    curve = _imply_aggregate(system, level[..., None, None, :], mu)
    points = x1[:, None] + frac * h[:, None]  # (..., U-1, C+1)
    batch = curve.shape[:-2]
    last_mu = _imply_aggregate(system, level[..., None, :], sets[-1:])  # (..., 1)
    points = jnp.concatenate(
        [points.reshape(*batch, -1), jnp.broadcast_to(grid[-1], (*batch, 1))], -1
    )
    curve = jnp.concatenate([curve.reshape(*batch, -1), last_mu], axis=-1)
    return points, curve


def mamdani(system: MamdaniSystem, *xs: jax.Array) -> jax.Array:
    """Crisp Mamdani output.

    Args:
      system: the Mamdani system (a pytree; may be traced / vmapped).
      *xs: one physical-unit array per input, broadcastable to (...).
    Returns:
      (...,) defuzzified output; ``system.default`` where no rule fires.
      centroid and bisector use the refined curve; mom, som and lom the plain
      universe samples (inserted points would duplicate samples in the mean).
    """
    refine = system.defuzzify in ("centroid", "bisector")
    points, curve = aggregate(system, xs, refine=refine)
    return _defuzzify.defuzz(points, curve, system.defuzzify, system.default)
