"""Takagi-Sugeno-Kang inference, zero- and first-order."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from fars_jax.fuzzy.system import SugenoSystem, firing_strengths, normalized_inputs


def rule_outputs(system: SugenoSystem, u: jax.Array) -> jax.Array:
    """Each rule's crisp output z_r = c_k . u + c_k0 for its term k.

    Args:
      u: (..., n) normalized inputs.
    Returns:
      (..., R).
    """
    coef = jnp.take(system.coefficients, system.rules.consequents, axis=0)  # (R, n+1)
    return jnp.einsum("...n,rn->...r", u, coef[:, :-1]) + coef[:, -1]


def sugeno(system: SugenoSystem, *xs: jax.Array) -> jax.Array:
    """Crisp Sugeno output: the firing-weighted average of the rule outputs.

    Args:
      system: the Sugeno system (a pytree).
      *xs: one physical-unit array per input, broadcastable to (...).
    Returns:
      (...,) sum(w z) / sum(w); ``system.default`` (zero gradient) where no
      rule fires.
    """
    u = normalized_inputs(system.inputs, xs)
    w = firing_strengths(
        system.inputs, system.rules, u, system.and_method, system.or_method
    )  # (..., R), rule weights included (MATLAB semantics)
    z = rule_outputs(system, u)
    num = jnp.sum(w * z, axis=-1)
    den = jnp.sum(w, axis=-1)
    ok = den > 0
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), system.default)
