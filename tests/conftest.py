"""Suite-wide settings: CPU only, and a persistent compilation cache for the session.

MJX programs take tens of seconds to compile on CPU; several tests build the same
programs (same model, same sizes), so a cache shared by the whole run (every
pytest-xdist worker and every subprocess) saves minutes.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

# `make test` runs pytest from tests/, and `experiments` is not part of the installed
# package: the repository root on sys.path, for every test module and worker.
ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# The suite is XLA-compile bound and its programs are tiny: LLVM's expensive passes
# buy nothing there. JAX's testing switch (backend optimisation level 0, those passes
# off) cut the tiny fars-train's wall from 92 to 54 s on the 2-core CPU; set before
# jax is imported, and inherited by every subprocess a test starts.
os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")
# XLA:CPU's fusion emitters (MLIR, the default) take twice as long to compile the tiny
# trainer chunk as the classic LLVM emitters (14 against 27-36 s on the 2-core CPU, the
# same metrics); the suite runs its programs a few times, so compilation is what counts.
TEST_XLA_FLAGS = "--xla_cpu_use_fusion_emitters=false"
# once: pytest-xdist's workers import this again with the controller's environment
_flags = os.environ.get("XLA_FLAGS", "")
if TEST_XLA_FLAGS not in _flags.split():
    os.environ["XLA_FLAGS"] = f"{_flags} {TEST_XLA_FLAGS}".strip()

import jax  # noqa: E402
import pytest  # noqa: E402

_CACHE = os.environ.get("FARS_TEST_JAX_CACHE") or tempfile.mkdtemp(
    prefix="fars-jax-cache-"
)
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
# ... and the same cache for every subprocess a test starts (fars-train/-eval, forced
# devices, jax.distributed). PYTHONHASHSEED fixed there, so that any set iterated
# while tracing (the trainer's metric names were one, now a tuple) orders the program
# alike in every subprocess. (This process's seed is whatever pytest got.)
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", _CACHE)
# pytest-xdist's workers start from the controller's environment: one cache for all
os.environ.setdefault("FARS_TEST_JAX_CACHE", _CACHE)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
os.environ.setdefault("PYTHONHASHSEED", "0")

# The tiny fars-train run of test_ppo_cli and test_export (racing env, 2 formulations
# x 2 seeds, 8 envs x 8 steps, 2 iterations, a checkpoint each).
TINY = [
    "--scenario", "easy", "--rewards", "mamdani,nonfuzzy", "--seeds", "3,4",
    "--num-envs", "8", "--horizon", "8", "--iterations", "2", "--chunk", "1",
    "--checkpoint-every", "1", "--preset", "cpu", "--no-progress",
]  # fmt: skip


@pytest.fixture(scope="session")
def tiny_trained_once(tmp_path_factory):
    """fars-train TINY, trained once per session; a module takes its own copy
    (`copy_of_tiny_run`), so what one module writes into it no other module sees."""
    from fars_jax.ppo.cli import train_main

    out = tmp_path_factory.mktemp("tiny") / "run"
    train_main([*TINY, "--out", str(out)])
    return out


def copy_of_tiny_run(tiny_trained_once, tmp_path_factory, name: str):
    """A fresh copy of the session's TINY folder (config, metrics, checkpoints, tb,
    timings: the files fars-train wrote) at ``tmp/name/run``."""
    import shutil

    out = tmp_path_factory.mktemp(name) / "run"
    shutil.copytree(tiny_trained_once, out)
    return out


def probe_config(**overrides):
    """PPO on the probe env (`fars_jax.ppo.probe.TargetProbe`), a contextual bandit:
    discount 0 makes its optimal return exactly 1 per step and lets a few iterations
    find it (test_ppo_core, test_ppo_gaussian)."""
    from fars_jax.ppo.config import PPOConfig

    return PPOConfig(
        num_envs=64,
        horizon=16,
        iterations=30,
        update_epochs=4,
        num_minibatches=4,
        learning_rate=1e-3,
        entropy_cost=0.0,
        kl_target=0.02,
        discount=0.0,
        chunk_iterations=10,
        **overrides,
    )


def train_probe(cfg, seeds=(0, 1), rewards=(0, 1)):
    """(final states, metrics): one program of ``cfg`` on the probe env
    (`fars_jax.ppo.make_train`, vmapped), a run per (seed, formulation) pair."""
    import jax.numpy as jnp

    from fars_jax.ppo.probe import TargetProbe
    from fars_jax.ppo.train import make_train

    train = jax.jit(jax.vmap(make_train(cfg, TargetProbe())))
    keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
    return train(keys, jnp.asarray(rewards))


def assert_learned_the_probe(reward):
    """``reward/total`` (runs, iterations), whose optimum is exactly 1: every run
    starts below 0.75 and averages above 0.9 over its last 3 iterations."""
    import numpy as np

    reward = np.asarray(reward)
    assert np.all(reward[:, 0] < 0.75)
    assert np.all(reward[:, -3:].mean(axis=1) > 0.9), reward[:, -3:]


LOSS_KWARGS = dict(
    entropy_cost=0.01, discounting=0.9, reward_scaling=1.0, gae_lambda=0.95,
    clipping_epsilon=0.2, normalize_advantage=True, vf_coefficient=1.0,
)  # fmt: skip
"""The loss settings of the tests that hold ``ppo_loss`` against Brax's."""


def probe_minibatch(cfg):
    """(trainer, state, data [N, T]): a fresh run of ``cfg`` on the probe env
    (episodes of 5 steps, so truncations are in it) and one rollout of it, envs
    first, as the loss takes it (test_ppo_core, test_ppo_gaussian,
    test_ppo_value_norm)."""
    import jax.numpy as jnp

    from fars_jax.ppo.probe import TargetProbe
    from fars_jax.ppo.train import Trainer

    trainer = Trainer(cfg, TargetProbe(episode_length=5))
    state = trainer.init(jax.random.PRNGKey(0), 0)
    _, _, _, data, _, _ = trainer._rollout(state, jax.random.PRNGKey(1))
    data = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), data)
    return trainer, state, data


def run_on_forced_devices(script: str, *args: str, devices: int, timeout: int = 600):
    """``python -c script *args`` in a subprocess whose CPU backend has ``devices``
    host devices (XLA's flag must be set before JAX starts, hence the subprocess).
    Returns the CompletedProcess (text stdout/stderr)."""
    import subprocess
    import sys

    env = {
        **os.environ,
        "JAX_PLATFORMS": "cpu",
        "XLA_FLAGS": f"{TEST_XLA_FLAGS} "
        f"--xla_force_host_platform_device_count={devices}",
    }
    return subprocess.run(
        [sys.executable, "-c", script, *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
