"""fars-train and fars-eval end to end on the racing env (tiny sizes), and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import TINY, copy_of_tiny_run

from fars_jax.ppo.cli import eval_main, train_main


@pytest.fixture(scope="module")
def trained(tiny_trained_once, tmp_path_factory):
    """``fars-train TINY``'s folder (trained once a session; this module's copy)."""
    return copy_of_tiny_run(tiny_trained_once, tmp_path_factory, "cli")


def test_train_writes_every_artifact(trained):
    config = json.loads((trained / "config.json").read_text())
    assert config["scenario"] == "easy"
    assert [(r["reward"], r["seed"]) for r in config["runs"]] == [
        ("mamdani", 3),
        ("mamdani", 4),
        ("nonfuzzy", 3),
        ("nonfuzzy", 4),
    ]
    records = [
        json.loads(x) for x in (trained / "metrics.jsonl").read_text().splitlines()
    ]
    assert len(records) == 2 * 4
    rec = records[-1]
    from fars_jax.env.racing import METRIC_KEYS

    reward_keys = [k for k in METRIC_KEYS if k.startswith("reward/")]
    assert len(reward_keys) == 7
    for key in (
        "iteration",
        "env_steps",
        "seed",
        "reward",
        *reward_keys,
        "gates_passed",
        "episode_length",
        "success_rate",
        "loss/policy",
        "loss/value",
        "kl",
        "learning_rate",
        "env_steps_per_s",
    ):
        assert key in rec, key
    by_reward = {r["reward"]: r for r in records if r["iteration"] == 2}
    assert by_reward["nonfuzzy"]["reward/vd"] == 0.0
    assert by_reward["mamdani"]["reward/dist"] == 0.0
    assert by_reward["mamdani"]["reward/vd"] != 0.0
    assert sorted(p.name for p in (trained / "checkpoints").iterdir()) == ["1", "2"]
    assert any(p.name.startswith("events") for p in (trained / "tb").iterdir())


def test_eval_writes_valid_json(trained, capsys):
    eval_main([str(trained), "--episodes", "6", "--batch-size", "4"])
    result = json.loads((trained / "eval.json").read_text())
    assert result["scenario"] == "easy" and result["episodes"] == 6
    assert len(result["runs"]) == 4
    for run in result["runs"]:
        gates = run["per_gate_success"]
        assert len(gates) == 6  # easy has 6 gates
        assert all(0.0 <= g <= 1.0 for g in gates)
        assert all(a >= b for a, b in zip(gates, gates[1:], strict=False))
        assert run["final_gate_success"] == gates[-1]
        assert 0.0 <= run["collision_rate"] <= 1.0
        # every episode ends one way; a collision end is a collision
        assert sum(run["end_rates"].values()) == pytest.approx(1.0)
        assert run["end_rates"]["collision"] <= run["collision_rate"] + 1e-9
        assert run["end_rates"]["lap"] == pytest.approx(run["final_gate_success"])
        assert 0.0 <= run["mean_gates_passed"] <= 6.0
    for name in ("mamdani", "nonfuzzy"):
        summary = result["formulations"][name]
        assert summary["seeds"] == [3, 4]
        vals = [r["final_gate_success"] for r in result["runs"] if r["reward"] == name]
        assert summary["final_gate_success"]["mean"] == pytest.approx(np.mean(vals))
        assert summary["final_gate_success"]["min"] == min(vals)
    assert "final gate" in capsys.readouterr().out


def test_eval_policies_score_the_mode_mean_and_samples(trained, tmp_path, capsys):
    from fars_jax.ppo.evaluate import END_REASONS, evaluate_policies, evaluate_runs
    from fars_jax.ppo.run import load_run

    # two policies, one call (one compiled program): a file each
    eval_main([str(trained), "--episodes", "4", "--policy", "sample,mean"])
    result = json.loads((trained / "eval_sample.json").read_text())
    assert result["policy"] == "sample" and result["episodes"] == 4
    assert result["scored_with"] == ["sample", "mean"]
    assert json.loads((trained / "eval_mean.json").read_text())["policy"] == "mean"
    loaded = load_run(trained)
    both = evaluate_policies(loaded.trainer, loaded.states, 4, ("mode", "sample"))
    sampled, mode = both["sample"], both["mode"]
    # each episode draws its own noise: two batches of 2 of the sample-only program
    # fly the same episodes as the two-policy program's batch of 4
    halves = evaluate_runs(loaded.trainer, loaded.states, 4, batch_size=2,
                           policy="sample")  # fmt: skip
    for name in ("gates_passed", "collision", "lap_steps", "end"):
        np.testing.assert_array_equal(getattr(sampled, name), getattr(halves, name))
    # the noise reaches the actions: the untrained policies' sampled flights end
    # otherwise than their mode's
    assert (sampled.end != mode.end).any()
    for i, run in enumerate(result["runs"]):  # the file holds the sampled flights
        assert run["end_rates"] == {
            name: pytest.approx(np.mean(sampled.end[i] == j))
            for j, name in enumerate(END_REASONS)
        }
    # the mode in the two-policy program flies as the mode alone (eval.json's)
    eval_main([str(trained), "--episodes", "4", "--out", str(tmp_path / "mode.json")])
    alone = json.loads((tmp_path / "mode.json").read_text())
    assert alone["policy"] == "mode" and "scored_with" not in alone
    assert [r["end_rates"] for r in alone["runs"]] == [
        {name: pytest.approx(np.mean(mode.end[i] == j))
         for j, name in enumerate(END_REASONS)}
        for i in range(len(alone["runs"]))
    ]  # fmt: skip
    for args, says in (
        (["--video", "1", "--policy", "sample"], "drop --policy sample"),
        (["--policy", "median"], "--policy: unknown median; valid: mode"),
        (["--policy", "mode,mode"], "--policy has duplicates: mode,mode"),
        (["--policy", "mode,mean", "--out", "x.json"], "drop --out"),
        (["--episodes", "4", "--policy", "sample,mean"], "eval_sample.json exists"),
    ):
        with pytest.raises(SystemExit) as err:
            eval_main([str(trained), *args])
        assert err.value.code == 2
        assert says in capsys.readouterr().err


def test_eval_an_earlier_checkpoint_and_a_missing_one(trained, tmp_path, capsys):
    out = tmp_path / "eval1.json"
    eval_main([str(trained), "--episodes", "2", "--iteration", "1", "--out", str(out)])
    assert json.loads(out.read_text())["iteration"] == 1
    with pytest.raises(SystemExit) as err:
        eval_main([str(trained), "--iteration", "7", "--out", str(tmp_path / "7")])
    assert err.value.code == 2
    assert "no checkpoint at iteration 7" in (msg := capsys.readouterr().err)
    assert "kept: 1, 2" in msg
    # an existing evaluation is never replaced silently
    before = out.read_text()
    with pytest.raises(SystemExit) as err:
        eval_main([str(trained), "--episodes", "2", "--out", str(out)])
    assert err.value.code == 2
    assert "exists (an earlier evaluation); pass --force" in capsys.readouterr().err
    assert out.read_text() == before


def test_existing_out_is_refused(trained, capsys):
    with pytest.raises(SystemExit) as err:
        train_main([*TINY, "--out", str(trained)])
    assert err.value.code == 2
    assert "--resume" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--scenario", "moon"], "invalid choice: 'moon'"),
        (["--reward", "fuzzy"], "invalid choice: 'fuzzy'"),
        (["--rewards", "mamdani,fuzzy"], "valid: nonfuzzy, mamdani, sugeno"),
        (["--num-envs", "10"], "does not split"),
        (["--set", "normalise=false"], "unknown PPOConfig field 'normalise'; valid:"),
        (["--set", "kl_target=small"], "expected float or none"),
        (["--set", "normalize_observations=maybe"], "expected true or false"),
        (["--set", "learning_rate"], "expected FIELD=VALUE"),
        (["--set", "activation=gelu"], "valid choices: elu, relu, swish, tanh"),
        (["--env", "vd_speed=radial"], "valid choices: speed, closing"),
        (["--env", "drag=1"], "unknown override 'drag'; valid choices:"),
        (["--env", "die"], "expected FIELD=VALUE"),
    ],
)
def test_bad_arguments_exit_2(tmp_path, capsys, args, needle):
    with pytest.raises(SystemExit) as err:
        train_main([*TINY, *args, "--out", str(tmp_path / "x")])
    assert err.value.code == 2
    assert needle in capsys.readouterr().err


def test_resume_and_eval_without_checkpoint_fail_clearly(tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        train_main(["--out", str(tmp_path / "none"), "--resume"])
    assert err.value.code == 2
    assert "cannot resume" in capsys.readouterr().err
    with pytest.raises(SystemExit) as err:
        eval_main([str(tmp_path / "none")])
    assert err.value.code == 2
    assert "config.json not found" in capsys.readouterr().err


def test_set_overrides_reach_the_run_and_refuse_resume(tmp_path, capsys):
    out = tmp_path / "ablation"
    sets = ["--set", "normalize_observations=false", "--set", "kl_target=none"]
    sets += ["--env", "vd_speed=closing", "--env", "die=4"]
    train_main([*TINY, "--iterations", "1", *sets, "--out", str(out)])
    saved = json.loads((out / "config.json").read_text())
    assert saved["env"] == {"vd_speed": "closing", "die": 4}
    train = saved["train"]
    assert train["normalize_observations"] is False and train["kl_target"] is None
    rows = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    lr = pytest.approx(train["learning_rate"])
    assert all(r["learning_rate"] == lr for r in rows)  # kl_target none: fixed lr
    with pytest.raises(SystemExit) as err:
        train_main(["--out", str(out), "--resume", "--set", "kl_target=0.01"])
    assert err.value.code == 2
    refused = "--set/--env/--sweep/--skip-variant/--fuzzy-spec cannot be combined "
    assert refused + "with --resume" in capsys.readouterr().err
    # a plain resume keeps the folder's settings, env overrides included
    train_main(["--out", str(out), "--resume", "--iterations", "2", "--no-progress"])
    rows = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert max(r["iteration"] for r in rows) == 2
    assert json.loads((out / "config.json").read_text())["env"]["vd_speed"] == "closing"


def test_resume_of_a_finished_run_does_nothing_and_says_so(trained, capsys):
    before = (trained / "timings.json").read_text()
    rows = (trained / "metrics.jsonl").read_text()
    train_main(["--out", str(trained), "--resume"])
    assert "is finished (iteration 2 of 2); nothing to do" in capsys.readouterr().err
    assert (trained / "timings.json").read_text() == before
    assert (trained / "metrics.jsonl").read_text() == rows
    assert json.loads(before)["segments"][0]["iterations"] == 2


@pytest.mark.parametrize("error", [KeyboardInterrupt, RuntimeError])
def test_a_run_stopped_before_its_first_checkpoint_leaves_no_folder(
    tmp_path, capsys, monkeypatch, error
):
    import fars_jax.ppo.run as run

    def stop_in_setup(*args, **kwargs):
        (tmp_path / "run" / "checkpoints").mkdir(parents=True)  # as orbax would
        raise error("stopped")

    monkeypatch.setattr(run, "build", stop_in_setup)
    out = tmp_path / "run"
    if error is KeyboardInterrupt:
        with pytest.raises(SystemExit) as err:
            train_main(["--out", str(out), "--iterations", "1"])
        assert err.value.code == 130
        assert "nothing to resume" in capsys.readouterr().err
    else:
        with pytest.raises(RuntimeError):
            train_main(["--out", str(out), "--iterations", "1"])
    assert not out.exists()
