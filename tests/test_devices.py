"""Runs spread over several devices (CPU: forced host devices in a subprocess): a
6-run sweep on 4 devices (padded to 8) equals the 1-device sweep run for run, writes
the 6 real runs only, and resumes here on this process's device count; fars-eval's
episodes of 6 runs are the same on 4 devices as on 1."""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest
from conftest import run_on_forced_devices

from fars_jax.ppo.probe import TargetProbe
from fars_jax.ppo.run import load_run, train_folder

TRAIN = textwrap.dedent(
    """
    import sys, dataclasses, jax
    from pathlib import Path
    from fars_jax.ppo.config import PPOConfig
    from fars_jax.ppo.probe import TargetProbe
    from fars_jax.ppo.run import SweepSpec, train_folder
    assert jax.local_device_count() == 4, jax.devices()
    cfg = PPOConfig(num_envs=8, horizon=8, iterations=4, update_epochs=2,
                    num_minibatches=2, chunk_iterations=2, checkpoint_every=2)
    spec = SweepSpec("easy", ("nonfuzzy", "mamdani"), (1, 2, 3), cfg)
    out = Path(sys.argv[1])
    for devices in (4, 1):
        t = train_folder(spec, out / f"d{devices}", progress=False, env=TargetProbe(),
                         devices=devices)
        assert t["devices"] == devices and t["runs"] == 6
    # fars-eval's episodes of 6 (untrained) racing policies on 4 devices and on 1
    import numpy as np
    from fars_jax.ppo.evaluate import evaluate_runs
    from fars_jax.ppo.run import build
    race = SweepSpec("easy", ("nonfuzzy", "mamdani"), (1, 2, 3),
                     dataclasses.replace(cfg, num_envs=4))
    trainer, inputs = build(race)
    states = trainer.init_runs(*inputs)
    a = evaluate_runs(trainer, states, 6, devices=4)
    b = evaluate_runs(trainer, states, 6, devices=1)
    assert a.gates_passed.shape == (6, 6)
    for x, y in ((a.gates_passed, b.gates_passed), (a.end, b.end),
                 (a.lap_steps, b.lap_steps)):
        np.testing.assert_array_equal(x, y)
    """
)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("devices")
    done = run_on_forced_devices(TRAIN, str(root), devices=4)
    assert done.returncode == 0, done.stderr[-3000:]
    return root


def _rows(folder):
    rows = [json.loads(x) for x in (folder / "metrics.jsonl").read_text().splitlines()]
    return {(r["iteration"], r["reward"], r["seed"]): r for r in rows}


def test_four_devices_equal_one_run_for_run(trained):
    a, b = _rows(trained / "d4"), _rows(trained / "d1")
    assert set(a) == set(b) and len(a) == 4 * 6  # the padding runs are not logged
    for key, row in a.items():
        for m in ("reward/total", "loss/total", "kl", "learning_rate"):
            # per-device batches of 2 runs vs one batch of 6: float reassociation
            np.testing.assert_allclose(row[m], b[key][m], rtol=1e-4, atol=1e-7)


def test_a_four_device_folder_resumes_on_this_process(trained):
    import dataclasses

    from fars_jax.ppo.run import SweepSpec

    config = json.loads((trained / "d4" / "config.json").read_text())
    spec = SweepSpec.from_dict(config)
    assert len(spec.runs) == 6
    longer = dataclasses.replace(
        spec, train=dataclasses.replace(spec.train, iterations=6)
    )
    train_folder(longer, trained / "d4", resume=True, progress=False, env=TargetProbe())
    loaded = load_run(trained / "d4", env=TargetProbe())
    assert loaded.iteration == 6
    assert np.asarray(loaded.states.iteration).tolist() == [6] * 6
