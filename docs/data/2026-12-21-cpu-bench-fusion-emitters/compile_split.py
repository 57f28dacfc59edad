"""Trace / lower / compile seconds of the tiny trainer chunk (1 run, 4 envs x 4 steps,
the suite's sizes, with the suite's JAX_DISABLE_MOST_OPTIMIZATIONS=1), then two calls
of it and the sum of its reward metric (the same with either emitter). Run it once
with XLA_FLAGS unset and once with XLA_FLAGS=--xla_cpu_use_fusion_emitters=false
(JAX_PLATFORMS=cpu, PYTHONPATH=repo root)."""

import os
import time

os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from fars_jax.env import AutoReset, make  # noqa: E402
from fars_jax.ppo.config import preset  # noqa: E402
from fars_jax.ppo.train import Trainer  # noqa: E402

cfg = preset(
    "cpu", num_envs=4, horizon=4, chunk_iterations=1, update_epochs=1, num_minibatches=1
)
trainer = Trainer(cfg, make("easy", "mamdani"), train_wrapper=AutoReset)
states = trainer.init_runs(
    jax.random.split(jax.random.PRNGKey(0), 1), jnp.zeros(1, jnp.int32)
)
t0 = time.perf_counter()
traced = trainer.run_chunk.trace(states, 1)
t1 = time.perf_counter()
lowered = traced.lower()
t2 = time.perf_counter()
chunk = lowered.compile()
t3 = time.perf_counter()
print(f"trace {t1 - t0:.1f} lower {t2 - t1:.1f} compile {t3 - t2:.1f}")
calls = []
for _ in range(2):
    t = time.perf_counter()
    out = jax.block_until_ready(chunk(states))
    calls.append(time.perf_counter() - t)
total = float(np.asarray(out[1]["reward/total"]).sum())
print(f"run1 {calls[0]:.2f} run2 {calls[1]:.2f}", total)
