"""The numbers the FARS paper reports, as data, so the table can print them beside ours.

The paper (Sahin et al., fuzzy-logic adaptive reward shaping for PPO drone racing) gives
its results as figures plus a few statements in the text; it does not publish a table of
per-seed values. What is recorded here is exactly what the text states, nothing read off
the plots:

- Easy (6 gates): the final gate is passed in more than 95% of the episodes, and gate
  passing converges within about 50 epochs.
- Medium (8 gates): the final gate is passed in more than 90% of the episodes, and gate
  passing converges within about 60 epochs.
- Hard (8 gates): Mamdani passes the final gate in more than 90% of the episodes,
  with the lowest variance over seeds of the three formulations; the fuzzy
  formulations converge near 100 epochs, the non-fuzzy one near 150.

A field is ``None`` where the paper states nothing for that (scenario, formulation).
One paper "epoch" is one PPO iteration (one rollout of every environment plus its
update), which is what ``iteration`` counts in ``metrics.jsonl``.
"""

from __future__ import annotations

from dataclasses import dataclass

SCENARIOS: tuple[str, ...] = ("easy", "medium", "hard")
"""Scenario names, in the paper's order (same strings as ``fars_jax.env.SCENARIOS``)."""

FORMULATIONS: tuple[str, ...] = ("nonfuzzy", "mamdani", "sugeno")
"""Reward formulations, in the paper's order (as ``fars_jax.env.REWARDS``)."""

NUM_GATES: dict[str, int] = {"easy": 6, "medium": 8, "hard": 8}
"""Gates per track in each scenario."""

PAPER_SEEDS: tuple[int, ...] = (5, 8, 16, 32, 36)
"""The seeds of the paper's study."""


@dataclass(frozen=True)
class PaperClaim:
    """What the paper states for one (scenario, formulation).

    Attributes:
        final_gate_success_above: lower bound on the final-gate success rate, as a
            fraction in [0, 1] (the paper says "above X%"), or None if not stated.
        convergence_epochs: the epoch near which gate passing converges ("within
            about N epochs"), or None if not stated.
        lowest_variance: True where the paper says this formulation has the lowest
            variance over seeds in its scenario.
        note: the paper's statement in words.
    """

    final_gate_success_above: float | None
    convergence_epochs: int | None
    lowest_variance: bool = False
    note: str = ""

    @property
    def success_text(self) -> str:
        """The success claim as printed in the table, e.g. ``> 95%``."""
        if self.final_gate_success_above is None:
            return "n/s"
        return f"> {100 * self.final_gate_success_above:.0f}%"

    @property
    def convergence_text(self) -> str:
        """The convergence claim as printed in the table, e.g. ``~50``."""
        if self.convergence_epochs is None:
            return "n/s"
        return f"~{self.convergence_epochs}"


_EASY = PaperClaim(0.95, 50, note="final gate > 95%; gates converge within ~50 epochs")
_MEDIUM = PaperClaim(
    0.90, 60, note="final gate > 90%; gates converge within ~60 epochs"
)

PAPER_NUMBERS: dict[str, dict[str, PaperClaim]] = {
    "easy": dict.fromkeys(FORMULATIONS, _EASY),
    "medium": dict.fromkeys(FORMULATIONS, _MEDIUM),
    "hard": {
        "nonfuzzy": PaperClaim(None, 150, note="converges near 150 epochs"),
        "mamdani": PaperClaim(
            0.90,
            100,
            lowest_variance=True,
            note="final gate > 90% with the lowest variance; converges near 100 epochs",
        ),
        "sugeno": PaperClaim(None, 100, note="converges near 100 epochs"),
    },
}
"""``PAPER_NUMBERS[scenario][formulation]``: the paper's statement for that cell."""


def claim(scenario: str, formulation: str) -> PaperClaim:
    """The paper's claim for one cell; an empty claim for names the paper lacks."""
    return PAPER_NUMBERS.get(scenario, {}).get(formulation, PaperClaim(None, None))
