"""The FARS velocity-distance reward r_vd(distance to the active gate, speed).

Both variants share the inputs, their normalization, the membership functions
and the rule base; they differ only in the consequents (fuzzy output sets and
centroid defuzzification for Mamdani, constants equal to those sets' centroids
for zero-order Sugeno).

Normalization: u_d = clip(distance / 5 m, 0, 1), u_v = clip(speed / 6 m/s, 0, 1).
The tracks' gates are 1-2 m apart, so "near" (full below 0.5 m, gone by 1.5 m)
is the last approach to a gate and "far" (from 1.5 m, full beyond 3 m) is the
flight from the previous one; "high" speed is full above 3.9 m/s.

Rule table (output term; every rule weight 1):

    ============  ======  ======  ======
    distance      speed:  low     medium  high
    ============  ======  ======  ======
    near                  high    medium  low
    medium                medium  high    medium
    far                   low     medium  high
    ============  ======  ======  ======

i.e. fly fast while far from the gate, slow down near it, and never dawdle far
away. Output terms on [0, 1]: low = trimf(0, 0, 0.5), medium = trimf(0, 0.5, 1),
high = trimf(0.5, 1, 1), centroids 1/6, 1/2, 5/6, so r_vd lies in [1/6, 5/6].
The input terms form a partition of unity, so some rule always fires; the
no-rule default (0.0) is unreachable here but defined for edited systems.
"""

from __future__ import annotations

import copy
from typing import Any

import jax

from fars_jax.fuzzy.mamdani import mamdani
from fars_jax.fuzzy.spec import system_from_spec
from fars_jax.fuzzy.sugeno import sugeno
from fars_jax.fuzzy.system import FuzzySystem, MamdaniSystem, SugenoSystem

VD_METHODS: tuple[str, ...] = ("mamdani", "sugeno")
DISTANCE_SCALE_M: float = 5.0
SPEED_SCALE_MPS: float = 6.0
RESOLUTION: int = 101

_INPUTS: list[dict[str, Any]] = [
    {
        "name": "distance",
        "scale": DISTANCE_SCALE_M,
        "universe": [0.0, 1.0],
        "terms": {
            "near": {"mf": "trapmf", "params": [0.0, 0.0, 0.1, 0.3]},
            "medium": {"mf": "trimf", "params": [0.1, 0.3, 0.6]},
            "far": {"mf": "trapmf", "params": [0.3, 0.6, 1.0, 1.0]},
        },
    },
    {
        "name": "speed",
        "scale": SPEED_SCALE_MPS,
        "universe": [0.0, 1.0],
        "terms": {
            "low": {"mf": "trapmf", "params": [0.0, 0.0, 0.15, 0.35]},
            "medium": {"mf": "trimf", "params": [0.15, 0.35, 0.65]},
            "high": {"mf": "trapmf", "params": [0.35, 0.65, 1.0, 1.0]},
        },
    },
]

_OUTPUT_SETS: dict[str, dict[str, Any]] = {
    "low": {"mf": "trimf", "params": [0.0, 0.0, 0.5]},
    "medium": {"mf": "trimf", "params": [0.0, 0.5, 1.0]},
    "high": {"mf": "trimf", "params": [0.5, 1.0, 1.0]},
}
# Centroids of the triangles above: the Sugeno constants.
_OUTPUT_CONSTANTS: dict[str, float] = {
    "low": 1.0 / 6.0,
    "medium": 0.5,
    "high": 5.0 / 6.0,
}

# (distance term, speed term) -> output term
RULE_TABLE: dict[tuple[str, str], str] = {
    ("near", "low"): "high",
    ("near", "medium"): "medium",
    ("near", "high"): "low",
    ("medium", "low"): "medium",
    ("medium", "medium"): "high",
    ("medium", "high"): "medium",
    ("far", "low"): "low",
    ("far", "medium"): "medium",
    ("far", "high"): "high",
}

