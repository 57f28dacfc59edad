"""Defuzzification of a membership curve sampled on a universe.

``centroid`` and ``bisector`` treat the curve as piecewise linear between the
samples and integrate it exactly, as scikit-fuzzy does (a plain
sum(x mu) / sum(mu) on the same grid is about 100x less accurate). ``mom``,
``som`` and ``lom`` take the mean / smallest / largest universe point at which
the curve attains its maximum (exact float ties, as scikit-fuzzy; they jump
and have zero gradient almost everywhere).

Every method returns ``default`` (with zero gradient, never NaN) where the
curve is identically zero, i.e. where no rule fired.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

DEFUZZIFY_METHODS: tuple[str, ...] = ("centroid", "bisector", "mom", "som", "lom")


def _segments(x: jax.Array, mu: jax.Array):
    x = jnp.broadcast_to(x, jnp.broadcast_shapes(x.shape, mu.shape))
    x1, x2 = x[..., :-1], x[..., 1:]
    y1, y2 = mu[..., :-1], mu[..., 1:]
    return x1, x2, x2 - x1, y1, y2


def centroid(
    x: jax.Array, mu: jax.Array, default: float | jax.Array = 0.0
) -> jax.Array:
    """Exact centroid of the piecewise-linear curve through (x, mu).

    Args:
      x: (U,) or (..., U) non-decreasing universe samples.
      mu: (..., U) membership values >= 0.
      default: value where the area is zero.
    Returns:
      (...,) centroid.
    """
    x1, x2, h, y1, y2 = _segments(x, mu)
    num = jnp.sum(h / 6.0 * (y1 * (2.0 * x1 + x2) + y2 * (x1 + 2.0 * x2)), axis=-1)
    den = jnp.sum(h / 2.0 * (y1 + y2), axis=-1)
    # Double where: the safe denominator keeps the unselected branch's gradient
    # at 0 instead of NaN (0/0) or 1e11 (+eps).
    ok = den > 0
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), default)


def bisector(
    x: jax.Array, mu: jax.Array, default: float | jax.Array = 0.0
) -> jax.Array:
    """Point that splits the area under the piecewise-linear curve in halves.

    Args:
      x: (U,) or (..., U) non-decreasing universe samples.
      mu: (..., U) membership values >= 0.
      default: value where the area is zero.
    Returns:
      (...,) bisector.
    """
    x1, _, h, y1, y2 = _segments(x, mu)
    area = h / 2.0 * (y1 + y2)  # (..., U-1)
    cum = jnp.cumsum(area, axis=-1)
    total = cum[..., -1]
    half = total / 2.0
    # First segment whose cumulative area reaches half of the total.
    idx = jnp.argmax(cum >= half[..., None], axis=-1)
    take = lambda a: jnp.take_along_axis(a, idx[..., None], axis=-1)[..., 0]  # noqa: E731
    before = take(cum) - take(area)
    sub = jnp.maximum(half - before, 0.0)  # area still needed inside the segment
    xa, ha = take(x1), take(h)
    ya, yb = take(y1), take(y2)
    m = (yb - ya) / ha
    # Solve ya t + m t^2 / 2 = sub for t in [0, h]; the rationalized root
    # t = 2 sub / (ya + sqrt(ya^2 + 2 m sub)) needs no division by m, so the
    # rectangle (m == 0) and the triangles are one formula.
    disc = ya**2 + 2.0 * m * sub
    pos = disc > 0
    root = jnp.where(pos, jnp.sqrt(jnp.where(pos, disc, 1.0)), 0.0)
    den = ya + root
    ok_den = den > 0
    t = jnp.where(ok_den, 2.0 * sub / jnp.where(ok_den, den, 1.0), 0.0)
    u = xa + jnp.clip(t, 0.0, ha)
    return jnp.where(total > 0, u, default)


def _maxima(x: jax.Array, mu: jax.Array):
    peak = jnp.max(mu, axis=-1, keepdims=True)
    return mu == peak, peak[..., 0] > 0


def mom(x: jax.Array, mu: jax.Array, default: float | jax.Array = 0.0) -> jax.Array:
    """Mean of the universe points where mu (..., U) is maximal -> (...,)."""
    at_max, fired = _maxima(x, mu)
    x = jnp.broadcast_to(x, mu.shape)
    count = jnp.sum(at_max, axis=-1)
    mean = jnp.sum(jnp.where(at_max, x, 0.0), axis=-1) / jnp.maximum(count, 1)
    return jnp.where(fired, mean, default)


def som(x: jax.Array, mu: jax.Array, default: float | jax.Array = 0.0) -> jax.Array:
    """Smallest universe point where mu (..., U) is maximal -> (...,)."""
    at_max, fired = _maxima(x, mu)
    return jnp.where(fired, jnp.min(jnp.where(at_max, x, jnp.inf), axis=-1), default)


def lom(x: jax.Array, mu: jax.Array, default: float | jax.Array = 0.0) -> jax.Array:
    """Largest universe point where mu (..., U) is maximal -> (...,)."""
    at_max, fired = _maxima(x, mu)
    return jnp.where(fired, jnp.max(jnp.where(at_max, x, -jnp.inf), axis=-1), default)


_METHODS = {
    "centroid": centroid,
    "bisector": bisector,
    "mom": mom,
    "som": som,
    "lom": lom,
}


def defuzz(
    x: jax.Array, mu: jax.Array, method: str = "centroid", default: float = 0.0
) -> jax.Array:
    """Defuzzify mu (..., U) on universe x (U,) with a static method name -> (...,)."""
    if method not in _METHODS:
        raise ValueError(
            f"unknown defuzzification {method!r}; choose from {DEFUZZIFY_METHODS}"
        )
    return _METHODS[method](jnp.asarray(x), jnp.asarray(mu), default)
