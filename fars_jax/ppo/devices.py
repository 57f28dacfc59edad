"""Runs spread over the local devices: the stacked run axis sharded, no collectives.

Runs are independent, so a sweep of R runs on D devices is R/D runs per device, each
device computing its own with ``jax.shard_map`` over a one-axis mesh (``"runs"``). The
run count is padded to a multiple of D with copies of the last run; the copies are
dropped from every output (metrics, checkpoints), so a folder never holds them and
can be resumed on another device count.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

AXIS = "runs"


def resolve_devices(request: str | int | None) -> int:
    """``--devices`` (``all``, a positive count or None = 1) -> a device count.

    Raises:
        ValueError: not a count, or more devices than this process has.
    """
    available = jax.local_device_count()
    if request is None:
        return 1
    if request == "all":
        return available
    try:
        n = int(request)
    except ValueError:
        raise ValueError(f"--devices {request!r}: expected all or a count") from None
    if not 1 <= n <= available:
        raise ValueError(
            f"--devices {n}: this process has {available} device(s) "
            f"({jax.local_devices()[0].platform}); pass 1..{available} or all"
        )
    return n


def runs_mesh(num_devices: int, axis: str = AXIS) -> Mesh:
    """A one-axis mesh (``axis``, default ``"runs"``) over the first ``num_devices``
    local devices."""
    return Mesh(np.asarray(jax.local_devices()[:num_devices]), (axis,))


def padded(num_runs: int, num_devices: int) -> int:
    """The run count rounded up to a multiple of the device count."""
    return -(-num_runs // num_devices) * num_devices


def pad_runs(tree: Any, num: int) -> Any:
    """Leaves (R, ...) -> (num, ...), the last run repeated (num >= R)."""

    def pad(x):
        extra = num - x.shape[0]
        if extra == 0:
            return x
        return jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)])

    return jax.tree.map(pad, tree)


def unpad_runs(tree: Any, num: int) -> Any:
    """The first ``num`` runs of every leaf (drops the padding copies)."""
    return jax.tree.map(lambda x: x[:num], tree)


def shard_runs(tree: Any, mesh: Mesh) -> Any:
    """Every leaf placed with its leading (run) axis split over the mesh."""
    return jax.device_put(tree, NamedSharding(mesh, P(AXIS)))


def spread_runs(tree: Any, num_devices: int) -> tuple[Any, Mesh]:
    """Leaves (R, ...) padded to a multiple of ``num_devices`` (`pad_runs`) and split
    over that many local devices; returns (the placed tree, its mesh)."""
    mesh = runs_mesh(num_devices)
    num = padded(jax.tree.leaves(tree)[0].shape[0], num_devices)
    return shard_runs(pad_runs(tree, num), mesh), mesh


def over_runs(fn: Callable, mesh: Mesh, in_specs: Any = None) -> Callable:
    """``shard_map(fn)`` with the run axis split (``in_specs``: the arguments', default
    every one split) and every output split on it: each device runs ``fn`` on its own
    runs, no collective."""
    split = P(AXIS)
    return jax.shard_map(
        fn,
        mesh=mesh,
        in_specs=split if in_specs is None else in_specs,
        out_specs=split,
        check_vma=False,
    )


def sharded_chunk(chunk: Callable, mesh: Mesh) -> Callable:
    """``jit(shard_map(vmap(chunk)))``: each device runs ``chunk`` on its own runs;
    ``(states, num_iterations) -> (states, metrics)``, num_iterations static."""

    @functools.partial(jax.jit, static_argnums=1)
    def run(states, num_iterations):
        return over_runs(jax.vmap(lambda s: chunk(s, num_iterations)), mesh)(states)

    return run
