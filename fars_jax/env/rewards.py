"""The paper's three reward formulations (docs/rewards.md has every term).

All three share r_gate, r_final, r_center and r_die; they differ only in the distance
term: `nonfuzzy` (PFBRS) uses potential-based shaping of the distance to the active
target, `mamdani` and `sugeno` the fuzzy velocity-distance reward r_vd (fars_jax.fuzzy).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

REWARDS: tuple[str, ...] = ("nonfuzzy", "mamdani", "sugeno")
"""Formulation names; `RacingEnv.with_reward` takes a name or an index into this."""
VD_MODES: tuple[str, ...] = ("potential", "per_step")
"""How the fuzzy formulations pay r_vd (`EnvConfig.vd_mode`, `distance_term`)."""


@struct.dataclass
class RewardWeights:
    """Reward coefficients, the same for every scenario (traced: sweepable by vmap).

    Attributes:
        gate: c1, paid once per gate passed.
        final: c2, r_final = c2 exp(-||p - p_goal||) dt each step after the last gate.
        die: c3, r_die = -c3 on a crash (floor, gate frame), a miss, leaving the arena
            (half the gate bonus: at c3 = c1 PPO settled on hovering before gate 1,
            docs/RESULTS.md finding 5)
            or a non-finite state.
        dist: weight of the distance potential Phi_d = -dist * ||p - target|| (reward
            units per metre of progress), nonfuzzy only.
        vd: weight of the fuzzy term, fuzzy formulations only. With
            EnvConfig.vd_mode "per_step" (default): r_vd = vd R dt, R = vd_reward(d,
            |v|) in [0, 1]; with "potential": vd (gamma R(s_t) - R(s_{t-1})).
        center: weight of the centring potential Phi_c = -center * (distance of the
            drone from the active gate's axis), m^-1.
        gamma: discount of the shaping terms, r = gamma Phi(s_t) - Phi(s_{t-1}).
    """

    gate: jax.Array | float = 10.0
    final: jax.Array | float = 2.0
    die: jax.Array | float = 5.0
    dist: jax.Array | float = 2.0
    vd: jax.Array | float = 5.0
    center: jax.Array | float = 1.0
    gamma: jax.Array | float = 1.0


def reward_index(reward: str | int | jax.Array) -> int | jax.Array:
    """Resolves a formulation name or index to an index into REWARDS.

    Args:
        reward: a name in REWARDS, a Python int, or a traced integer (passed through
            as int32; lax.switch clamps out-of-range values).

    Raises:
        ValueError: for an unknown name or an out-of-range Python int.
    """
    if isinstance(reward, str):
        if reward not in REWARDS:
            raise ValueError(f"unknown reward {reward!r}; valid choices: {REWARDS}")
        return REWARDS.index(reward)
    if isinstance(reward, int | jnp.integer) and not isinstance(reward, bool):
        if not 0 <= int(reward) < len(REWARDS):
            raise ValueError(
                f"reward index {reward} out of range; valid: 0..{len(REWARDS) - 1} "
                f"for {REWARDS}"
            )
        return int(reward)
    return jnp.asarray(reward, jnp.int32)


def shaping(phi_new: jax.Array, phi_prev: jax.Array, gamma: jax.Array) -> jax.Array:
    """Potential-based shaping, gamma * Phi(s_t) - Phi(s_{t-1})."""
    return gamma * phi_new - phi_prev


def vd_value(idx: int | jax.Array, distance: jax.Array, speed: jax.Array) -> jax.Array:
    """The fuzzy r_vd of formulation ``idx`` (zeros for nonfuzzy), via lax.switch on
    a traced ``idx`` (a Python int calls its branch directly: one branch compiled).

    Args:
        idx: index into REWARDS (Python int or traced int32).
        distance: distances to the active target, m, any shape.
        speed: drone speeds, m/s, same shape.
    """

    def nonfuzzy(ops):
        return jnp.zeros_like(ops[0])

    def fuzzy(method):
        def branch(ops):
            from fars_jax.fuzzy import vd_reward  # lazy: the fuzzy layer is optional

            d, v = ops
            return jnp.asarray(vd_reward(d, v, method=method), d.dtype)

        return branch

    ops = (jnp.asarray(distance, jnp.float32), jnp.asarray(speed, jnp.float32))
    branches = (nonfuzzy, fuzzy("mamdani"), fuzzy("sugeno"))
    if isinstance(idx, int):  # static choice: compile only the branch in use
        return branches[idx](ops)
    return jax.lax.switch(idx, branches, ops)


def distance_term(
    idx: int | jax.Array,
    weights: RewardWeights,
    dist_shaping: jax.Array,
    vd_now: jax.Array,
    vd_prev: jax.Array,
    dt: float,
    mode: str = "per_step",
) -> tuple[jax.Array, jax.Array]:
    """The formulation-specific term.

    Args:
        idx: index into REWARDS (Python int or traced int32).
        weights: reward coefficients.
        dist_shaping: the nonfuzzy potential-based distance reward of this step, ().
        vd_now: r_vd of this step's state w.r.t. this step's target, ().
        vd_prev: r_vd of the previous state (re-based on this step's target), ().
        dt: control period, s.
        mode: "potential" pays vd * (gamma vd_now - vd_prev); "per_step" pays
            vd * vd_now * dt (static).

    Returns:
        (r_dist, r_vd): r_dist is zero for the fuzzy formulations, r_vd for nonfuzzy.
    """
    if mode not in VD_MODES:
        raise ValueError(f"unknown vd_mode {mode!r}; valid choices: {VD_MODES}")
    if mode == "potential":
        r = weights.vd * (weights.gamma * vd_now - vd_prev)
    else:
        r = weights.vd * vd_now * dt
    fuzzy = jnp.asarray(idx) != 0
    zero = jnp.zeros_like(dist_shaping)
    r_vd = jnp.where(fuzzy, jnp.asarray(r, zero.dtype), zero)
    return jnp.where(fuzzy, zero, dist_shaping), r_vd
