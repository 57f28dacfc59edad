"""The string options of the package's configs, checked in one place.

Each config module lists its string fields with their choices (`ENV_CHOICES` in
`fars_jax.env.racing`, `PPO_CHOICES` in `fars_jax.ppo.config`); both validate through
`check_choices`, and the CLIs print the same lists in ``--help``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

TRACK_FIELD = "scenario"
"""The sweep field of the track family (a name of `SCENARIOS`): runs of several
scenarios in one program (`EnvParams.track`, ``--sweep scenario=easy,hard``); here,
outside the JAX modules, so the experiment scripts name it without importing JAX."""

CAMERAS = ("chase", "top", "side")
"""The video cameras (``fars_jax.render.camera_poses``), for ``fars-eval --video`` and
``fars_jax.replay --video``: here so the CLIs list them without importing MuJoCo."""


def check_choices(config: Any, choices: Mapping[str, Sequence[str]]) -> None:
    """Raise ValueError naming the field and its valid choices for the first string
    field of ``config`` whose value is not one of them."""
    for name, valid in choices.items():
        value = getattr(config, name)
        if value not in valid:
            raise ValueError(
                f"unknown {name} {value!r}; valid choices: {', '.join(valid)}"
            )


def describe_choices(choices: Mapping[str, Sequence[str]]) -> str:
    """``"gae: prefix_scan|brax_scan; activation: elu|relu"`` for ``--help``."""
    return "; ".join(f"{k}: {'|'.join(v)}" for k, v in choices.items())
