"""`EnvParams`: everything about the racing env that can be a traced value.

gymnax's ``EnvParams`` is the model: the env object holds what fixes the program
(scenario sizes, the MJX model, the observation scales, formulation branches), and
``reset(key, params)`` / ``step(state, action, params)`` take the rest as a pytree, so
runs with different reward weights, fuzzy systems or start noise vmap into one
compiled program. ``set_field(params, name, value)`` is the one place a field is named
(`SWEEPABLE_FIELDS`, the CLI's ``--sweep``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from fars_jax.env.rewards import RewardWeights
from fars_jax.env.scenarios import TrackParams, track_params
from fars_jax.options import TRACK_FIELD

ENV_SCALARS: tuple[str, ...] = (
    "start_pos_noise",
    "start_yaw_noise_deg",
    "start_tilt_noise_deg",
    "start_vel_noise",
    "start_angvel_noise",
    "pass_margin",
    "miss_ends_episode",
    "entry_offset",
)
"""The env's continuous knobs in `EnvParams` (defaults in `EnvConfig`)."""
WEIGHT_FIELDS: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(RewardWeights)
)
"""`RewardWeights` fields, settable flat (``vd=2``)."""
FUZZY_FIELDS: tuple[str, ...] = ("rules", "mf.<input>.<term>.<k>")
"""Fuzzy-system fields: ``rules`` (a name of `fars_jax.fuzzy.RULE_TABLES`) and one
membership parameter ``mf.distance.near.3`` (universe units; both systems)."""
SWEEPABLE_FIELDS: tuple[str, ...] = (
    (TRACK_FIELD,) + ENV_SCALARS + WEIGHT_FIELDS + FUZZY_FIELDS
)


@struct.dataclass
class EnvParams:
    """Traced environment parameters (one run's; stack them to vmap over runs).

    Attributes:
        track: the scenario the env's reset samples tracks of (`TrackParams`).
        weights: reward coefficients.
        mamdani, sugeno: the fuzzy systems r_vd infers with (fars_jax.fuzzy pytrees).
        start_pos_noise .. start_angvel_noise: uniform start perturbations (m, deg,
            deg, m/s, rad/s), see `EnvConfig`.
        pass_margin: the centre must cross this far inside the opening's edge, m.
        miss_ends_episode: 1 = crossing the active gate's plane outside the opening
            ends the episode (and pays `die`); 0 = it does not (the paper ends
            episodes on collision only).
        entry_offset: a, m: on the exit side of the active gate the approach distance
            runs through the entry point g - a n (`approach_distance`); 0 = the
            straight distance to the centre from either side.
    """

    track: TrackParams
    weights: RewardWeights
    mamdani: Any
    sugeno: Any
    start_pos_noise: jax.Array | float
    start_yaw_noise_deg: jax.Array | float
    start_tilt_noise_deg: jax.Array | float
    start_vel_noise: jax.Array | float
    start_angvel_noise: jax.Array | float
    pass_margin: jax.Array | float
    miss_ends_episode: jax.Array | float
    entry_offset: jax.Array | float


def _with_rules(system: Any, method: str, rules: str) -> Any:
    from fars_jax.fuzzy import vd_system

    table = vd_system(method, rules).rules
    if table.consequents.shape != system.rules.consequents.shape:
        raise ValueError(
            f"rules={rules!r} has {table.consequents.shape[0]} rules; this fuzzy "
            f"system has {system.rules.consequents.shape[0]} (a custom spec keeps "
            "its own)"
        )
    return system.replace(rules=table)


def _with_mf(system: Any, name: str, value: float) -> Any:
    """``mf.<input>.<term>.<k>`` -> the system with that parameter set."""
    parts = name.split(".")
    if len(parts) != 4 or not parts[3].isdigit():
        raise ValueError(
            f"{name!r}: expected mf.<input>.<term>.<k>, e.g. mf.distance.near.3"
        )
    _, var_name, term, k = parts
    names = [v.name for v in system.inputs]
    if var_name not in names:
        raise ValueError(f"{name!r}: unknown input {var_name!r}; valid: {names}")
    i = names.index(var_name)
    var = system.inputs[i]
    t = var.term_index(term)
    from fars_jax.fuzzy import membership

    n = membership.num_params(var.mfs[t])
    if int(k) >= n:
        raise ValueError(f"{name!r}: {var.mfs[t]} has parameters 0..{n - 1}")
    new_var = var.replace(params=var.params.at[t, int(k)].set(value))
    inputs = tuple(new_var if j == i else v for j, v in enumerate(system.inputs))
    return system.replace(inputs=inputs)


def set_field(params: EnvParams, name: str, value: Any) -> EnvParams:
    """``params`` with one field set by its sweep name (`SWEEPABLE_FIELDS`).

    Raises:
        ValueError: an unknown name (the message lists the valid ones) or a value of
        the wrong kind.
    """
    if name == TRACK_FIELD:
        return params.replace(track=track_params(str(value)))
    if name == "rules":
        return params.replace(
            mamdani=_with_rules(params.mamdani, "mamdani", str(value)),
            sugeno=_with_rules(params.sugeno, "sugeno", str(value)),
        )
    if isinstance(value, str | bool):
        raise ValueError(f"{name}={value!r}: expected a number")
    value = float(value)
    if name.startswith("mf."):
        return params.replace(
            mamdani=_with_mf(params.mamdani, name, value),
            sugeno=_with_mf(params.sugeno, name, value),
        )
    if name in WEIGHT_FIELDS:
        return params.replace(weights=params.weights.replace(**{name: value}))
    if name in ENV_SCALARS:
        return params.replace(**{name: value})
    raise ValueError(
        f"{name!r} is not a sweepable env field; valid: {', '.join(SWEEPABLE_FIELDS)}"
    )


def as_arrays(params: EnvParams) -> EnvParams:
    """Every leaf as a float32 (or its own dtype) array: a fixed pytree for vmap."""

    def leaf(x):
        number = isinstance(x, int | float) and not isinstance(x, bool)
        return jnp.asarray(x, jnp.float32 if number else None)

    return jax.tree.map(leaf, params)
