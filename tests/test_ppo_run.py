"""Run folders: checkpoints, resume equality, Ctrl-C, non-finite stops, bad input.

These use the probe env (fast); tests/test_ppo_cli.py drives the real CLIs."""

from __future__ import annotations

import dataclasses
import json
import shutil
import signal

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.base import State

from fars_jax.ppo.checkpoint import CheckpointError, Checkpoints
from fars_jax.ppo.config import PPOConfig
from fars_jax.ppo.probe import TargetProbe
from fars_jax.ppo.run import (
    RunFailedError,
    SweepSpec,
    load_run,
    parse_list,
    train_folder,
)

CFG = PPOConfig(
    num_envs=8,
    horizon=8,
    iterations=6,
    update_epochs=2,
    num_minibatches=2,
    chunk_iterations=2,
    checkpoint_every=2,
)
SPEC = SweepSpec("easy", ("nonfuzzy", "mamdani"), (1, 2), CFG)
ENV = TargetProbe()


def leaves(tree):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


def assert_trees_equal(a, b):
    for x, y in zip(leaves(a), leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("straight")
    train_folder(SPEC, run_dir, progress=False, env=ENV)
    return run_dir


def test_folder_artifacts(straight):
    config = json.loads((straight / "config.json").read_text())
    assert config["runs"] == SPEC.runs and config["train"]["num_envs"] == 8
    lines = [
        json.loads(x) for x in (straight / "metrics.jsonl").read_text().splitlines()
    ]
    assert len(lines) == CFG.iterations * len(SPEC.runs)
    assert {(r["iteration"], r["seed"], r["reward"]) for r in lines} == {
        (i, r["seed"], r["reward"]) for i in range(1, 7) for r in SPEC.runs
    }
    for key in (
        "env_steps",
        "reward/total",
        "loss/policy",
        "loss/value",
        "kl",
        "learning_rate",
        "env_steps_per_s",
        "success_rate",
        "episode_length",
    ):
        assert key in lines[-1], key
    assert lines[-1]["env_steps"] == 6 * 8 * 8
    assert Checkpoints(straight / "checkpoints").latest() == 6
    assert list((straight / "tb").iterdir())
    timings = json.loads((straight / "timings.json").read_text())
    assert timings["iterations"] == 6
    # The parts of the wall time: each measured, none double counted.
    parts = ("compile_s", "train_s", "setup_s", "checkpoint_s", "log_s")
    assert all(timings[k] > 0 for k in parts)
    assert sum(timings[k] for k in parts) <= timings["wall_s"]


def test_checkpoint_round_trip_and_single_run(straight):
    loaded = load_run(straight, env=ENV)
    assert loaded.iteration == 6
    assert loaded.states.params.policy["params"]["hidden_0"]["kernel"].shape[0] == 4
    assert np.asarray(loaded.states.iteration).tolist() == [6, 6, 6, 6]
    assert np.asarray(loaded.states.reward_index).tolist() == [0, 0, 1, 1]
    from fars_jax.ppo.checkpoint import select_run

    one = select_run(loaded.states, 3)
    action, _ = loaded.trainer.policy(one)(jnp.zeros((2, 3)), jax.random.PRNGKey(0))
    assert action.shape == (2, 2)


def test_resume_equals_uninterrupted(straight, tmp_path):
    part = tmp_path / "part"
    train_folder(
        dataclasses.replace(SPEC, train=dataclasses.replace(CFG, iterations=2)),
        part,
        progress=False,
        env=ENV,
    )
    train_folder(SPEC, part, resume=True, progress=False, env=ENV)
    assert_trees_equal(
        load_run(part, env=ENV).states, load_run(straight, env=ENV).states
    )
    n = len((part / "metrics.jsonl").read_text().splitlines())
    assert n == CFG.iterations * len(SPEC.runs)


def test_ctrl_c_saves_and_resume_continues(straight, tmp_path):
    run_dir = tmp_path / "interrupted"

    second_press = []

    def interrupt_after_first_chunk(iteration):
        if iteration == 2:
            signal.raise_signal(signal.SIGINT)
            # a second Ctrl-C is the default action (ends the process at once, even
            # inside a compile), not a Python handler
            second_press.append(signal.getsignal(signal.SIGINT))

    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        train_folder(
            SPEC, run_dir, progress=False, env=ENV, on_chunk=interrupt_after_first_chunk
        )
    assert second_press == [signal.SIG_DFL]
    assert signal.getsignal(signal.SIGINT) is before
    assert Checkpoints(run_dir / "checkpoints").latest() == 2
    cut = json.loads((run_dir / "timings.json").read_text())
    assert cut["iterations"] == 2 and not cut["finished"]
    train_folder(SPEC, run_dir, resume=True, progress=False, env=ENV)
    resumed = json.loads((run_dir / "timings.json").read_text())
    assert resumed["first_iteration"] == 2 and resumed["finished"]
    assert_trees_equal(
        load_run(run_dir, env=ENV).states, load_run(straight, env=ENV).states
    )


def test_resume_rejects_mismatch_and_missing(straight, tmp_path):
    other = dataclasses.replace(SPEC, seeds=(1, 3))
    with pytest.raises(CheckpointError, match="different configuration.*runs"):
        train_folder(other, straight, resume=True, progress=False, env=ENV)
    bigger = dataclasses.replace(SPEC, train=dataclasses.replace(CFG, num_envs=16))
    with pytest.raises(CheckpointError, match="num_envs 8 vs 16"):
        train_folder(bigger, straight, resume=True, progress=False, env=ENV)
    with pytest.raises(CheckpointError, match="not found"):
        train_folder(SPEC, tmp_path / "nothing", resume=True, progress=False, env=ENV)


def test_corrupt_checkpoint_is_reported(straight, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(straight, copy)
    step = copy / "checkpoints" / "6" / "state"
    for f in step.rglob("*"):
        if f.is_file() and f.stat().st_size > 100:
            f.write_bytes(b"\0garbage" * 4)
    with pytest.raises(CheckpointError, match="corrupt or does not match.*kept: 4"):
        load_run(copy, iteration=6, env=ENV)
    # the latest is damaged: the newest intact one is used, with a warning
    loaded = load_run(copy, env=ENV)
    assert loaded.iteration == 4


def test_damaged_metrics_log_is_refused_before_anything_changes(straight, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(straight, copy)
    longer = dataclasses.replace(SPEC, train=dataclasses.replace(CFG, iterations=8))
    lines = (copy / "metrics.jsonl").read_text().splitlines()
    config = (copy / "config.json").read_text()
    (copy / "metrics.jsonl").write_text("\n".join([lines[0], "{oops", *lines[1:]]))
    with pytest.raises(CheckpointError, match="line 2 is not valid JSON"):
        train_folder(longer, copy, resume=True, progress=False, env=ENV)
    assert (copy / "config.json").read_text() == config
    # a last line cut short (a write interrupted) is dropped, and the run resumes
    (copy / "metrics.jsonl").write_text("\n".join([*lines, '{"iteration": 7, "se']))
    train_folder(longer, copy, resume=True, progress=False, env=ENV)
    rows = [json.loads(x) for x in (copy / "metrics.jsonl").read_text().splitlines()]
    assert max(r["iteration"] for r in rows) == 8


@dataclasses.dataclass(frozen=True)
class PoisonProbe(TargetProbe):
    """Rewards turn NaN after the first step of every episode."""

    def step(self, state: State, action: jax.Array) -> State:
        out = super().step(state, action)
        bad = state.info["steps"] > 0
        return out.replace(reward=jnp.where(bad, jnp.nan, out.reward))


def test_nonfinite_stops_and_keeps_last_good_checkpoint(tmp_path):
    with pytest.raises(
        RunFailedError,
        match="iteration 1 .*last good checkpoint "
        r"\(iteration 0\)",
    ):
        train_folder(SPEC, tmp_path / "nan", progress=False, env=PoisonProbe())
    assert Checkpoints(tmp_path / "nan" / "checkpoints").latest() == 0


def test_parse_list_names_valid_choices():
    assert parse_list("5, 8,16", int, "seeds") == (5, 8, 16)
    with pytest.raises(ValueError, match="valid: a, b"):
        parse_list("a,c", str, "rewards", ("a", "b"))
    with pytest.raises(ValueError, match="duplicates"):
        parse_list("1,1", int, "seeds")
    with pytest.raises(ValueError, match="empty"):
        parse_list(" , ", int, "seeds")


def test_kl_probe_identical_params_and_growth_with_lr(straight, capsys):
    from fars_jax.ppo.kl_probe import format_probe, kl_probe

    results = kl_probe(straight, lrs=(1e-6, 1e-2, 1e-1), env=ENV)  # every run
    assert [r["run"] for r in results] == SPEC.runs
    act = ENV.action_size
    for r in results:
        assert r["iteration"] == CFG.iterations
        # Brax's KL of a Gaussian with itself: log(1 + 1e-5) per action dimension
        assert r["kl_identical"] == pytest.approx(act * np.log1p(1e-5), rel=1e-2)
        kls = list(r["kl_after_step"].values())
        assert kls[0] == pytest.approx(r["kl_identical"], rel=1e-2)  # lr 1e-6: still
        assert kls[2] > kls[1] > 10 * kls[0]  # a real step moves the policy
    assert results[0]["kl_after_step"] != results[1]["kl_after_step"]  # two runs
    (one,) = kl_probe(straight, run_indices=[1], lrs=(1e-6, 1e-2, 1e-1), env=ENV)
    assert one == results[1]
    assert "KL at the behaviour parameters" in format_probe(one)
    with pytest.raises(ValueError, match="out of range; the folder's runs are 0: "):
        kl_probe(straight, run_indices=[7], env=ENV)


def test_kl_probe_cli_bad_input(tmp_path, capsys):
    from fars_jax.ppo.kl_probe import main

    with pytest.raises(SystemExit) as err:
        main([str(tmp_path)])
    assert err.value.code == 2
    assert "not a fars-train folder" in capsys.readouterr().err
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(SystemExit) as err:
        main([str(tmp_path), "--lrs", "0,abc"])
    assert err.value.code == 2 and "--lrs" in capsys.readouterr().err
    with pytest.raises(SystemExit) as err:
        main([str(tmp_path), "--runs", "1,x"])
    assert err.value.code == 2 and "--runs" in capsys.readouterr().err


class _SlowLog:
    """A log whose writes take a while and can fail (InBackground's contract)."""

    def __init__(self, fail_at: int | None = None):
        self.rows: list[int] = []
        self.closed = False
        self.fail_at = fail_at

    def write(self, first_iteration, metrics, steps_per_s):
        import time

        time.sleep(0.02)
        if first_iteration == self.fail_at:
            raise OSError("disk full")
        self.rows.append(first_iteration)

    def close(self):
        self.closed = True


def test_background_log_keeps_order_and_waits():
    from fars_jax.ppo.run import InBackground

    inner = _SlowLog()
    log = InBackground(inner)
    for it in range(5):
        log.write(it, {}, 1.0)
    log.flush()  # what train_folder does before a checkpoint
    assert inner.rows == [0, 1, 2, 3, 4]
    log.close()
    assert inner.closed


class _SlowBoard:
    """A TensorBoard writer whose scalars take a while; it fails on a tag if told."""

    def __init__(self, gate, fail_on: str | None = None):
        self.gate, self.fail_on = gate, fail_on
        self.scalars: list[tuple[str, float, int]] = []
        self.closed = False

    def add_scalar(self, tag, value, iteration):
        self.gate.wait(5)
        if tag == self.fail_on:
            raise OSError("tb disk full")
        self.scalars.append((tag, value, iteration))

    def close(self):
        self.closed = True


@pytest.mark.parametrize("fail", [False, True])
def test_metrics_log_writes_jsonl_without_waiting_for_tensorboard(tmp_path, fail):
    """metrics.jsonl holds a chunk when ``write`` returns, while its TensorBoard
    scalars are still blocked (a checkpoint waits for the file alone); ``close``
    waits for them, and re-raises one that failed."""
    import threading

    from fars_jax.ppo.config import PPOConfig
    from fars_jax.ppo.run import MetricsLog, SweepSpec

    spec = SweepSpec("easy", ("nonfuzzy",), (3, 4), PPOConfig())
    log = MetricsLog(tmp_path, spec, 0)
    gate = threading.Event()
    log._tb.close()
    board = log._tb = _SlowBoard(gate, "nonfuzzy/seed4/kl" if fail else None)
    log.write(0, {"kl": np.array([[0.1, 0.2], [0.3, 0.4]], np.float32)}, 5.0)
    lines = (tmp_path / "metrics.jsonl").read_text().splitlines()
    rows = [(r["iteration"], r["seed"]) for r in map(json.loads, lines)]
    assert rows == [(1, 3), (1, 4), (2, 3), (2, 4)]
    assert board.scalars == []  # the board is still blocked
    gate.set()
    if fail:
        with pytest.raises(OSError, match="tb disk full"):
            log.close()
    else:
        log.close()
        assert ("nonfuzzy/seed4/kl", pytest.approx(0.3), 1) in board.scalars
        assert len(board.scalars) == 4 * 2  # kl and env_steps_per_s per record
    assert board.closed


def test_background_log_raises_a_failed_write():
    from fars_jax.ppo.run import InBackground

    inner = _SlowLog(fail_at=1)
    log = InBackground(inner)
    log.write(0, {}, 1.0)
    log.write(1, {}, 1.0)
    with pytest.raises(OSError, match="disk full"):
        log.write(2, {}, 1.0)  # the failure surfaces at the next call
    log.close()  # nothing pending any more; the inner log is still closed
    assert inner.closed and inner.rows == [0]
    inner2 = _SlowLog(fail_at=0)
    log2 = InBackground(inner2)
    log2.write(0, {}, 1.0)
    with pytest.raises(OSError, match="disk full"):
        log2.close()
    assert inner2.closed
