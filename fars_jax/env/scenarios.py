"""The paper's three track scenarios and the fixed arena they live in.

Every length is in metres, every angle in degrees (converted where used).
"""

from __future__ import annotations

import dataclasses
import types
from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

MAX_GATES = 8
"""Gates held by the MuJoCo model (the most any scenario uses)."""
MAX_CHOICES = 8
"""Most values a scenario's spacing, height or lateral choice list may hold (the
traced `TrackParams` pads every list to this length)."""

LATERAL_CHOICES: tuple[float, ...] = (0.5, 0.75, 1.0, 1.25, 1.5, 1.75)
"""|y| offsets of the zigzag's inner gates before the uniform perturbation."""

ARENA_LOW: tuple[float, float, float] = (-3.0, -4.0, 0.0)
ARENA_HIGH: tuple[float, float, float] = (14.0, 4.0, 4.0)
"""Fixed axis-aligned arena bounds (world frame) for every scenario. The drone's centre
leaving them ends the episode. They contain every start pose, gate and goal that
`sample_track` can produce (checked by tests/test_env_track.py)."""

PARK_POS: tuple[float, float, float] = (0.0, 0.0, -10.0)
"""Where gates a scenario does not use are parked: 10 m below the floor."""


@dataclasses.dataclass(frozen=True)
class Scenario:
    """Parameters of one zigzag track family (Sahin et al., FARS).

    Attributes:
        name: scenario name.
        num_gates: gates on the track (<= MAX_GATES).
        gate_diameter: side of the square opening, m (the paper's gate diameter).
        spacing_choices: gate-to-gate spacing along +x, drawn per gap, m.
        height_choices: gate centre heights, drawn per gate, m.
        yaw_max_deg: gate yaw is uniform in [-yaw_max_deg, yaw_max_deg].
        lateral_choices: |y| of the inner gates before the perturbation, m.
        lateral_jitter: uniform perturbation of |y| in [-jitter, jitter], m.
        start_distance: (min, max) distance of the nominal start before gate 0, m.
        goal_distance: distance of the goal after the last gate along its normal, m.
    """

    name: str
    num_gates: int
    gate_diameter: float
    spacing_choices: tuple[float, ...]
    height_choices: tuple[float, ...]
    yaw_max_deg: float
    lateral_choices: tuple[float, ...] = LATERAL_CHOICES
    lateral_jitter: float = 0.1
    start_distance: tuple[float, float] = (1.5, 2.0)
    goal_distance: float = 1.5

    def __post_init__(self):
        if not 2 <= self.num_gates <= MAX_GATES:
            raise ValueError(f"num_gates must be in [2, {MAX_GATES}]")
        for name in ("spacing_choices", "height_choices", "lateral_choices"):
            if not 1 <= len(getattr(self, name)) <= MAX_CHOICES:
                raise ValueError(f"{name} must hold 1 to {MAX_CHOICES} values")
        if min(self.lateral_choices) <= self.lateral_jitter:
            raise ValueError("lateral_jitter must keep every inner gate off y = 0")

    @property
    def gate_radius(self) -> float:
        """Half the opening (the square's half side), m."""
        return 0.5 * self.gate_diameter

    def track_params(self) -> TrackParams:
        """This scenario as traced arrays (`TrackParams`, what `sample_track` and
        the env's reset read)."""

        def padded(values: tuple[float, ...]) -> tuple[jax.Array, jax.Array]:
            arr = np.zeros(MAX_CHOICES, np.float32)
            arr[: len(values)] = values
            return jnp.asarray(arr), jnp.asarray(len(values), jnp.int32)

        spacing, num_spacing = padded(self.spacing_choices)
        heights, num_heights = padded(self.height_choices)
        lateral, num_lateral = padded(self.lateral_choices)
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        return TrackParams(
            num_gates=jnp.asarray(self.num_gates, jnp.int32),
            gate_radius=f32(self.gate_radius),
            spacing=spacing,
            num_spacing=num_spacing,
            heights=heights,
            num_heights=num_heights,
            lateral=lateral,
            num_lateral=num_lateral,
            lateral_jitter=f32(self.lateral_jitter),
            yaw_max_deg=f32(self.yaw_max_deg),
            start_distance=f32(self.start_distance),
            goal_distance=f32(self.goal_distance),
        )


@struct.dataclass
class TrackParams:
    """A `Scenario` as a pytree of arrays, so runs of different scenarios vmap into
    one program (`EnvParams.track`; the sweep field ``scenario``). Choice lists are
    padded to `MAX_CHOICES`; ``num_*`` say how many entries are real.

    Attributes (shapes):
        num_gates: int32 ().  gate_radius: ().
        spacing, heights, lateral: (MAX_CHOICES,) choices; num_spacing,
            num_heights, num_lateral: int32 () their lengths.
        lateral_jitter, yaw_max_deg, goal_distance: ().  start_distance: (2,).
    """

    num_gates: jax.Array
    gate_radius: jax.Array
    spacing: jax.Array
    num_spacing: jax.Array
    heights: jax.Array
    num_heights: jax.Array
    lateral: jax.Array
    num_lateral: jax.Array
    lateral_jitter: jax.Array
    yaw_max_deg: jax.Array
    start_distance: jax.Array
    goal_distance: jax.Array


_SCENARIOS = {
    "easy": Scenario(
        name="easy",
        num_gates=6,
        gate_diameter=0.60,
        spacing_choices=(1.5, 1.75, 2.0),
        height_choices=(1.0,),
        yaw_max_deg=10.0,
    ),
    "medium": Scenario(
        name="medium",
        num_gates=8,
        gate_diameter=0.60,
        spacing_choices=(1.0, 1.25, 1.5),
        height_choices=(0.5, 1.0, 1.5, 2.0),
        yaw_max_deg=10.0,
    ),
    "hard": Scenario(
        name="hard",
        num_gates=8,
        gate_diameter=0.45,
        spacing_choices=(1.0, 1.25, 1.5),
        height_choices=(0.5, 1.0, 1.5, 2.0),
        yaw_max_deg=60.0,
    ),
}

SCENARIOS: Mapping[str, Scenario] = types.MappingProxyType(_SCENARIOS)
"""Scenario name -> parameters: "easy", "medium", "hard"."""


def track_params(scenario: str | Scenario | TrackParams) -> TrackParams:
    """`TrackParams` of a scenario name or `Scenario` (passed through if given)."""
    if isinstance(scenario, TrackParams):
        return scenario
    return get_scenario(scenario).track_params()


def get_scenario(scenario: str | Scenario) -> Scenario:
    """Returns the Scenario for a name (or passes a Scenario through).

    Raises:
        ValueError: for an unknown name; the message lists the valid ones.
    """
    if isinstance(scenario, Scenario):
        return scenario
    try:
        return SCENARIOS[scenario]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown scenario {scenario!r}; valid choices: {tuple(SCENARIOS)}"
        ) from None