# The paper's heuristic read strictly: at every speed nearer is at least as good
# (each column non-increasing with distance; RULE_TABLE breaks this at medium and
# high speed), slow is best near the gate and fast is best far from it.
MONOTONE_RULE_TABLE: dict[tuple[str, str], str] = {
    ("near", "low"): "high",
    ("near", "medium"): "high",
    ("near", "high"): "medium",
    ("medium", "low"): "medium",
    ("medium", "medium"): "medium",
    ("medium", "high"): "medium",
    ("far", "low"): "low",
    ("far", "medium"): "low",
    ("far", "high"): "medium",
}

RULE_TABLES: dict[str, dict[tuple[str, str], str]] = {
    "paper": RULE_TABLE,
    "monotone": MONOTONE_RULE_TABLE,
}
"""Named rule tables of the same shape (`vd_spec(rules=...)`, `--sweep rules=...`)."""


def _check_method(method: str) -> None:
    if method not in VD_METHODS:
        raise ValueError(f"unknown r_vd method {method!r}; choose from {VD_METHODS}")


def vd_spec(method: str = "mamdani", rules: str = "paper") -> dict[str, Any]:
    """JSON-able description of the r_vd system with a named rule table of
    `RULE_TABLES` (a fresh dict each call)."""
    _check_method(method)
    if rules not in RULE_TABLES:
        raise ValueError(
            f"unknown rule table {rules!r}; choose from {tuple(RULE_TABLES)}"
        )
    rules_list = [
        {"if": {"distance": d, "speed": v}, "then": out, "weight": 1.0}
        for (d, v), out in RULE_TABLES[rules].items()
    ]
    if method == "mamdani":
        output: dict[str, Any] = {
            "universe": [0.0, 1.0],
            "resolution": RESOLUTION,
            "terms": _OUTPUT_SETS,
        }
        ops = {"implication": "min", "aggregation": "max", "defuzzify": "centroid"}
    else:
        output = {"terms": {k: {"constant": c} for k, c in _OUTPUT_CONSTANTS.items()}}
        # MATLAB's sugfis names: product implication, sum, weighted average.
        ops = {"implication": "prod", "aggregation": "sum", "defuzzify": "wtaver"}
    spec = {
        "inputs": _INPUTS,
        "output": output,
        "rules": rules_list,
        "and": "min",
        **ops,
    }
    return copy.deepcopy(spec)


def vd_system(method: str = "mamdani", rules: str = "paper") -> FuzzySystem:
    """The r_vd system as a pytree (MamdaniSystem or SugenoSystem)."""
    return system_from_spec(vd_spec(method, rules))


def vd_reward(
    distance_m: jax.Array,
    speed_mps: jax.Array,
    method: str = "mamdani",
    system: FuzzySystem | None = None,
) -> jax.Array:
    """FARS velocity-distance reward.

    Args:
      distance_m: distance to the active gate in metres, any shape.
      speed_mps: speed in m/s, broadcastable with ``distance_m``.
      method: "mamdani" or "sugeno" (static).
      system: optional edited system (e.g. vmapped membership parameters);
        defaults to ``vd_system(method)``. Must match ``method``.
    Returns:
      r_vd in [0, 1] (in [1/6, 5/6] for the default systems), broadcast shape.
    """
    _check_method(method)
    if system is None:
        system = vd_system(method)
    want = MamdaniSystem if method == "mamdani" else SugenoSystem
    if not isinstance(system, want):
        raise ValueError(f"method {method!r} needs a {want.__name__}")
    return _vd_jit(system, distance_m, speed_mps)


@jax.jit
def _vd_jit(system: FuzzySystem, distance_m: jax.Array, speed_mps: jax.Array):
    # One jit at the entry point: eager callers (CLI, notebook, tests) get one
    # compiled program per shape instead of dozens of op-by-op dispatches;
    # inside a caller's jit this is simply inlined.
    infer = mamdani if isinstance(system, MamdaniSystem) else sugeno
    return infer(system, distance_m, speed_mps)
