"""Membership functions as pure, elementwise jnp functions.

Names and argument order follow scikit-fuzzy (``skfuzzy.membership``), so a
scikit-fuzzy or MATLAB user can read a system without a dictionary:
``trimf(x, abc)``, ``trapmf(x, abcd)``, ``gaussmf(x, mean, sigma)``,
``sigmf(x, b, c)`` (b is the centre, c the slope), and so on.

Every function broadcasts ``x`` against its parameters (any batch shape; the
vector parameters ``abc``/``abcd`` carry their components on the last axis),
and is safe under ``jit``, ``vmap`` and ``grad``: degenerate parameters (a == b
shoulders, zero widths, sigma == 0) give finite values and finite gradients.
Divisions use the double-``where`` pattern: the denominator is made safe
*inside* the branch that is not selected, so its gradient is zero instead of
NaN (a plain ``where`` around an unsafe division still back-propagates NaN).

Conventions at degenerate parameters, where scikit-fuzzy is undefined (NaN or
an assertion): a vertical rising edge (a == b) is 1 at x == b, a vertical
falling edge (c == d) is 1 at x == c, and sigma == 0 or width 0 gives a crisp
singleton (1 at the centre, 0 elsewhere).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp

ArrayLike = jax.Array | float | Sequence[float]


def _unpack(params: ArrayLike, n: int) -> tuple[jax.Array, ...]:
    """Split a parameter vector (..., n) into n arrays of shape (...)."""
    p = jnp.asarray(params)
    if p.shape[-1:] != (n,):
        raise ValueError(f"expected {n} parameters on the last axis, got {p.shape}")
    return tuple(p[..., i] for i in range(n))


def _safe_div(num: jax.Array, den: jax.Array, ok: jax.Array) -> jax.Array:
    """num / den where ``ok``; elsewhere an arbitrary finite value (0).

    The caller must select the result only where ``ok`` holds; gradients through
    the unselected entries are exactly zero.
    """
    den_safe = jnp.where(ok, den, jnp.ones_like(den))
    return jnp.where(ok, num / den_safe, jnp.zeros_like(num / den_safe))


def _rise(x: jax.Array, a: jax.Array, b: jax.Array) -> jax.Array:
    """Linear edge: 0 for x <= a, 1 for x >= b, linear between (1 at x == a == b)."""
    ratio = _safe_div(x - a, b - a, b > a)
    return jnp.where(x >= b, 1.0, jnp.where(x <= a, 0.0, ratio))


def _fall(x: jax.Array, c: jax.Array, d: jax.Array) -> jax.Array:
    """Linear edge: 1 for x <= c, 0 for x >= d, linear between (1 at x == c == d)."""
    ratio = _safe_div(d - x, d - c, d > c)
    return jnp.where(x <= c, 1.0, jnp.where(x >= d, 0.0, ratio))


def _as_float(x: ArrayLike) -> jax.Array:
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(jnp.float32)


def trimf(x: ArrayLike, abc: ArrayLike) -> jax.Array:
    """Triangular membership, a <= b <= c.

    Args:
      x: inputs, any shape.
      abc: (..., 3) feet a, c and peak b.
    Returns:
      Membership in [0, 1], shape broadcast(x, abc[..., 0]).
    """
    x = _as_float(x)
    a, b, c = _unpack(abc, 3)
    return jnp.minimum(_rise(x, a, b), _fall(x, b, c))


def trapmf(x: ArrayLike, abcd: ArrayLike) -> jax.Array:
    """Trapezoidal membership, a <= b <= c <= d (1 on [b, c]).

    Args:
      x: inputs, any shape.
      abcd: (..., 4) feet a, d and shoulders b, c.
    Returns:
      Membership in [0, 1], broadcast shape.
    """
    x = _as_float(x)
    a, b, c, d = _unpack(abcd, 4)
    return jnp.minimum(_rise(x, a, b), _fall(x, c, d))


def left_shoulder(x: ArrayLike, a: ArrayLike, b: ArrayLike) -> jax.Array:
    """Open-left shoulder: 1 for x <= a, falls linearly to 0 at b (a <= b).

    Equal to ``trapmf(x, [lo, lo, a, b])`` for any lo <= min(x), but does not
    need the universe's lower bound. Shape: broadcast(x, a, b).
    """
    x = _as_float(x)
    return _fall(x, jnp.asarray(a), jnp.asarray(b))


def right_shoulder(x: ArrayLike, a: ArrayLike, b: ArrayLike) -> jax.Array:
    """Open-right shoulder: 0 for x <= a, rises linearly to 1 at b (a <= b).

    Equal to ``trapmf(x, [a, b, hi, hi])`` for any hi >= max(x).
    Shape: broadcast(x, a, b).
    """
    x = _as_float(x)
    return _rise(x, jnp.asarray(a), jnp.asarray(b))


def gaussmf(x: ArrayLike, mean: ArrayLike, sigma: ArrayLike) -> jax.Array:
    """Gaussian membership exp(-(x - mean)^2 / (2 sigma^2)).

    sigma == 0 gives a singleton at ``mean``. Shape: broadcast(x, mean, sigma).
    """
    x = _as_float(x)
    mean, sigma = jnp.asarray(mean), jnp.asarray(sigma)
    ok = sigma != 0
    z = _safe_div(x - mean, sigma, ok)
    return jnp.where(ok, jnp.exp(-0.5 * z**2), jnp.where(x == mean, 1.0, 0.0))


def gauss2mf(
    x: ArrayLike,
    mean1: ArrayLike,
    sigma1: ArrayLike,
    mean2: ArrayLike,
    sigma2: ArrayLike,
) -> jax.Array:
    """Two-sided Gaussian: left half of gaussmf(mean1, sigma1) for x <= mean1,
    1 on (mean1, mean2], right half of gaussmf(mean2, sigma2) for x > mean2.

    Requires mean1 <= mean2 (as scikit-fuzzy). Shape: broadcast of all arguments.
    """
    x = _as_float(x)
    left = gaussmf(x, mean1, sigma1)
    right = gaussmf(x, mean2, sigma2)
    return jnp.where(x <= mean1, left, jnp.where(x > mean2, right, 1.0))


def gbellmf(x: ArrayLike, a: ArrayLike, b: ArrayLike, c: ArrayLike) -> jax.Array:
    """Generalized bell 1 / (1 + |(x - c) / a|^(2 b)): width a, slope b, centre c.

    a == 0 gives a singleton at c. Shape: broadcast of all arguments.
    """
    x = _as_float(x)
    a, b, c = jnp.asarray(a), jnp.asarray(b), jnp.asarray(c)
    ok_a = a != 0
    t2 = _safe_div(x - c, a, ok_a) ** 2
    # t2 ** b has an infinite derivative at t2 == 0 for b < 1 and a NaN one in b
    # (0 * log 0): evaluate the power only on t2 > 0.
    pos = t2 > 0
    power = jnp.where(pos, jnp.where(pos, t2, 1.0) ** b, 0.0)
    bell = 1.0 / (1.0 + power)
    return jnp.where(ok_a, bell, jnp.where(x == c, 1.0, 0.0))


def sigmf(x: ArrayLike, b: ArrayLike, c: ArrayLike) -> jax.Array:
    """Sigmoid 1 / (1 + exp(-c (x - b))): centre b, slope (and side) c.

    Shape: broadcast(x, b, c).
    """
    x = _as_float(x)
    return jax.nn.sigmoid(jnp.asarray(c) * (x - jnp.asarray(b)))


def dsigmf(
    x: ArrayLike, b1: ArrayLike, c1: ArrayLike, b2: ArrayLike, c2: ArrayLike
) -> jax.Array:
    """Difference of two sigmoids sigmf(x, b1, c1) - sigmf(x, b2, c2)."""
    return sigmf(x, b1, c1) - sigmf(x, b2, c2)


def psigmf(
    x: ArrayLike, b1: ArrayLike, c1: ArrayLike, b2: ArrayLike, c2: ArrayLike
) -> jax.Array:
    """Product of two sigmoids sigmf(x, b1, c1) * sigmf(x, b2, c2)."""
    return sigmf(x, b1, c1) * sigmf(x, b2, c2)


def _quad_rise(x: jax.Array, a: jax.Array, b: jax.Array) -> jax.Array:
    """Smooth S edge from 0 at a to 1 at b (two parabolas meeting at the middle)."""
    ok = b > a
    t = _safe_div(x - a, b - a, ok)
    s = jnp.where(t <= 0.5, 2.0 * t**2, 1.0 - 2.0 * (1.0 - t) ** 2)
    return jnp.where(x >= b, 1.0, jnp.where(x <= a, 0.0, s))


def smf(x: ArrayLike, a: ArrayLike, b: ArrayLike) -> jax.Array:
    """S-function: 0 for x <= a, 1 for x >= b, smooth between (a <= b)."""
    x = _as_float(x)
    return _quad_rise(x, jnp.asarray(a), jnp.asarray(b))


def zmf(x: ArrayLike, a: ArrayLike, b: ArrayLike) -> jax.Array:
    """Z-function: 1 for x <= a, 0 for x >= b, smooth between (a <= b)."""
    x = _as_float(x)
    a, b = jnp.asarray(a), jnp.asarray(b)
    # As scikit-fuzzy, x >= b wins, so a == b gives 0 at x == a.
    return jnp.where(x >= b, 0.0, 1.0 - _quad_rise(x, a, b))


def pimf(
    x: ArrayLike, a: ArrayLike, b: ArrayLike, c: ArrayLike, d: ArrayLike
) -> jax.Array:
    """Pi-function smf(x, a, b) * zmf(x, c, d), a <= b <= c <= d."""
    x = _as_float(x)
    return smf(x, a, b) * zmf(x, c, d)


# name -> (function, number of parameters, parameters passed as one vector?)
MF_REGISTRY: dict[str, tuple[Callable[..., jax.Array], int, bool]] = {
    "trimf": (trimf, 3, True),
    "trapmf": (trapmf, 4, True),
    "gaussmf": (gaussmf, 2, False),
    "gauss2mf": (gauss2mf, 4, False),
    "gbellmf": (gbellmf, 3, False),
    "sigmf": (sigmf, 2, False),
    "dsigmf": (dsigmf, 4, False),
    "psigmf": (psigmf, 4, False),
    "smf": (smf, 2, False),
    "zmf": (zmf, 2, False),
    "pimf": (pimf, 4, False),
    "left_shoulder": (left_shoulder, 2, False),
    "right_shoulder": (right_shoulder, 2, False),
}
MF_NAMES: tuple[str, ...] = tuple(MF_REGISTRY)
MAX_PARAMS: int = max(n for _, n, _ in MF_REGISTRY.values())


def num_params(name: str) -> int:
    """Number of parameters the membership function ``name`` takes."""
    if name not in MF_REGISTRY:
        raise ValueError(
            f"unknown membership function {name!r}; choose from {MF_NAMES}"
        )
    return MF_REGISTRY[name][1]


def evaluate(name: str, x: ArrayLike, params: ArrayLike) -> jax.Array:
    """Evaluate membership function ``name`` with a flat parameter vector.

    Args:
      name: a key of ``MF_REGISTRY`` (static).
      x: inputs, any shape.
      params: (P,) with P >= num_params(name); extra (padding) entries ignored.
    Returns:
      Membership values, shape of ``x``.
    """
    n = num_params(name)
    fn, _, vector = MF_REGISTRY[name]
    p = jnp.asarray(params)
    if vector:
        return fn(x, p[..., :n])
    return fn(x, *(p[..., i] for i in range(n)))
