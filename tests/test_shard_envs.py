"""One run's envs sharded over devices (``--shard envs``; CPU: 4 forced host devices in
a subprocess): 2 runs x 16 envs in 4 blocks trained on 4 devices equal the same
blocks trained on 1 device (metrics and every saved state leaf), the folder holds the
unsharded layout and resumes here on 1 device; fars-train refuses sizes that do not
split, before writing anything. The block minibatches are a partition of the envs."""

from __future__ import annotations

import dataclasses
import json
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import run_on_forced_devices

from fars_jax.env.wrappers import AutoReset
from fars_jax.ppo.config import PPOConfig
from fars_jax.ppo.probe import TargetProbe
from fars_jax.ppo.run import SweepSpec, load_run, train_folder
from fars_jax.ppo.shard_envs import check_env_shards, env_shards_for
from fars_jax.ppo.train import Trainer

# AutoReset around the probe: its rollouts draw one reset state per env (the keys
# that must not depend on the split); episodes of 5 steps end inside every rollout.
ENV = AutoReset(TargetProbe(episode_length=5))

TRAIN = textwrap.dedent(
    """
    import sys, jax
    from pathlib import Path
    from fars_jax.env.wrappers import AutoReset
    from fars_jax.ppo.cli import train_main
    from fars_jax.ppo.config import PPOConfig
    from fars_jax.ppo.probe import TargetProbe
    from fars_jax.ppo.run import SweepSpec, train_folder
    assert jax.local_device_count() == 4, jax.devices()
    env = AutoReset(TargetProbe(episode_length=5))
    cfg = PPOConfig(num_envs=16, horizon=8, iterations=2, update_epochs=2,
                    num_minibatches=2, env_shards=4, kl_stop=0.5,
                    chunk_iterations=2, checkpoint_every=2, noise_final=1.0)
    # the noise factor 1 and a falling one: the sampling with scaled logits too
    spec = SweepSpec("easy", ("nonfuzzy", "mamdani"), (3,), cfg,
                     sweep={"noise_final": (1.0, 0.5)})
    out = Path(sys.argv[1])
    t = train_folder(spec, out / "blocked", progress=False, env=env)
    assert t["devices"] == 1 and t["shard"] == "runs"
    t = train_folder(spec, out / "sharded", progress=False, env=env, devices=4,
                     shard="envs")
    assert t["devices"] == 4 and t["shard"] == "envs"
    # 12 envs in 4 minibatches cannot split over 4 devices: exit 2, no folder
    bad = out / "bad"
    try:
        train_main(["--out", str(bad), "--num-envs", "12", "--set",
                    "num_minibatches=4", "--devices", "4", "--shard", "envs",
                    "--iterations", "1", "--no-progress"])
    except SystemExit as err:
        assert err.code == 2, err.code
    else:
        raise AssertionError("no error")
    assert not bad.exists()
    """
)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("shard_envs")
    done = run_on_forced_devices(TRAIN, str(root), devices=4)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "multiple of 16" in done.stderr, done.stderr[-2000:]
    return root


def _rows(folder):
    rows = [json.loads(x) for x in (folder / "metrics.jsonl").read_text().splitlines()]
    return {(r["iteration"], r["reward"], r["variant"]): r for r in rows}


def test_four_devices_equal_the_same_blocks_on_one(trained):
    a, b = _rows(trained / "sharded"), _rows(trained / "blocked")
    assert set(a) == set(b) and len(a) == 2 * 2 * 2  # iterations x rewards x noise
    skip = {"env_steps_per_s"}
    for key, row in a.items():
        assert set(row) == set(b[key])
        assert row["episodes"] == b[key]["episodes"] > 0  # psum over all envs
        for m in set(row) - skip:
            if not isinstance(row[m], float):  # reward, seed, iteration; None: NaN
                assert row[m] == b[key][m], (key, m)
                continue
            # pmean/psum of per-device partial sums vs one reduction: reassociation;
            # the policy loss is a mean of O(1) terms that cancel to ~1e-3, so its
            # rounding is absolute (1.2e-7 seen with the noise factor 0.5)
            atol = 1e-6 if m == "loss/policy" else 1e-7
            np.testing.assert_allclose(
                row[m], b[key][m], rtol=2e-5, atol=atol, err_msg=f"{key} {m}"
            )
    sharded = load_run(trained / "sharded", env=ENV)
    blocked = load_run(trained / "blocked", env=ENV)
    assert sharded.iteration == blocked.iteration == 2
    flat_a = jax.tree_util.tree_flatten_with_path(sharded.states)[0]
    flat_b = jax.tree_util.tree_leaves(blocked.states)
    for (path, x), y in zip(flat_a, flat_b, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        assert x.shape == y.shape  # the unsharded layout
        if np.issubdtype(x.dtype, np.floating):
            np.testing.assert_allclose(
                x, y, rtol=2e-5, atol=1e-6, err_msg=jax.tree_util.keystr(path)
            )
        else:  # keys, counts, iteration
            np.testing.assert_array_equal(x, y, err_msg=jax.tree_util.keystr(path))


def test_a_sharded_folder_records_it_and_resumes_on_one_device(trained):
    config = json.loads((trained / "sharded" / "config.json").read_text())
    assert config["shard"] == "envs" and config["train"]["env_shards"] == 4
    spec = SweepSpec.from_dict(config)
    longer = dataclasses.replace(
        spec, train=dataclasses.replace(spec.train, iterations=4)
    )
    train_folder(longer, trained / "sharded", resume=True, progress=False, env=ENV)
    loaded = load_run(trained / "sharded", env=ENV)
    assert loaded.iteration == 4
    assert np.asarray(loaded.states.iteration).tolist() == [4] * 4  # 2 rewards x 2


def test_block_minibatches_partition_the_envs():
    cfg = PPOConfig(num_envs=16, horizon=2, num_minibatches=2, env_shards=4)
    trainer = Trainer(cfg, TargetProbe())
    batches = trainer._block_minibatches(jax.random.PRNGKey(0), jnp.arange(16))
    batches = np.asarray(batches)
    assert batches.shape == (2, 8)
    assert sorted(batches.ravel().tolist()) == list(range(16))
    for minibatch in batches:  # 2 envs of each block of 4, blocks in order
        np.testing.assert_array_equal(minibatch // 4, [0, 0, 1, 1, 2, 2, 3, 3])
    other = trainer._block_minibatches(jax.random.PRNGKey(1), jnp.arange(16))
    assert not np.array_equal(batches, np.asarray(other))  # the key permutes


def test_sizes_that_do_not_split_are_refused_with_the_way_out():
    cfg = PPOConfig(num_envs=12, num_minibatches=4)
    with pytest.raises(ValueError, match=r"num_envs=12.*multiple of 16.*--shard runs"):
        env_shards_for(cfg, 4)
    assert env_shards_for(PPOConfig(num_envs=16, num_minibatches=4), 4).env_shards == 4
    assert env_shards_for(cfg, 1) == cfg  # one device: nothing to split
    with pytest.raises(ValueError, match=r"env_shards divisible by 4.*env_shards=1"):
        check_env_shards(PPOConfig(num_envs=16, num_minibatches=4), 4)
    check_env_shards(PPOConfig(num_envs=16, num_minibatches=2, env_shards=4), 2)
    with pytest.raises(ValueError, match=r"env_shards=3 blocks.*divisible by 12"):
        PPOConfig(num_envs=16, num_minibatches=4, env_shards=3)
