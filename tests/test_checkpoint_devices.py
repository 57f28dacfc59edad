"""A checkpoint saved under one device layout restores under another (a folder
trained on a GPU evaluates on a CPU machine): saved by a process with 2 forced host
devices, the array sharded over both, restored here on this process's devices."""

from __future__ import annotations

import textwrap

import jax
import jax.numpy as jnp
import numpy as np
from conftest import run_on_forced_devices

from fars_jax.ppo.checkpoint import Checkpoints

SAVE = textwrap.dedent(
    """
    import sys, jax, jax.numpy as jnp, numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
    from fars_jax.ppo.checkpoint import Checkpoints
    assert len(jax.devices()) == 2, jax.devices()
    mesh = Mesh(np.array(jax.devices()), ("runs",))
    x = jax.device_put(jnp.arange(12.0).reshape(4, 3), NamedSharding(mesh, P("runs")))
    assert len(x.sharding.device_set) == 2
    state = {"x": x, "k": jnp.int32(7)}
    Checkpoints(sys.argv[1]).save(3, state, {"iteration": 3})
    """
)


def test_checkpoint_from_another_device_layout_restores_here(tmp_path):
    done = run_on_forced_devices(SAVE, str(tmp_path / "ck"), devices=2, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    abstract = jax.eval_shape(
        lambda: {"x": jnp.zeros((4, 3)), "k": jnp.zeros((), jnp.int32)}
    )
    state, meta = Checkpoints(tmp_path / "ck").restore(abstract)
    assert meta["iteration"] == 3
    np.testing.assert_array_equal(state["x"], np.arange(12.0).reshape(4, 3))
    assert int(state["k"]) == 7
    assert state["x"].sharding.device_set == {jax.devices()[0]}
