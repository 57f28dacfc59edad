"""Mamdani inference: fire rules, imply onto output sets, aggregate, defuzzify.

The output sets are sampled on ``resolution`` points of the output universe and
treated as piecewise linear between samples. With min implication, a clipped
set has a corner where its edge crosses the cut level, usually between two
samples; like scikit-fuzzy's ControlSystem, :func:`aggregate` inserts those
crossing points (min implication with max aggregation, scikit-fuzzy's case),
so centroid and bisector integrate the clipped curve exactly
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
    implied = jnp.minimum(level, mu) if system.implication == "min" else level * mu
    if system.aggregation == "max":
        return jnp.max(implied, axis=-1)
    if system.aggregation == "sum":
        return jnp.sum(implied, axis=-1)
    return 1.0 - jnp.prod(1.0 - implied, axis=-1)


def _sort_network(cols: list[jax.Array]) -> list[jax.Array]:
    """Sort a few same-shape arrays elementwise (odd-even transposition network).

    n(n-1)/2 min/max pairs fuse into one kernel; XLA's general sort over
    millions of 4-element rows is an order of magnitude slower.
    """
    cols = list(cols)
    n = len(cols)
    for p in range(n):
        for i in range(p % 2, n - 1, 2):
            a, b = cols[i], cols[i + 1]
            cols[i], cols[i + 1] = jnp.minimum(a, b), jnp.maximum(a, b)
    return cols


def _combine(system: MamdaniSystem, levels, mus) -> jax.Array:
    """Imply each level onto its set's value and aggregate: lists of C arrays."""
    if system.implication == "min":
        implied = [jnp.minimum(lv, mu) for lv, mu in zip(levels, mus, strict=True)]
    else:
        implied = [lv * mu for lv, mu in zip(levels, mus, strict=True)]
    out = implied[0]
    for x in implied[1:]:
        if system.aggregation == "max":
            out = jnp.maximum(out, x)
        elif system.aggregation == "sum":
            out = out + x
        else:
            out = out + x - out * x
    return out


def _refined(system: MamdaniSystem, level: jax.Array, sets: jax.Array, grid):
    """The aggregated curve with the cut crossing points, segment by segment.

    Every array is (..., U-1) (one entry per segment of the universe, the
    minor axis, so that CPU code vectorizes); one Python entry per implied set.

    Returns:
      x1, h: (U-1,) segment starts and widths.
      fracs: C + 1 arrays (..., U-1), sorted positions in [0, 1) of the points
        inside each segment (the segment start and the crossings).
      vals: C + 1 arrays, the aggregated curve at those points.
      right: (..., U-1) the curve at each segment's end.
    """
    x1, h = grid[:-1], grid[1:] - grid[:-1]
    n_sets = sets.shape[-1]
    y1 = [sets[:-1, c] for c in range(n_sets)]
    dy = [sets[1:, c] - sets[:-1, c] for c in range(n_sets)]
    lv = [level[..., c, None] for c in range(n_sets)]  # (..., 1)
    cross = []
    for c in range(n_sets):
        sloped = dy[c] != 0
        t = (lv[c] - y1[c]) / jnp.where(sloped, dy[c], 1.0)
        # No crossing inside the segment: a duplicate of its start (zero width).
        cross.append(jnp.where(sloped & (t > 0) & (t < 1), t, 0.0))
    cross = _sort_network(cross) if len(cross) <= 8 else _sort_stack(cross)
    # The segment start (0) precedes every crossing (>= 0): no need to sort it.
    fracs = [jnp.zeros_like(cross[0]), *cross]
    # Sampled sets are linear inside a segment: evaluate them at the new points.
    vals = [
        _combine(system, lv, [y1[c] + f * dy[c] for c in range(n_sets)]) for f in fracs
    ]
    right = _combine(system, lv, [y1[c] + dy[c] for c in range(n_sets)])
    return x1, h, fracs, vals, right


def _sort_stack(cols: list[jax.Array]) -> list[jax.Array]:
    srt = jnp.sort(jnp.stack(cols, axis=-1), axis=-1)
    return [srt[..., i] for i in range(len(cols))]


def _refinable(system: MamdaniSystem) -> bool:
    # Corners at the cuts exist only with min implication; with max aggregation
    # the rules merge per output term, so there are C = K crossing candidates
    # per segment (scikit-fuzzy's ControlSystem is this case). With sum or
    # probsum each rule would need its own, R per segment: not worth the cost.
    return system.implication == "min" and system.aggregation == "max"


def _levels(system: MamdaniSystem, xs: Sequence[jax.Array]):
    _check(system)
    u = normalized_inputs(system.inputs, xs)  # (..., n)
    alpha = firing_strengths(
        system.inputs, system.rules, u, system.and_method, system.or_method
    )  # (..., R)
    grid = system.universe()  # (U,)
    level, sets = _cuts(system, alpha, system.output.memberships(grid))
    return grid, level, sets


def aggregate(
    system: MamdaniSystem, xs: Sequence[jax.Array], refine: bool = True
) -> tuple[jax.Array, jax.Array]:
    """Aggregated output membership curve.

    Args:
      system: the Mamdani system.
      xs: one physical-unit array per input, broadcastable to a batch shape (...).
      refine: insert the cut crossing points (min implication with max
        aggregation only). Then the curve has P = (U - 1)(K + 1) + 1 points for
        K output terms; otherwise P = U.
    Returns:
      points and curve, both (..., P) (points is (U,) when not refined).
    """
    grid, level, sets = _levels(system, xs)
    if not (refine and _refinable(system)):
        return grid, _imply_aggregate(system, level[..., None, :], sets)
    x1, h, fracs, vals, right = _refined(system, level, sets, grid)
    points = jnp.stack([x1 + f * h for f in fracs], axis=-1)  # (..., U-1, C+1)
    curve = jnp.stack(vals, axis=-1)
    batch = curve.shape[:-2]
    points = jnp.concatenate(
        [points.reshape(*batch, -1), jnp.broadcast_to(grid[-1], (*batch, 1))], -1
    )
    curve = jnp.concatenate([curve.reshape(*batch, -1), right[..., -1:]], axis=-1)
    return points, curve


def _refined_centroid(system: MamdaniSystem, xs: Sequence[jax.Array]) -> jax.Array:
    """Centroid of the refined curve without materializing it (the hot path)."""
    grid, level, sets = _levels(system, xs)
    x1, h, fracs, vals, right = _refined(system, level, sets, grid)
    pts = [x1 + f * h for f in fracs] + [x1 + h]
    ys = [*vals, right]
    num = den = 0.0
    for j in range(len(pts) - 1):
        a, b, ya, yb = pts[j], pts[j + 1], ys[j], ys[j + 1]
        w = b - a
        num = num + w / 6.0 * (ya * (2.0 * a + b) + yb * (a + 2.0 * b))
        den = den + w / 2.0 * (ya + yb)
    num, den = jnp.sum(num, axis=-1), jnp.sum(den, axis=-1)
    ok = den > 0
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), system.default)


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
    if system.defuzzify == "centroid" and _refinable(system):
        return _refined_centroid(system, xs)
    refine = system.defuzzify == "bisector"
    points, curve = aggregate(system, xs, refine=refine)
    return _defuzzify.defuzz(points, curve, system.defuzzify, system.default)
