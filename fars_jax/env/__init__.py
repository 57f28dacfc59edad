"""MJX quadrotor racing: procedural zigzag tracks, the three FARS reward formulations.

from fars_jax.env import make, REWARDS, SCENARIOS, AutoReset, sample_track
env = make("easy", "mamdani")
params = env.params.replace(track=track_params("hard"))   # the scenario is data
"""

from fars_jax.env.racing import (
    OBS_LAYOUT,
    EnvConfig,
    RacingEnv,
    make,
    make_config,
    observation_feature_names,
)
from fars_jax.env.rewards import REWARDS, RewardWeights
from fars_jax.env.scenarios import SCENARIOS, Scenario, TrackParams, track_params
from fars_jax.env.track import Track, sample_track
from fars_jax.env.wrappers import AutoReset, batched_step

__all__ = [
    "OBS_LAYOUT",
    "REWARDS",
    "SCENARIOS",
    "AutoReset",
    "EnvConfig",
    "RacingEnv",
    "RewardWeights",
    "Scenario",
    "Track",
    "TrackParams",
    "batched_step",
    "make",
    "make_config",
    "observation_feature_names",
    "sample_track",
    "track_params",
]
