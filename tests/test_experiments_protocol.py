"""The protocol runner (experiments/paper.py) with stand-ins for fars-train / fars-eval.

The stand-ins write artifacts in the documented formats (docs/ARCHITECTURE.md), so the
figures stage runs for real on them.
"""

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from experiments import paper
from experiments.paper_numbers import NUM_GATES

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _no_rendering(monkeypatch):
    """Saving writes a stub: rendering is tested in test_experiments_figures.py and
    costs ~0.5 s a figure on a shared 2-core CPU."""
    from experiments import figures

    def save(fig, path, dpi=150):
        assert fig.get_axes()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"PNG stub")
        return path

    monkeypatch.setattr(figures, "save_figure", save)


def _opt(argv, name, default=None):
    return argv[argv.index(name) + 1] if name in argv else default


class FakeCli:
    """Records fars-train / fars-eval / trajectories calls and writes their outputs."""

    def __init__(self, train_rc=0):
        self.train_calls, self.eval_calls, self.traj_calls = [], [], []
        self.train_rc = train_rc

    def train(self, argv):
        self.train_calls.append(list(argv))
        if self.train_rc:
            return self.train_rc
        out = Path(_opt(argv, "--out"))
        out.mkdir(parents=True, exist_ok="--resume" in argv)
        seeds = [int(s) for s in _opt(argv, "--seeds").split(",")]
        rewards = _opt(argv, "--rewards").split(",")
        runs = [{"seed": s, "reward": r} for r in rewards for s in seeds]
        sweep = _opt(argv, "--sweep")  # a one-program study: scenario=a,b
        if sweep:
            names = sweep.partition("=")[2].split(",")
            runs = [
                {"seed": s, "reward": r, "variant": v, "variant_label":
                 f"scenario={n}", "sweep": {"scenario": n}}
                for r in rewards for v, n in enumerate(names) for s in seeds
            ]  # fmt: skip
        config = {"train": {}, "env": {"scenario": _opt(argv, "--scenario")}}
        config["scenario"] = _opt(argv, "--scenario")
        (out / "config.json").write_text(json.dumps({**config, "runs": runs}))
        rows = []
        for it in range(int(_opt(argv, "--iterations", 3))):
            for run in runs:
                rows.append(
                    {
                        "iteration": it,
                        "env_steps": 64 * (it + 1),
                        **run,
                        "reward/gate": 0.1 * it,
                        "reward/final": 0.01 * it,
                        "reward/total": 0.2 * it + run["seed"] * 1e-3,
                        "gates_passed": float(it),
                    }
                )
        (out / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        (out / "timings.json").write_text(
            json.dumps({"compile_s": 1.5, "train_s": 2.5, "device": "cpu"})
        )
        (out / "checkpoints").mkdir(exist_ok=True)
        (out / "checkpoints" / "final").write_text("params")
        return 0

    def evaluate(self, argv):
        self.eval_calls.append(list(argv))
        run_dir = Path(argv[0])
        config = json.loads((run_dir / "config.json").read_text())
        for policy in _opt(argv, "--policy", "mode").split(","):
            self._write_eval(run_dir, config, argv, policy)
        return None  # an entry point may return None for success

    @staticmethod
    def _write_eval(run_dir, config, argv, policy):
        runs = []
        for i, run in enumerate(config["runs"]):
            # another policy's flights lap less: the table must show which is which
            final = 0.5 + 0.01 * i - (0.0 if policy == "mode" else 0.25)
            scenario = run.get("sweep", {}).get("scenario", config["scenario"])
            gates = NUM_GATES[scenario]
            group = run["reward"]
            if "variant" in run:
                group = f"{group} [{run['variant_label']}]"
            runs.append(
                {
                    **run,
                    "scenario": scenario,
                    "group": group,
                    "per_gate_success": [0.9] * (gates - 1) + [final],
                    "final_gate_success": final,
                    "mean_gates_passed": gates - 0.5,
                    "collision_rate": 0.1,
                    "mean_lap_time": None,
                }
            )
        episodes = int(_opt(argv, "--episodes"))
        result = {
            "scenario": config["env"]["scenario"],
            "episodes": episodes,
            "wall_s": 0.75,
        }
        name = "eval.json" if policy == "mode" else f"eval_{policy}.json"
        (run_dir / name).write_text(
            json.dumps({**result, "policy": policy, "runs": runs, "formulations": {}})
        )

    def trajectories(self, run_dir, run_index=0, num_tracks=4, seed=0):
        self.traj_calls.append((run_dir, run_index, num_tracks, seed))
        G, T = 3, 5
        return {
            "pos": np.random.default_rng(0).normal(size=(num_tracks, T, 3)),
            "alive": np.ones((num_tracks, T), bool),
            "gates_passed": np.tile(np.arange(T) // 2, (num_tracks, 1)),
            "gate_pos": np.zeros((num_tracks, G, 3)) + np.arange(G)[:, None],
            "gate_yaw": np.zeros((num_tracks, G)),
            "gate_radius": 0.5,
            "num_gates": G,
        }


ARGS = [
    "--scenarios",
    "easy,medium",
    "--seeds",
    "5,8",
    "--rewards",
    "mamdani,sugeno",
    "--iterations",
    "3",
    "--preset",
    "cpu",
    "--num-envs",
    "8",
    "--episodes",
    "16",
]


def _check_runs_of_each_scenario(results):
    """runs.json: one row per (scenario, formulation, seed) of ARGS; returns them."""
    runs = json.loads((results / "runs.json").read_text())["runs"]
    assert sorted((r["scenario"], r["reward"], r["seed"]) for r in runs) == sorted(
        (s, f, seed)
        for s in ("easy", "medium")
        for f in ("mamdani", "sugeno")
        for seed in (5, 8)
    )
    return runs


def run(tmp_path, fake, *extra):
    return paper.main(
        [*ARGS, "--results", str(tmp_path), *extra],
        train=fake.train,
        evaluate=fake.evaluate,
        trajectories=fake.trajectories,
    )


def test_protocol_runs_every_stage_then_skips_everything(tmp_path, capsys):
    fake = FakeCli()
    assert run(tmp_path, fake) == 0
    assert fake.train_calls == [
        [
            "--scenario",
            s,
            "--rewards",
            "mamdani,sugeno",
            "--seeds",
            "5,8",
            "--out",
            str(tmp_path / s),
            "--iterations",
            "3",
            "--preset",
            "cpu",
            "--num-envs",
            "8",
        ]
        for s in ("easy", "medium")
    ]
    assert fake.eval_calls == [
        [str(tmp_path / s), "--episodes", "16"] for s in ("easy", "medium")
    ]
    # Best run by final-gate success is the last one in config order (index 3).
    assert fake.traj_calls == [
        (str(tmp_path / s), 3, paper.NUM_TRACKS, 0) for s in ("easy", "medium")
    ]
    figs = tmp_path / "figures"
    for s in ("easy", "medium"):
        for name in ("training_curves", "per_gate", "trajectories"):
            assert (figs / f"{name}_{s}.png").exists()
        assert (tmp_path / s / "train.done").exists()
        assert (tmp_path / s / "trajectories.npz").exists()
    assert (figs / "training_curves_all.png").exists()
    table = (tmp_path / "table.md").read_text()
    assert "| easy | mamdani | 2 |" in table and "| medium | sugeno | 2 |" in table
    rows = json.loads((tmp_path / "table.json").read_text())["rows"]
    assert len(rows) == 4
    # What each run did: 2 formulations x 2 seeds per scenario, one line each.
    runs = _check_runs_of_each_scenario(tmp_path)
    assert all(r["outcome"] in ("races", "parked", "crashes", "partial") for r in runs)
    assert "| easy | mamdani | 5 |" in (tmp_path / "runs.md").read_text()
    assert (tmp_path / "figures" / "speed_and_spread.png").stat().st_size > 0
    timings = json.loads((tmp_path / "timings.json").read_text())
    assert set(timings) == {"easy", "medium"}
    assert set(timings["easy"]) == {
        *("train", "train_compile", "train_loop", "device"),
        *("eval", "eval_loop", "figures"),
    }
    assert timings["easy"]["train_compile"] == 1.5
    assert timings["easy"]["eval_loop"] == 0.75 and timings["easy"]["device"] == "cpu"
    out = capsys.readouterr().out
    assert "easy train: done in" in out and "medium eval: done in" in out

    first = dict(timings)
    (figs / "trajectories_easy.png").unlink()
    again = FakeCli()
    assert run(tmp_path, again) == 0
    assert again.train_calls == again.eval_calls == again.traj_calls == []
    out = capsys.readouterr().out
    assert out.count("skipped") == 4
    timings = json.loads((tmp_path / "timings.json").read_text())
    assert timings["easy"]["train"] == first["easy"]["train"]
    # Redrawn from the cached trajectories, without flying the policy again.
    assert (figs / "trajectories_easy.png").exists()


def test_one_program_trains_and_evaluates_every_scenario_once(tmp_path, capsys):
    """--one-program: one fars-train (the scenarios swept, outermost) and one
    fars-eval into RESULTS/study; the figures, table and runs read per scenario,
    as from one folder per scenario; the best run's index is the study's."""
    fake = FakeCli()
    assert run(tmp_path, fake, "--one-program", "--env", "contacts=analytic") == 0
    study = tmp_path / paper.STUDY
    (argv,) = fake.train_calls
    assert argv[:2] == ["--scenario", "easy"] and _opt(argv, "--out") == str(study)
    assert argv[-2:] == ["--sweep", "scenario=easy,medium"]
    assert fake.eval_calls == [[str(study), "--episodes", "16"]]
    # 8 runs: (mamdani, sugeno) x (easy, medium) x (5, 8); the best per scenario is
    # the last of its scenario in stacking order (indices 7 and 5 of 0..7)
    assert sorted(c[1] for c in fake.traj_calls) == [5, 7]
    assert {c[0] for c in fake.traj_calls} == {str(study)}
    for s in ("easy", "medium"):
        assert (study / f"trajectories_{s}.npz").exists()
        for name in ("training_curves", "per_gate", "trajectories"):
            assert (tmp_path / "figures" / f"{name}_{s}.png").exists()
    table = (tmp_path / "table.md").read_text()
    assert "| easy | mamdani | 2 |" in table and "| medium | sugeno | 2 |" in table
    assert "scenario=" not in table
    _check_runs_of_each_scenario(tmp_path)
    assert set(json.loads((tmp_path / "timings.json").read_text())) == {
        paper.STUDY,
        "easy",
        "medium",
    }
    assert run(tmp_path, FakeCli(), "--one-program", "--env", "contacts=analytic") == 0
    assert capsys.readouterr().out.count("skipped") == 2


def test_policies_evaluate_each_run_again_into_a_column_of_the_table(tmp_path, capsys):
    """--policies sample: fars-eval --policy sample after the mode, per scenario (and
    per study), into eval_sample.json; the table gains that policy's column."""
    fake = FakeCli()
    assert run(tmp_path, fake, "--policies", "sample") == 0
    assert fake.eval_calls == [
        [str(tmp_path / s), "--episodes", "16", *extra]
        for s in ("easy", "medium")
        for extra in ([], ["--policy", "sample"])
    ]
    table = (tmp_path / "table.md").read_text()
    header = table.splitlines()[0]
    assert header.index("mean [min, max]") < header.index("Final gate, sample actions")
    # easy mamdani: runs 0 and 1 of 4, mode 50.0 and 51.0 %, samples 25 points less
    assert "| easy | mamdani | 2 | 50.5 [50.0, 51.0] | 25.5 [25.0, 26.0] |" in table
    rows = json.loads((tmp_path / "table.json").read_text())["rows"]
    assert rows[0]["final_gate_success_by_policy"]["sample"]["mean"] == pytest.approx(
        0.255
    )
    timings = json.loads((tmp_path / "timings.json").read_text())
    assert {"eval_sample", "eval_sample_loop"} <= set(timings["easy"])
    # done work is skipped, each policy's evaluation on its own; the policies
    # still missing after the mode's go into one fars-eval call
    (tmp_path / "medium" / "eval_sample.json").unlink()
    again = FakeCli()
    assert run(tmp_path, again, "--policies", "mode,sample,mean") == 0
    assert again.eval_calls == [
        [str(tmp_path / "easy"), "--episodes", "16", "--policy", "mean"],
        [str(tmp_path / "medium"), "--episodes", "16", "--policy", "mean,sample"],
    ]
    timings = json.loads((tmp_path / "timings.json").read_text())
    assert {"eval_mean+sample", "eval_mean+sample_loop"} <= set(timings["medium"])
    assert "Final gate, mean actions %" in (tmp_path / "table.md").read_text()
    # a one-program study splits eval_sample.json by scenario as it does eval.json
    study = tmp_path / "study"
    fake = FakeCli()
    args = ("--one-program", "--env", "contacts=analytic", "--policies", "sample")
    assert run(study, fake, *args) == 0
    assert len(fake.eval_calls) == 2
    table = (study / "table.md").read_text()
    assert "| medium | sugeno | 2 |" in table and "scenario=" not in table
    assert "n/a" not in table.split("| medium | sugeno | 2 |")[1].split("|")[2]
    with pytest.raises(SystemExit) as err:
        paper.parse_args(["--policies", "mode,median"])
    assert err.value.code == 2
    assert "unknown evaluation policy 'median'; valid: mode, mean, sample" in (
        capsys.readouterr().err
    )
    assert paper.parse_args(["--policies", "sample,mean"]).policies == (
        "mode", "mean", "sample"
    )  # fmt: skip


def test_one_program_of_different_gate_sizes_needs_analytic_contacts(capsys):
    argv = ["--one-program", "--scenarios", "easy,hard"]
    with pytest.raises(SystemExit) as err:
        paper.parse_args([*argv, "--env", "contacts=mjx"])
    assert err.value.code == 2
    assert "need --env contacts=analytic" in capsys.readouterr().err
    assert paper.parse_args(argv).units == (paper.STUDY,)  # the default contacts
    p = paper.parse_args(["--one-program", "--scenarios", "easy,medium", "--env",
                          "contacts=mjx"])  # fmt: skip
    assert p.units == (paper.STUDY,)  # one gate size: MJX's contacts will do


def test_stages_subset_and_figures_only(tmp_path):
    fake = FakeCli()
    assert run(tmp_path, fake, "--stages", "train") == 0
    assert len(fake.train_calls) == 2 and not fake.eval_calls
    assert not (tmp_path / "figures").exists()
    assert run(tmp_path, fake, "--stages", "figures") == 0
    assert not fake.eval_calls and not fake.traj_calls  # no eval.json: no per-gate
    assert (tmp_path / "figures" / "training_curves_easy.png").exists()
    assert not (tmp_path / "figures" / "per_gate_easy.png").exists()
    assert "n/a" in (tmp_path / "table.md").read_text()


def test_interrupted_run_is_resumed_or_moved_aside(tmp_path, capsys):
    (tmp_path / "easy" / "checkpoints").mkdir(parents=True)
    (tmp_path / "easy" / "checkpoints" / "10").write_text("partial")
    (tmp_path / "medium").mkdir()
    (tmp_path / "medium" / "config.json").write_text("{}")
    fake = FakeCli()
    assert run(tmp_path, fake, "--stages", "train") == 0
    easy, medium = fake.train_calls
    assert easy[-1] == "--resume"
    assert "--resume" not in medium
    moved = list(tmp_path.glob("medium.incomplete-*"))
    assert len(moved) == 1 and (moved[0] / "config.json").exists()
    assert "moved to" in capsys.readouterr().out


def test_set_reaches_fars_train_is_recorded_and_not_resent_on_resume(tmp_path, capsys):
    sets = ("--set", "normalize_observations=false", "--set", "kl_target=none")
    sets += ("--env", "vd_speed=closing")
    fake = FakeCli()
    assert run(tmp_path, fake, "--stages", "train", "--scenarios", "easy", *sets) == 0
    (argv,) = fake.train_calls
    assert argv[-6:] == list(sets)
    done = json.loads((tmp_path / "easy" / "train.done").read_text())
    assert done["request"]["set"] == [sets[1], sets[3]]
    assert done["request"]["env"] == [sets[5]]
    # the same study without --set is another study: refused, not silently reused
    again = FakeCli()
    assert run(tmp_path, again, "--stages", "train", "--scenarios", "easy") == 2
    assert again.train_calls == []
    assert "use another --results" in capsys.readouterr().out
    # an interrupted ablation resumes from its folder's config (fars-train refuses
    # --set with --resume)
    (tmp_path / "medium" / "checkpoints").mkdir(parents=True)
    (tmp_path / "medium" / "checkpoints" / "10").write_text("partial")
    resumed = FakeCli()
    rc = run(tmp_path, resumed, "--stages", "train", "--scenarios", "medium", *sets)
    assert rc == 0
    (argv,) = resumed.train_calls
    assert argv[-1] == "--resume" and "--set" not in argv and "--env" not in argv


def test_cut_short_eval_json_is_evaluated_again(tmp_path):
    fake = FakeCli()
    assert run(tmp_path, fake, "--stages", "train,eval") == 0
    (tmp_path / "easy" / "eval.json").write_text('{"scenario": "ea')
    again = FakeCli()
    assert run(tmp_path, again, "--stages", "train,eval") == 0
    assert again.train_calls == [] and len(again.eval_calls) == 1
    assert json.loads((tmp_path / "easy" / "eval.json").read_text())["runs"]


def test_finished_run_with_other_settings_is_refused(tmp_path, capsys):
    assert run(tmp_path, FakeCli(), "--stages", "train") == 0
    fake = FakeCli()
    rc = paper.main(
        [*ARGS, "--seeds", "5", "--results", str(tmp_path)], train=fake.train
    )
    assert rc == 2 and fake.train_calls == []
    assert "use another --results" in capsys.readouterr().out


def test_failing_train_stops_before_eval(tmp_path, capsys):
    fake = FakeCli(train_rc=3)
    assert run(tmp_path, fake) == 3
    assert len(fake.train_calls) == 1 and fake.eval_calls == []
    assert not (tmp_path / "easy" / "train.done").exists()
    assert "fars-train exited 3" in capsys.readouterr().out


def test_missing_trajectories_function_is_reported_not_fatal(tmp_path, capsys):
    fake = FakeCli()
    rc = paper.main(
        [*ARGS, "--scenarios", "easy", "--results", str(tmp_path)],
        train=fake.train,
        evaluate=fake.evaluate,
        trajectories="fars_jax.ppo.evaluate.trajectories is unavailable (test)",
    )
    assert rc == 0
    assert "trajectories skipped: fars_jax.ppo.evaluate" in capsys.readouterr().out
    assert (tmp_path / "figures" / "per_gate_easy.png").exists()
    assert not (tmp_path / "figures" / "trajectories_easy.png").exists()


def test_failing_trajectories_exit_1_other_figures_drawn(tmp_path, capsys):
    fake = FakeCli()

    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    rc = paper.main(
        [*ARGS, "--scenarios", "easy", "--results", str(tmp_path)],
        train=fake.train,
        evaluate=fake.evaluate,
        trajectories=broken,
    )
    assert rc == 1
    assert "RuntimeError: boom" in capsys.readouterr().out
    assert (tmp_path / "figures" / "per_gate_easy.png").exists()
    assert (tmp_path / "table.md").exists()


def test_best_run_index_follows_config_order():
    ev = {
        "runs": [
            {"seed": 5, "reward": "mamdani", "final_gate_success": 0.2},
            {"seed": 8, "reward": "mamdani", "final_gate_success": 0.9},
        ]
    }
    config = {
        "runs": [{"seed": 8, "reward": "mamdani"}, {"seed": 5, "reward": "mamdani"}]
    }
    assert paper.best_run_index(ev, config) == 0
    assert paper.best_run_index(ev, None) == 1


class FakePopen:
    """A child that is interrupted once (Ctrl-C), then exits 130 after saving."""

    seen: list = []
    envs: list = []

    def __init__(self, cmd, env=None):
        self.seen.append(cmd)
        self.envs.append(env)
        self.waits = 0

    def wait(self):
        self.waits += 1
        if self.waits == 1:
            raise KeyboardInterrupt
        return 130

    def kill(self):
        raise AssertionError("the child must not be killed on the first Ctrl-C")


def test_default_runner_calls_the_console_entry_point(monkeypatch):
    monkeypatch.setattr(paper.subprocess, "Popen", FakePopen)
    assert paper._subprocess_runner("eval_main")(["DIR", "--episodes", "5"]) == 130
    (cmd,) = FakePopen.seen
    assert cmd[0] == sys.executable and cmd[1] == "-c"
    assert "from fars_jax.ppo.cli import eval_main" in cmd[2]
    assert cmd[3:] == ["DIR", "--episodes", "5"]
    assert FakePopen.envs == [None]  # this process's environment
    # main's children get the environment as it was given, whatever this process
    # sets for itself later (XLA_PYTHON_CLIENT_PREALLOCATE beside fars-eval)
    given = {"PATH": "/bin"}
    assert paper._subprocess_runner("train_main", given)(["--out", "x"]) == 130
    given["XLA_PYTHON_CLIENT_PREALLOCATE"] = "false"
    assert FakePopen.envs[-1] == {"PATH": "/bin"}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--scenarios", "easy,moon"], "valid: easy, medium, hard"),
        (["--rewards", "fuzzy"], "valid: nonfuzzy, mamdani, sugeno"),
        (["--seeds", ""], "no seeds given"),
        (["--seeds", "5,x"], "seeds must be integers"),
        (["--seeds", "5,5"], "repeated seed"),
        (["--stages", "plot"], "valid: train, eval, figures"),
        (["--preset", "gpu"], "choose from"),
        (["--episodes", "0"], "must be > 0"),
        (["--set", "lr=1"], "unknown PPOConfig field 'lr'; valid:"),
        (["--env", "vd_speed=radial"], "valid choices: speed, closing"),
    ],
)
def test_bad_arguments_exit_2(args, message, capsys):
    with pytest.raises(SystemExit) as exc:
        paper.parse_args(args)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_cli_bad_scenario_exit_2_in_a_subprocess(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "experiments.paper", "--scenarios", "moon"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "unknown scenario 'moon' (valid: easy, medium, hard)" in proc.stderr


def test_names_match_the_environment():
    env = pytest.importorskip("fars_jax.env")
    from experiments.paper_numbers import FORMULATIONS, SCENARIOS

    assert tuple(env.SCENARIOS) == SCENARIOS
    assert tuple(env.REWARDS) == FORMULATIONS
    assert {k: v.num_gates for k, v in env.SCENARIOS.items()} == NUM_GATES
    from fars_jax.options import TRACK_FIELD

    assert paper.TRACK_FIELD == TRACK_FIELD


def test_devices_and_env_preset_reach_fars_train():
    p = paper.parse_args(
        ["--devices", "2", "--env-preset", "paper-literal", "--env", "vd=2"]
    )
    argv = p.train_argv("easy")
    assert argv[argv.index("--devices") + 1] == "2"
    envs = [argv[i + 1] for i, a in enumerate(argv) if a == "--env"]
    assert envs[0] == "miss_ends_episode=0.0" and envs[-1] == "vd=2"
    assert "--devices" in p.train_argv("easy", resume=True)
    assert p.eval_argv("easy")[-2:] == ["--devices", "2"]
    assert "--shard" not in argv  # fars-train's default unless asked


def test_skip_variant_reaches_fars_train_and_is_checked_first(capsys):
    p = paper.parse_args(
        ["--sweep", "die=5,10", "--sweep", "discount=0.99,0.995",
         "--skip-variant", "die=10,discount=0.995"]
    )  # fmt: skip
    argv = p.train_argv("hard")
    assert argv[argv.index("--skip-variant") + 1] == "die=10,discount=0.995"
    assert p.train_request()["skip_variant"] == ["die=10,discount=0.995"]
    # a study's scenario sweep is a swept field to leave values of
    study = paper.parse_args(["--one-program", "--env", "contacts=analytic",
                              "--skip-variant", "scenario=medium"])  # fmt: skip
    assert "--skip-variant" in study.train_argv(paper.STUDY)
    with pytest.raises(SystemExit) as err:
        paper.parse_args(["--sweep", "die=5,10", "--skip-variant", "die=7"])
    assert err.value.code == 2
    assert "die=7 is not among its swept values (5.0,10.0)" in capsys.readouterr().err


def test_shard_reaches_fars_train_and_bad_value_exits_2(capsys):
    p = paper.parse_args(["--devices", "2", "--shard", "envs"])
    for argv in (p.train_argv("easy"), p.train_argv("easy", resume=True)):
        assert argv[argv.index("--shard") + 1] == "envs"
    with pytest.raises(SystemExit) as err:
        paper.parse_args(["--shard", "hosts"])
    assert err.value.code == 2
    assert "--shard 'hosts': valid: runs, envs" in capsys.readouterr().err


class PreparingFake(FakeCli):
    """Also a trajectories function with `FolderTrajectories.prepare` (call it as
    ``trajectories``): records when each folder's flight is prepared against the
    fars-eval calls (``fail``: it raises)."""

    __call__ = FakeCli.trajectories

    def __init__(self, fail=False):
        super().__init__()
        self.events, self.fail = [], fail
        self.prepare_thread = None

    def evaluate(self, argv):
        time.sleep(0.2)  # the preparation's thread runs meanwhile
        self.events.append(("eval", argv[0]))
        return super().evaluate(argv)

    def prepare(self, run_dir, num_tracks=4, seed=0):
        self.prepare_thread = threading.current_thread()
        self.events.append(("prepare", run_dir, num_tracks, seed))
        if self.fail:
            raise RuntimeError("no GPU memory (test)")


def _run_preparing(tmp_path, fake, *extra):
    return paper.main(
        [*ARGS, "--results", str(tmp_path), *extra],
        train=fake.train, evaluate=fake.evaluate, trajectories=fake,
    )  # fmt: skip


def test_each_folders_flight_is_prepared_beside_its_evaluation(tmp_path):
    """The figures' flight of a trained folder is restored and compiled on another
    thread while fars-eval evaluates it (one preparation per folder, before the
    figures fly); folders whose trajectories are cached are not prepared again."""
    fake = PreparingFake()
    assert _run_preparing(tmp_path, fake, "--one-program") == 0
    study = str(tmp_path / paper.STUDY)
    assert fake.events[0] == ("prepare", study, paper.NUM_TRACKS, 0)
    assert ("eval", study) in fake.events
    assert fake.prepare_thread is not threading.main_thread()
    assert len(fake.traj_calls) == 2  # the figures' flights: each scenario's best
    again = PreparingFake()
    (tmp_path / paper.STUDY / "eval.json").unlink()  # evaluated again, flights cached
    assert _run_preparing(tmp_path, again, "--one-program") == 0
    assert again.events == [("eval", study)] and again.traj_calls == []


def test_a_failed_preparation_is_logged_and_the_figures_fly_as_before(tmp_path, capsys):
    fake = PreparingFake(fail=True)
    assert _run_preparing(tmp_path, fake, "--scenarios", "easy") == 0
    assert "preparing" in capsys.readouterr().out
    assert len(fake.traj_calls) == 1
    assert (tmp_path / "figures" / "trajectories_easy.png").exists()


def test_only_the_default_flier_makes_this_process_allocate_gpu_memory_on_demand(
    tmp_path, monkeypatch
):
    """Preparing the default trajectories function beside fars-eval sets
    XLA_PYTHON_CLIENT_PREALLOCATE=false here before JAX starts (fars-eval holds
    JAX's default 75% of the GPU), and the children still get the environment as it
    was given; a caller's own function leaves this process's environment alone."""
    # set, then unset: monkeypatch then restores the variable as it was after the
    # test, also where the code under test set it
    monkeypatch.setenv("XLA_PYTHON_CLIENT_PREALLOCATE", "unset below")
    monkeypatch.delenv("XLA_PYTHON_CLIENT_PREALLOCATE")
    fake = PreparingFake()
    assert _run_preparing(tmp_path / "given", fake, "--scenarios", "easy") == 0
    assert "XLA_PYTHON_CLIENT_PREALLOCATE" not in os.environ

    default = PreparingFake()
    monkeypatch.setattr(paper, "_default_trajectories", lambda: default)
    given_to = {}  # entry -> the environment its child would get, when it runs

    def runner(entry, env=None):
        def run(argv):
            given_to[entry] = dict(env)  # a live os.environ would show the setting
            cli = default.train if entry == "train_main" else default.evaluate
            return cli(argv)

        return run

    monkeypatch.setattr(paper, "_subprocess_runner", runner)
    rc = paper.main([*ARGS, "--scenarios", "easy", "--results", str(tmp_path / "d")])
    assert rc == 0 and default.events[0][0] == "prepare"
    assert os.environ["XLA_PYTHON_CLIENT_PREALLOCATE"] == "false"
    assert set(given_to) == {"train_main", "eval_main"}
    assert "XLA_PYTHON_CLIENT_PREALLOCATE" not in given_to["eval_main"]
