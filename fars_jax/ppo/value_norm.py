"""rl_games' value normalisation (``normalize_value: True``, IsaacLab's quadcopter).

The critic predicts values in units of a running mean and std of its targets: the
loss regresses the network's output on the normalised GAE targets, and the rollout
side (GAE, the time-limit bootstrap) reads the output denormalised. Without it the
value loss and its gradient scale with the returns; with one gradient clip over
actor and critic together (``max_grad_norm``) the critic's gradient can set every
step's size (docs/RESULTS.md, finding 8).

As rl_games' ``RunningMeanStd`` (``rl_games/algos_torch/running_mean_std.py``) and
its use in ``a2c_common.prepare_dataset``: once an iteration, before the SGD epochs,
the statistics take in the behaviour critic's values and then its returns (two
Welford updates, in that order); normalised targets are clamped to +-`VALUE_CLAMP`,
and so is the network's output before it is denormalised; the std is
``sqrt(var + VALUE_STD_EPS)``. The statistics are Brax's ``running_statistics``
(the observation normaliser's), on a scalar. rl_games starts from a prior of one
sample with mean 0 and variance 1; Brax's Welford state starts empty (std 1 until
the first update), which differs only in the first iteration's 1 / (1 + batch)
weight.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.training.acme import running_statistics

VALUE_CLAMP = 5.0
"""Normalised values are clamped to +-this both ways (rl_games' RunningMeanStd)."""
VALUE_STD_EPS = 1e-5
"""Added to the variance before the square root (rl_games' ``epsilon``)."""
VALUE_METRICS = ("value_norm_mean", "value_norm_std")
"""Per-iteration metrics of runs with ``value_normalization``: the statistics the
iteration's loss used."""


def init_value_stats() -> running_statistics.RunningStatisticsState:
    """Empty statistics of a scalar (mean 0, std 1 until the first update)."""
    return running_statistics.init_state(
        jax.ShapeDtypeStruct((), jnp.float32), std_eps=VALUE_STD_EPS
    )


def update_value_stats(
    stats: running_statistics.RunningStatisticsState,
    values: jax.Array,
    returns: jax.Array,
    axis_name: str | None = None,
) -> running_statistics.RunningStatisticsState:
    """The statistics after taking in ``values`` and then ``returns`` (any equal
    shapes: every element one sample), rl_games' order. ``axis_name``: the mesh
    axis the samples are split over (the counts and sums are summed over it)."""
    for batch in (values, returns):
        stats = running_statistics.update(stats, batch, pmap_axis_name=axis_name)
    return stats


def normalize_value(
    value: jax.Array, stats: running_statistics.RunningStatisticsState
) -> jax.Array:
    """Raw values -> the critic's units, clamped to +-VALUE_CLAMP."""
    return running_statistics.normalize(value, stats, max_abs_value=VALUE_CLAMP)


def denormalize_value(
    output: jax.Array, stats: running_statistics.RunningStatisticsState
) -> jax.Array:
    """The critic's output (clamped to +-VALUE_CLAMP) -> raw values."""
    clamped = jnp.clip(output, -VALUE_CLAMP, VALUE_CLAMP)
    return running_statistics.denormalize(clamped, stats)
