"""The paper's three track scenarios and the fixed arena they live in.

Every length is in metres, every angle in degrees (converted where used).
"""

from __future__ import annotations

import dataclasses
import types
from collections.abc import Mapping

MAX_GATES = 8
"""Gates held by the MuJoCo model (the most any scenario uses)."""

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
        if min(self.lateral_choices) <= self.lateral_jitter:
            raise ValueError("lateral_jitter must keep every inner gate off y = 0")

    @property
    def gate_radius(self) -> float:
        """Half the opening (the square's half side), m."""
        return 0.5 * self.gate_diameter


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
