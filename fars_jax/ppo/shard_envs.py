"""One run's environments spread over the local devices (``fars-train --shard envs``).

The counterpart of ``fars_jax.ppo.devices`` (which splits the *runs* and needs no
communication): here every device steps ``num_envs / D`` of each run's envs and holds
a replica of everything else (parameters, optimiser, normaliser, lr, key). Inside
``jax.shard_map`` over a one-axis mesh (``"envs"``) the Trainer (``env_axis``) turns
each reduction over envs into a collective, as Brax's ``pmap`` PPO does: gradients
and loss metrics ``pmean``, the normaliser's counts and sums ``psum``
(``running_statistics.update(pmap_axis_name=...)``), the advantages normalised with
the global mean and std, rollout statistics and episode sums over all envs. So the
KL that adapts the lr and stops an epoch, and so every parameter, is the same on
every device.

Minibatches are built per block: ``PPOConfig.env_shards`` B equal blocks of envs,
each permuted with its own key, minibatch m joining every block's m-th slice. With
B a multiple of D each device owns whole blocks and builds its part of minibatch m
without communication, and the same B on one device trains the same minibatches
(B = 1 is one permutation of all envs, the unsharded default). Per-env randomness
(reset keys, action noise, the entropy's sample) is drawn for all envs and sliced, so
it does not depend on D. Checkpoints hold the ordinary (unsharded) layout: a folder
trained on D devices resumes and evaluates on one.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import jax
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from fars_jax.ppo.config import PPOConfig
from fars_jax.ppo.devices import runs_mesh
from fars_jax.ppo.train import RunState, Trainer

AXIS = "envs"
SHARD_MODES = ("runs", "envs")
"""``fars-train --shard``: split the runs over the devices, or each run's envs."""


def check_env_shards(config: PPOConfig, num_devices: int) -> None:
    """Raise ValueError unless ``config`` can shard its envs over ``num_devices``.

    Each device must hold whole blocks (``env_shards`` a multiple of the device
    count; with 1 device anything goes), and the loss must be the prefix-scan one.
    """
    if num_devices == 1:
        return
    if config.env_shards % num_devices:
        raise ValueError(
            f"--shard envs over {num_devices} devices needs env_shards divisible by "
            f"{num_devices} (each device permutes whole env blocks), got "
            f"env_shards={config.env_shards}: pass --set env_shards={num_devices} on "
            "a new folder, a device count that divides it, or --shard runs"
        )
    if config.gae != "prefix_scan":
        raise ValueError(
            f"--shard envs needs gae=prefix_scan (Brax's loss, gae={config.gae!r}, "
            "normalises advantages per device)"
        )


def env_shards_for(config: PPOConfig, num_devices: int) -> PPOConfig:
    """A new folder's config for ``--shard envs`` on ``num_devices``: env_shards set
    to the device count where it is 1 (else kept), validated.

    Raises:
        ValueError: num_envs or the minibatch size not divisible (the message names
        the numbers and the sizes that work), or as `check_env_shards`.
    """
    import dataclasses

    if config.env_shards == 1 and num_devices > 1:
        per = config.num_minibatches * num_devices
        if config.num_envs % per:
            raise ValueError(
                f"--shard envs over {num_devices} devices: num_envs={config.num_envs} "
                f"in num_minibatches={config.num_minibatches} minibatches must split "
                f"evenly over the devices, so num_envs must be a multiple of {per} "
                f"(e.g. --num-envs {max(per, config.num_envs // per * per)}); or pass "
                "fewer --devices, or --shard runs"
            )
        config = dataclasses.replace(config, env_shards=num_devices)
    check_env_shards(config, num_devices)
    return config


def envs_mesh(num_devices: int) -> Mesh:
    """A one-axis mesh (``"envs"``) over the first ``num_devices`` local devices."""
    return runs_mesh(num_devices, AXIS)


def state_specs(states: RunState) -> RunState:
    """PartitionSpecs of stacked run states (leading run axis R): the env leaves
    (``env_state``, ``episode_return``, ``episode_length``: (R, num_envs, ...)) split
    on their env axis, every other leaf replicated."""
    specs = jax.tree.map(lambda _: P(), states)
    split = P(None, AXIS)
    return specs.replace(
        env_state=jax.tree.map(lambda _: split, states.env_state),
        episode_return=split,
        episode_length=split,
    )


def shard_states(states: RunState, mesh: Mesh) -> RunState:
    """Stacked run states placed on ``mesh``: env leaves split, the rest replicated."""
    shardings = jax.tree.map(
        lambda spec: NamedSharding(mesh, spec),
        state_specs(states),
        is_leaf=lambda x: isinstance(x, P),
    )
    return jax.device_put(states, shardings)


def sharded_chunk(trainer: Trainer, mesh: Mesh) -> Callable:
    """``jit(shard_map(vmap(chunk)))`` with every run's envs split over ``mesh``:
    ``(states, num_iterations) -> (states, metrics)``, num_iterations static; the
    states keep `state_specs`' layout, the metrics (R, K) are replicated."""
    sharded = Trainer(trainer.config, trainer.env, trainer.train_wrapper, env_axis=AXIS)

    @functools.partial(jax.jit, static_argnums=1)
    def run(states: RunState, num_iterations: int) -> tuple[RunState, Any]:
        specs = state_specs(states)
        body = jax.vmap(lambda s: sharded.chunk(s, num_iterations))
        return jax.shard_map(
            body,
            mesh=mesh,
            in_specs=(specs,),
            out_specs=(specs, P()),
            check_vma=False,
        )(states)

    return run
