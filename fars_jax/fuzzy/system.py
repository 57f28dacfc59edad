"""A fuzzy system is data: flax.struct dataclasses (pytrees) of arrays.

Membership parameters, rule tables, weights and output sets are pytree leaves,
so a caller can ``jit`` inference, ``vmap`` it over a batch of inputs *or* over
a stack of systems (e.g. a sweep of one membership parameter), and take
``grad`` with respect to the inputs or to the system's own parameters. Names,
membership-function kinds, the universe resolution and the operator choices
are static fields (``pytree_node=False``): they fix the program's structure.

Build systems from a JSON-able description with :func:`fars_jax.fuzzy.spec.
system_from_spec`; the dataclasses here are the compiled form.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
from flax import struct

from fars_jax.fuzzy import membership, operators

IMPLICATIONS: tuple[str, ...] = ("min", "prod")
AGGREGATIONS: tuple[str, ...] = ("max", "sum", "probsum")
DEFUZZIFY_METHODS: tuple[str, ...] = ("centroid", "bisector", "mom", "som", "lom")


@struct.dataclass
class Variable:
    """A linguistic variable: a universe and its terms' membership functions.

    A physical input x maps to the universe as ``clip(x / scale, lo, hi)``.
    """

    params: jax.Array  # (T, MAX_PARAMS) membership parameters, zero-padded
    scale: jax.Array  # () physical units per universe unit
    universe: jax.Array  # (2,) [lo, hi]
    name: str = struct.field(pytree_node=False)
    terms: tuple[str, ...] = struct.field(pytree_node=False)  # (T,) term names
    mfs: tuple[str, ...] = struct.field(pytree_node=False)  # (T,) mf names

    def normalize(self, x: jax.Array) -> jax.Array:
        """Physical value (...) -> universe coordinate (...), clipped."""
        return jnp.clip(x / self.scale, self.universe[0], self.universe[1])

    def memberships(self, u: jax.Array) -> jax.Array:
        """Universe coordinate (...) -> memberships (..., T), one per term."""
        u = jnp.asarray(u)
        cols = [
            membership.evaluate(mf, u, self.params[t]) for t, mf in enumerate(self.mfs)
        ]
        return jnp.stack(cols, axis=-1)

    def term_index(self, term: str) -> int:
        """Index of a term name (ValueError naming the valid ones)."""
        if term not in self.terms:
            raise ValueError(
                f"unknown term {term!r} of {self.name!r}; choose from {self.terms}"
            )
        return self.terms.index(term)


@struct.dataclass
class Rules:
    """A rule table of R rules over n inputs.

    Rule r fires with strength w_r * AND_i mu_i(term[r, i]) (or OR when
    ``use_or[r]``); term index -1 means "any" (the input is not tested).
    """

    antecedents: jax.Array  # (R, n_inputs) int32 term index per input, -1 = any
    negated: jax.Array  # (R, n_inputs) bool: use NOT mu (1 - mu)
    use_or: jax.Array  # (R,) bool: combine antecedents with OR instead of AND
    consequents: jax.Array  # (R,) int32 output term index
    weights: jax.Array  # (R,) rule weight in [0, 1], scales the firing strength


@struct.dataclass
class MamdaniSystem:
    """Mamdani system: fuzzy output sets, implication, aggregation, defuzzify."""

    inputs: tuple[Variable, ...]  # n_inputs variables
    output: Variable  # output terms on the output universe (scale unused: 1)
    rules: Rules
    default: jax.Array  # () output when no rule fires
    resolution: int = struct.field(pytree_node=False, default=101)  # U points
    and_method: str = struct.field(pytree_node=False, default="min")
    or_method: str = struct.field(pytree_node=False, default="max")
    implication: str = struct.field(pytree_node=False, default="min")
    aggregation: str = struct.field(pytree_node=False, default="max")
    defuzzify: str = struct.field(pytree_node=False, default="centroid")

    def universe(self) -> jax.Array:
        """(U,) sampled output universe."""
        lo, hi = self.output.universe[0], self.output.universe[1]
        return jnp.linspace(lo, hi, self.resolution)


@struct.dataclass
class SugenoSystem:
    """Takagi-Sugeno-Kang system: each output term is z = c . u + c0.

    ``coefficients[k] = [c_1, ..., c_n, c_0]`` (MATLAB order, linear terms on
    the *normalized* inputs u, then the constant); zero-order systems have
    c_1..c_n == 0. The output is sum(w z) / sum(w) over the rules.
    """

    inputs: tuple[Variable, ...]  # n_inputs variables
    rules: Rules
    coefficients: jax.Array  # (K, n_inputs + 1) per output term
    default: jax.Array  # () output when no rule fires
    output_terms: tuple[str, ...] = struct.field(pytree_node=False, default=())
    and_method: str = struct.field(pytree_node=False, default="min")
    or_method: str = struct.field(pytree_node=False, default="max")


FuzzySystem = MamdaniSystem | SugenoSystem


def normalized_inputs(
    variables: Sequence[Variable], xs: Sequence[jax.Array]
) -> jax.Array:
    """Physical inputs (n arrays, broadcastable) -> (..., n) universe coordinates."""
    if len(xs) != len(variables):
        raise ValueError(f"expected {len(variables)} inputs, got {len(xs)}")
    arrays = jnp.broadcast_arrays(*(jnp.asarray(x, dtype=float) for x in xs))
    return jnp.stack(
        [v.normalize(x) for v, x in zip(variables, arrays, strict=True)], -1
    )


def firing_strengths(
    variables: Sequence[Variable],
    rules: Rules,
    u: jax.Array,
    and_method: str = "min",
    or_method: str = "max",
) -> jax.Array:
    """Weighted firing strength of each rule.

    Args:
      variables: the n input variables.
      rules: R rules.
      u: (..., n) normalized inputs.
      and_method, or_method: static operator names.
    Returns:
      (..., R) firing strengths, already scaled by the rule weights.
    """
    per_input = []
    for i, var in enumerate(variables):
        mu = var.memberships(u[..., i])  # (..., T_i)
        idx = rules.antecedents[:, i]  # (R,)
        got = jnp.take(mu, jnp.clip(idx, 0, len(var.terms) - 1), axis=-1)  # (..., R)
        got = jnp.where(rules.negated[:, i], operators.fuzzy_not(got), got)
        per_input.append((got, idx < 0))
    mus = jnp.stack([g for g, _ in per_input], axis=-1)  # (..., R, n)
    anys = jnp.stack([a for _, a in per_input], axis=-1)  # (R, n)
    # An untested input must not change the result: 1 for AND, 0 for OR.
    and_part = operators.fuzzy_and(jnp.where(anys, 1.0, mus), and_method)
    or_part = operators.fuzzy_or(jnp.where(anys, 0.0, mus), or_method)
    alpha = jnp.where(rules.use_or, or_part, and_part)
    return operators.weighted(alpha, rules.weights)
