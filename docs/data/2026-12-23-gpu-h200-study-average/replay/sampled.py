"""Exported Hard policies flown in MuJoCo's C engine on fars-eval's tracks with
their deterministic action (fars-eval's mode: tanh of the Gaussian's mean), with
the stochastic policy's expected action (fars-eval's "mean", a Gauss-Hermite sum as
`fars_jax.ppo.evaluate.expected_action`) and with actions sampled from the policy
as in training (tanh of mean + scale * noise, Brax's NormalTanhDistribution: scale
= softplus(raw) + 0.001): per policy the final-gate success of each on the same
tracks, and the policy's mean scale (pre-tanh) along the sampled flights.

    python sampled.py EPISODES POLICY.npz [POLICY.npz ...] > sampled.md
"""

from __future__ import annotations

import functools
import sys

import numpy as np

from fars_jax.export import act, load_npz, network_output, read_metadata
from fars_jax.ppo.evaluate import QUADRATURE_NODES
from fars_jax.replay import eval_starts, fly, policy_env

MIN_STD = 0.001  # brax.training.distribution.NormalTanhDistribution's
POLICIES = ("mode", "mean", "sampled")


def loc_scale(weights, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Gaussian's mean and scale before the tanh, each (1, action_size)."""
    n = weights.action_size
    out = network_output(weights, obs)
    return out[..., :n], np.logaddexp(0.0, out[..., n:]) + MIN_STD  # softplus


def sampler(weights, rng: np.random.Generator, scales: list[float]):
    """obs (1, obs_size) -> a sampled action (1, action_size); appends each
    step's mean scale to ``scales``."""

    def policy(obs: np.ndarray) -> np.ndarray:
        loc, scale = loc_scale(weights, obs)
        scales.append(float(scale.mean()))
        return np.tanh(loc + scale * rng.standard_normal(loc.shape)).astype(np.float32)

    return policy


def expected(weights, obs: np.ndarray) -> np.ndarray:
    """E[tanh(mean + scale * noise)] per action dimension, (1, action_size)."""
    loc, scale = loc_scale(weights, obs)
    nodes, w = np.polynomial.hermite.hermgauss(QUADRATURE_NODES)
    x = loc[..., None] + scale[..., None] * (np.sqrt(2.0) * nodes)
    return np.sum(np.tanh(x) * (w / np.sqrt(np.pi)), axis=-1).astype(np.float32)


def main() -> None:
    episodes, paths = int(sys.argv[1]), sys.argv[2:]
    print("| policy | final gate %: mode | mean | sampled | mean scale (sampled) |")
    print("|---|---|---|---|---|")
    for path in paths:
        meta, weights = read_metadata(path), load_npz(path)
        assert weights.output != "clip", "a tanh-normal policy"
        env = policy_env(meta, None)
        starts = eval_starts(env, 5000, 1_000_003, first=episodes)
        rng, scales = np.random.default_rng(0), []
        laps = {}
        for name, policy in (("mode", functools.partial(act, weights)),
                             ("mean", functools.partial(expected, weights)),
                             ("sampled", sampler(weights, rng, scales))):  # fmt: skip
            flights = [fly(env.mj_model, policy, s, env.config, env.episode_length)
                       for s in starts]  # fmt: skip
            laps[name] = np.mean([f.gates_passed >= f.track.num_gates for f in flights])
        print(f"| {meta['reward']} seed {meta['seed']} ({meta['weights']} weights) | "
              + " | ".join(f"{100 * laps[p]:.1f}" for p in POLICIES)
              + f" | {np.mean(scales):.3f} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
