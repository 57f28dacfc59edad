"""The paper's three reward formulations as one pure function (docs/rewards.md).

All three share r_gate, r_final, r_center and r_die; they differ only in the distance
term: `nonfuzzy` (PFBRS) uses potential-based shaping of the distance to the active
target, `mamdani` and `sugeno` the fuzzy velocity-distance reward r_vd (fars_jax.fuzzy),
paid per step, as a potential, or as a weight on progress (`RewardWeights`).

`reward_terms(idx, weights, geometry, dt)` maps what happened in one step
(`StepGeometry`) to the terms; its keys, `REWARD_TERMS`, are the metric names
(`reward/<term>`) every other layer reads.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

REWARDS: tuple[str, ...] = ("nonfuzzy", "mamdani", "sugeno")
"""Formulation names; `RacingEnv.with_reward` takes a name or an index into this."""
VD_MODES: tuple[str, ...] = ("potential", "per_step")
"""Shortcuts for how the fuzzy formulations pay r_vd (`EnvConfig.vd_mode`): they set
`RewardWeights.vd` / `vd_potential` (`RewardWeights.for_vd_mode`)."""
REWARD_TERMS: tuple[str, ...] = (
    "gate",
    "final",
    "dist",
    "vd",
    "center",
    "die",
    "total",
)
"""The keys of `reward_terms`, in order; metrics name them ``reward/<term>``."""
REWARD_PREFIX = "reward/"
"""Prefix of the per-step reward metrics (averaged per step, not per episode)."""


@struct.dataclass
class RewardWeights:
    """Reward coefficients, the same for every scenario (traced: sweepable by vmap).

    Attributes:
        gate: c1, paid once per gate passed.
        final: c2, r_final = c2 exp(-||p - p_goal||) dt each step after the last gate.
        die: c3, r_die = -c3 on a crash (floor, gate frame), leaving the arena, a
            non-finite state, or a miss where a miss ends the episode
            (`EnvParams.miss_ends_episode`).
        dist: weight of the distance potential Phi_d = -dist * d (reward units per
            metre of progress), nonfuzzy only; d is the approach distance
            (`approach_distance`).
        vd: per-step weight of the fuzzy term, fuzzy formulations only:
            vd * R * dt, R = vd_reward(d, speed) in [0, 1] (the paper's form).
        vd_potential: weight of R as a potential: vd_potential (gamma R(s_t) -
            R(s_{t-1})), re-based when the gate changes.
        vd_progress: weight of progress scaled by R: vd_progress * R * (d_{t-1} -
            d_t) (reward units per metre at R = 1): the fuzzy system sets how much
            each metre of approach is worth; nothing is paid for standing still.
        vd_retreat: what a metre *away* from the target costs under vd_progress,
            between R (0: symmetric, as an approach pays) and R's upper bound 1
            (1: every metre back costs vd_progress, at least what any metre of
            approach pays, so no loop of approach and retreat earns; with 0 one
            that approaches where R is high and retreats where it is low does).
            The default 0.5 charges half way (docs/rewards.md: the fuzzy runs'
            seed failures at scale).
        vd_floor: m: while racing the fuzzy system reads the approach distance as
            at least this, so R in the last ``vd_floor`` metres before a gate is
            what it is that far out: R no longer rises with nearness there, but
            still depends on speed (at 1 m the slow-over-fast contrast of "slow
            when near" is smaller than below 0.5 m; docs/rewards.md gives what it
            pays for braking). 0 (default): the distance as it is.
        center: weight of the centring potential Phi_c = -center * (distance of the
            drone from the active gate's axis), m^-1.
        gamma: discount of the shaping terms, r = gamma Phi(s_t) - Phi(s_{t-1}).
    """

    gate: jax.Array | float = 10.0
    final: jax.Array | float = 2.0
    die: jax.Array | float = 5.0
    dist: jax.Array | float = 2.0
    vd: jax.Array | float = 0.0
    vd_potential: jax.Array | float = 0.0
    vd_progress: jax.Array | float = 4.0
    vd_retreat: jax.Array | float = 0.5
    vd_floor: jax.Array | float = 0.0
    center: jax.Array | float = 1.0
    gamma: jax.Array | float = 1.0

    def for_vd_mode(self, mode: str) -> RewardWeights:
        """The weights with `EnvConfig.vd_mode` applied: "per_step" leaves them as
        they are, "potential" moves `vd` to `vd_potential`."""
        if mode not in VD_MODES:
            raise ValueError(f"unknown vd_mode {mode!r}; valid choices: {VD_MODES}")
        if mode == "potential":
            return self.replace(vd=0.0, vd_potential=self.vd)
        return self


@struct.dataclass
class StepGeometry:
    """What one env step did, as the reward sees it (all () arrays).

    Distances are approach distances to the target active *during* the step; the
    ``_prev`` values are the previous state's, re-based on that same target.
    """

    passed: jax.Array  # bool: the active gate was passed
    terminated: jax.Array  # bool: the episode ends here (not the time limit)
    hovering: jax.Array  # bool: the lap is complete after this step
    dist: jax.Array  # approach distance, m
    dist_prev: jax.Array
    off_axis: jax.Array  # distance from the active gate's axis, m (0 hovering)
    off_axis_prev: jax.Array
    vd: jax.Array  # fuzzy R of this state (0 for nonfuzzy)
    vd_prev: jax.Array
    goal_dist: jax.Array  # distance to the final goal, m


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


def vd_value(
    idx: int | jax.Array,
    distance: jax.Array,
    speed: jax.Array,
    systems: tuple | None = None,
) -> jax.Array:
    """The fuzzy r_vd of formulation ``idx`` (zeros for nonfuzzy), via lax.switch on
    a traced ``idx`` (a Python int calls its branch directly: one branch compiled).

    Args:
        idx: index into REWARDS (Python int or traced int32).
        distance: distances to the active target, m, any shape.
        speed: drone speeds, m/s, same shape.
        systems: (MamdaniSystem, SugenoSystem) to infer with (`EnvParams.mamdani`,
            `.sugeno`; traced leaves); None: the default r_vd systems.
    """
    from fars_jax.fuzzy import vd_reward  # lazy: the fuzzy layer is optional

    def nonfuzzy(ops):
        return jnp.zeros_like(ops[0])

    def fuzzy(method, system):
        def branch(ops):
            d, v = ops
            return jnp.asarray(vd_reward(d, v, method=method, system=system), d.dtype)

        return branch

    mamdani, sugeno = (None, None) if systems is None else systems
    ops = (jnp.asarray(distance, jnp.float32), jnp.asarray(speed, jnp.float32))
    branches = (nonfuzzy, fuzzy("mamdani", mamdani), fuzzy("sugeno", sugeno))
    if isinstance(idx, int):  # static choice: compile only the branch in use
        return branches[idx](ops)
    return jax.lax.switch(idx, branches, ops)


def reward_terms(
    idx: int | jax.Array, weights: RewardWeights, geo: StepGeometry, dt: float
) -> dict[str, jax.Array]:
    """The reward of one step, term by term: keys `REWARD_TERMS`, () float32 each.

    Args:
        idx: index into REWARDS (Python int or traced int32).
        weights: coefficients (traced).
        geo: what the step did.
        dt: control period, s.
    """
    w = weights
    fuzzy = jnp.asarray(idx) != 0
    progress = geo.dist_prev - geo.dist
    dist_shaping = w.dist * (geo.dist_prev - w.gamma * geo.dist)
    # a metre back costs between R and R's upper bound 1 (`vd_retreat`)
    back_rate = geo.vd + w.vd_retreat * (1.0 - geo.vd)
    paid_progress = geo.vd * jnp.maximum(progress, 0.0) - back_rate * jnp.maximum(
        -progress, 0.0
    )
    vd = (
        w.vd * geo.vd * dt
        + w.vd_potential * shaping(geo.vd, geo.vd_prev, w.gamma)
        + w.vd_progress * paid_progress
    )
    terms = {
        "gate": w.gate * geo.passed,
        "final": jnp.where(geo.hovering, w.final * jnp.exp(-geo.goal_dist) * dt, 0.0),
        "dist": jnp.where(fuzzy, 0.0, dist_shaping),
        "vd": jnp.where(fuzzy, vd, 0.0),
        "center": w.center * (geo.off_axis_prev - w.gamma * geo.off_axis),
        "die": -w.die * geo.terminated,
    }
    terms = {k: jnp.asarray(v, jnp.float32) for k, v in terms.items()}
    terms["total"] = sum(terms.values())
    return {k: terms[k] for k in REWARD_TERMS}
