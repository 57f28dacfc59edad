"""The scenario as a traced value: runs of Easy, Medium and Hard in one program.

`TrackParams` makes the track family data (`EnvParams.track`, the sweep field
``scenario``). What must hold: the traced sampler draws each scenario's own tracks,
an env built for one scenario flies another's exactly as that scenario's env does
(analytic contacts scale the gate bars to the track's opening), and a scenario sweep
trains and evaluates each run on its own tracks, refused where MJX's contacts would
use gates of the wrong size.
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_env_racing import make_expert

from fars_jax.env import SCENARIOS, Scenario, make, sample_track
from fars_jax.env.collision import clearance
from fars_jax.env.scenarios import MAX_CHOICES, track_params
from fars_jax.ppo.cli import eval_main, train_main


def test_traced_scenarios_draw_each_scenarios_own_tracks():
    """One vmapped sampler over the three scenarios' TrackParams gives, key by key,
    the tracks of the per-scenario sampler (bit for bit)."""
    names = list(SCENARIOS)
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *[track_params(n) for n in names])
    keys = jax.random.split(jax.random.PRNGKey(5), 64)
    traced = jax.jit(jax.vmap(lambda p: jax.vmap(lambda k: sample_track(k, p))(keys)))(
        stacked
    )
    for i, name in enumerate(names):
        alone = jax.jit(jax.vmap(lambda k, n=name: sample_track(k, n)))(keys)
        for a, b in zip(jax.tree.leaves(alone), jax.tree.leaves(traced), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[i])
    # the padding is never drawn: every Hard spacing is one of Hard's choices
    x = np.asarray(traced.gate_pos)[2, :, :8, 0]
    assert set(np.round(np.diff(x, axis=1).ravel(), 4)) <= {1.0, 1.25, 1.5}


def test_a_scenario_with_too_many_choices_is_refused():
    with pytest.raises(ValueError, match=f"1 to {MAX_CHOICES} values"):
        Scenario("x", 4, 0.5, tuple(1.0 + 0.1 * i for i in range(9)), (1.0,), 5.0)


def test_clearance_scales_the_gate_bars_to_the_tracks_opening():
    """Easy's colliders asked about Hard's opening answer as Hard's own colliders;
    asked about their own opening, exactly as without the argument."""
    easy = make("easy", contacts="analytic")._colliders
    hard = make("hard", contacts="analytic")._colliders
    rng = np.random.default_rng(0)
    gate_pos = jnp.asarray(rng.uniform(-0.5, 0.5, (8, 3)), jnp.float32)
    yaw = rng.uniform(-1.0, 1.0, 8)
    gate_quat = jnp.asarray(
        np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], -1), jnp.float32
    )
    for _ in range(50):
        pos = jnp.asarray(rng.uniform(-0.6, 0.6, 3), jnp.float32)
        q = rng.normal(size=4)
        quat = jnp.asarray(q / np.linalg.norm(q), jnp.float32)
        args = (pos, quat, gate_pos, gate_quat)
        np.testing.assert_allclose(
            clearance(easy, *args, 0.225), clearance(hard, *args), atol=1e-6
        )
        assert clearance(easy, *args, 0.30) == clearance(easy, *args)


def _flight(env, params, steps=500):
    policy = make_expert(env)

    def run(key):
        s = env.reset(key, params)

        def step(s, _):
            s = env.step(s, policy(s), params)
            return s, (s.obs, s.reward, s.done, s.metrics)

        return jax.lax.scan(step, s, None, length=steps)[1]

    keys = jax.random.split(jax.random.PRNGKey(2), 4)
    return jax.device_get(jax.jit(jax.vmap(run))(keys))


def test_an_env_of_one_scenario_flies_anothers_as_that_scenarios_env():
    """Easy's env (analytic contacts) given Hard's TrackParams: the same Hard tracks,
    observations, rewards, passes and crashes as Hard's own env, step by step."""
    easy = make("easy", "mamdani", contacts="analytic")
    hard = make("hard", "mamdani", contacts="analytic")
    ours = _flight(easy, easy.params.replace(track=track_params("hard")))
    theirs = _flight(hard, hard.params)
    for a, b in zip(jax.tree.leaves(ours), jax.tree.leaves(theirs), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
    metrics = theirs[3]
    assert metrics["gates_passed"].max() >= 2  # the flights pass Hard gates
    assert theirs[2].any()  # and some end (a crash or a miss on Hard)


@pytest.fixture(scope="module")
def scenario_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("scenarios") / "run"
    train_main(
        [
            "--out", str(out), "--no-progress", "--scenario", "easy",
            "--rewards", "nonfuzzy", "--seeds", "1", "--num-envs", "4",
            "--horizon", "4", "--iterations", "1", "--chunk", "1",
            "--set", "update_epochs=1", "--set", "num_minibatches=1",
            "--sweep", "scenario=easy,hard",  # the default contacts=analytic
        ]
    )  # fmt: skip
    eval_main([str(out), "--episodes", "4"])
    return out


def test_a_scenario_sweep_evaluates_each_run_on_its_own_tracks(scenario_sweep):
    runs = json.loads((scenario_sweep / "eval.json").read_text())["runs"]
    assert [(r["scenario"], r["group"]) for r in runs] == [
        ("easy", "nonfuzzy [scenario=easy]"),
        ("hard", "nonfuzzy [scenario=hard]"),
    ]
    assert [len(r["per_gate_success"]) for r in runs] == [6, 8]


def test_mjx_contacts_refuse_scenarios_of_other_gate_sizes(tmp_path, capsys):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as err:
        train_main(
            [
                "--out",
                str(out),
                "--iterations",
                "1",
                "--sweep",
                "scenario=easy,hard",
                "--env",
                "contacts=mjx",
            ]  # fmt: skip
        )
    assert err.value.code == 2
    assert "need --env contacts=analytic" in capsys.readouterr().err
    assert not out.exists()


def test_read_study_splits_a_scenario_sweep_by_scenario(scenario_sweep):
    """The one-program study's figures read the folder as per-scenario folders."""
    from experiments.figures import read_study

    metrics_by, eval_by = read_study(scenario_sweep)
    assert set(metrics_by) == set(eval_by) == {"easy", "hard"}
    assert [(r["reward"], r["run_index"]) for r in eval_by["hard"]["runs"]] == [
        ("nonfuzzy", 1)
    ]
    assert list(eval_by["easy"]["formulations"]) == ["nonfuzzy"]
    assert {r["reward"] for r in metrics_by["hard"]} == {"nonfuzzy"}
    assert len(eval_by["hard"]["runs"][0]["per_gate_success"]) == 8
    from experiments.compare import pool

    metrics_by, eval_by = pool([scenario_sweep])  # experiments.compare's reading
    assert set(metrics_by) == set(eval_by) == {"easy", "hard"}
    assert [r["reward"] for r in eval_by["hard"]["runs"]] == ["nonfuzzy"]


def test_a_scenarios_run_in_a_scenario_sweep_learns_as_that_scenario_alone():
    """The Hard run of an Easy+Hard program (analytic contacts, Easy's model) equals
    Hard trained on its own (Hard's model) to the float reassociation of another
    batch size (tests/test_sweep.py measures it); the Easy run differs."""
    from fars_jax.ppo.config import PPOConfig
    from fars_jax.ppo.run import SweepSpec, build

    cfg = PPOConfig(
        num_envs=4, horizon=8, iterations=2, update_epochs=1, num_minibatches=1,
        chunk_iterations=2, checkpoint_every=2,
    )  # fmt: skip
    env = {"contacts": "analytic"}
    sweep = {"scenario": ("easy", "hard")}
    both = SweepSpec("easy", ("nonfuzzy",), (3,), cfg, env, sweep)
    alone = SweepSpec("hard", ("nonfuzzy",), (3,), cfg, env)

    def train(spec):
        trainer, inputs = build(spec)
        return jax.device_get(trainer.run_chunk(trainer.init_runs(*inputs), 2))

    (final2, m2), (final1, m1) = train(both), train(alone)
    for key in ("reward/total", "episode_length", "loss/total"):
        np.testing.assert_allclose(m2[key][1, 0], m1[key][0, 0], rtol=1e-4, atol=1e-7)
        np.testing.assert_allclose(m2[key][1], m1[key][0], rtol=5e-3, atol=1e-5)
    params = zip(
        jax.tree.leaves(final2.params), jax.tree.leaves(final1.params), strict=True
    )
    for a, b in params:
        np.testing.assert_allclose(a[1], b[0], rtol=5e-3, atol=1e-3)
    assert not np.allclose(m2["reward/total"][0], m2["reward/total"][1])


def test_videos_draw_the_gates_of_the_rendered_runs_scenario(scenario_sweep):
    """In an Easy-based folder the Hard run is drawn with Hard's gates; runs of both
    sizes in one video are refused, naming --run."""
    from fars_jax.export import ExportError
    from fars_jax.ppo.run import load_run
    from fars_jax.render import _gate_model

    loaded = load_run(scenario_sweep)

    def bar_half(model):  # the top bar's centre line height above the gate centre
        import mujoco

        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "gate0_top")
        return float(model.geom_pos[g, 2])

    assert bar_half(_gate_model(loaded, [0])) == pytest.approx(0.30 + 0.025)
    assert bar_half(_gate_model(loaded, [1])) == pytest.approx(0.225 + 0.025)
    with pytest.raises(ExportError, match="--run"):
        _gate_model(loaded, [0, 1])


@pytest.fixture(scope="module")
def scored_on_hard(scenario_sweep, tmp_path_factory):
    """fars-eval --scenario hard of the scenario sweep (4 episodes): its file."""
    out = tmp_path_factory.mktemp("on_hard") / "eval_hard.json"
    eval_main([str(scenario_sweep), "--episodes", "4", "--scenario", "hard",
               "--out", str(out)])  # fmt: skip
    return out


def test_fars_eval_scenario_writes_eval_scenario_json_by_default():
    import argparse
    from pathlib import Path

    from fars_jax.ppo.cli import _eval_out

    def out(policy="mode", weights=None, **kw):
        namespace = argparse.Namespace(dir=Path("d"), weights=weights, **kw)
        return _eval_out(namespace, policy)

    assert out(out=None, scenario="medium") == Path("d/eval_medium.json")
    assert out(out=None, scenario=None) == Path("d/eval.json")
    assert out(out=Path("x.json"), scenario="hard") == Path("x.json")
    # --policy other than the mode names its file after the policy
    assert out("sample", out=None, scenario=None) == Path("d/eval_sample.json")
    assert out("mean", out=None, scenario="hard") == Path("d/eval_hard_mean.json")
    # --weights named (not the folder's default) names its file after them too
    assert out(weights="last", out=None, scenario=None) == Path("d/eval_last.json")
    got = out("mean", weights="average", out=None, scenario="hard")
    assert got == Path("d/eval_hard_mean_average.json")


def test_fars_eval_on_another_scenario_scores_the_runs_on_its_tracks(
    scenario_sweep, scored_on_hard
):
    """--scenario hard: every run on Hard's tracks, into eval_hard.json. Retargeted,
    the run trained on Hard flies exactly its own flights (same tracks, env and
    policy), the Easy run flies Hard's tracks (8 gates of 0.45 m)."""
    from fars_jax.ppo.checkpoint import select_run
    from fars_jax.ppo.cli import _on_scenario
    from fars_jax.ppo.evaluate import rollout_trajectories
    from fars_jax.ppo.run import load_run

    other = json.loads(scored_on_hard.read_text())
    assert other["scenario"] == "hard" and other["trained_on"] == ["easy", "hard"]
    assert [r["scenario"] for r in other["runs"]] == ["hard", "hard"]
    assert [len(r["per_gate_success"]) for r in other["runs"]] == [8, 8]

    loaded = load_run(scenario_sweep)
    trainer, states = _on_scenario("hard", loaded.spec, loaded.states)

    def flights(trainer, states, i):
        return rollout_trajectories(trainer, select_run(states, i), num_tracks=2)

    own, moved = flights(loaded.trainer, loaded.states, 1), flights(trainer, states, 1)
    for key in ("pos", "gates_passed", "gate_pos"):
        np.testing.assert_array_equal(own[key], moved[key])
    easy_on_hard = flights(trainer, states, 0)
    assert easy_on_hard["num_gates"] == 8
    assert easy_on_hard["gate_radius"] == pytest.approx(0.225)
    np.testing.assert_array_equal(easy_on_hard["gate_pos"], own["gate_pos"])


def test_folder_trajectories_restore_and_compile_once_for_every_run(
    scenario_sweep, monkeypatch
):
    """The figures stage's flier: the folder's checkpoint is restored once and its
    flight compiled once for both runs (Easy's and Hard's, one program with the run
    state as an argument), each flight equal to the one-off `trajectories`; its
    preparation on another thread (as beside fars-eval) is that one restore and
    compilation too."""
    import threading

    from fars_jax.ppo import evaluate

    loads = []
    real_load = evaluate.load_run
    monkeypatch.setattr(evaluate, "load_run", lambda d: loads.append(d) or real_load(d))
    flier = evaluate.FolderTrajectories()
    preparing = threading.Thread(target=flier.prepare, args=(scenario_sweep, 2))
    preparing.start()
    easy, hard = flier(scenario_sweep, 0, num_tracks=2), flier(scenario_sweep, 1, 2)
    preparing.join()
    assert len(loads) == 1
    (program,) = flier._programs.values()
    assert program._cache_size() == 1  # one compilation served both runs
    assert (easy["num_gates"], hard["num_gates"]) == (6, 8)
    for i, flown in enumerate((easy, hard)):
        alone = evaluate.trajectories(scenario_sweep, i, num_tracks=2)
        for key in ("pos", "alive", "gates_passed", "gate_pos", "gate_yaw"):
            np.testing.assert_array_equal(flown[key], alone[key])


def test_replay_against_another_scenarios_eval_flies_its_tracks(
    scenario_sweep, scored_on_hard, tmp_path, capsys
):
    """The C replay of the Easy run's policy against an evaluation on Hard's tracks
    (fars-eval --scenario hard) flies Hard's tracks, its gap 0 on those episodes;
    asking for another scenario than that evaluation's is refused."""
    from fars_jax.export import export_main
    from fars_jax.replay import main as replay_main

    scored = scored_on_hard
    policy = tmp_path / "easy_run.npz"
    export_main([str(scenario_sweep), "--run", "0", "--out", str(policy)])
    capsys.readouterr()
    replay_main([str(policy), "--against", str(scored)])
    text = capsys.readouterr().out
    assert "hard: 4 episodes" in text and "largest gap 0.0 points" in text
    with pytest.raises(SystemExit) as err:
        replay_main([str(policy), "--against", str(scored), "--scenario", "easy"])
    assert err.value.code == 2
    assert "scored this run on hard's tracks" in capsys.readouterr().err


@pytest.mark.parametrize(
    "lacks",
    [(".track.", ".value_stats.", ".vd_floor"), (".value_stats.", ".vd_floor"),
     (".vd_floor",)],
    ids=["12-15", "12-16", "12-23"],
)  # fmt: skip
def test_a_checkpoint_from_before_track_params_loads_with_its_runs_scenarios(
    scenario_sweep, tmp_path, lacks
):
    """A folder written before `EnvParams.track` (2026-12-16),
    `RunState.value_stats` (2026-12-17) or `RewardWeights.vd_floor` (2026-12-24)
    existed (its checkpoint lacks those leaves:
    simulated by rewriting this one without them) still loads, each run's
    TrackParams from its scenario and empty value statistics, the leaves it holds
    from it; without that rule the restore fails."""
    import shutil

    import orbax.checkpoint as ocp

    from fars_jax.ppo.checkpoint import CheckpointError, Checkpoints
    from fars_jax.ppo.run import load_run

    folder = tmp_path / "old"
    shutil.copytree(scenario_sweep, folder)
    new = load_run(folder)
    ckpts = Checkpoints(folder / "checkpoints")
    step = ckpts.latest()
    target = _flat(new.states)
    saved = ckpts._restore_flat(step, target)
    older = {k: v for k, v in saved["state"].items() if not any(n in k for n in lacks)}
    assert len(older) < len(saved["state"])
    shutil.rmtree(folder / "checkpoints" / str(step))
    ckpts = Checkpoints(folder / "checkpoints")
    ckpts._manager.save(
        step,
        args=ocp.args.Composite(
            state=ocp.args.StandardSave(older), meta=ocp.args.JsonSave(saved["meta"])
        ),
        force=True,
    )
    ckpts._manager.wait_until_finished()
    with pytest.raises(CheckpointError, match="does not match"):
        ckpts.restore(jax.eval_shape(lambda: new.states), step)
    old = load_run(folder)
    for a, b in zip(jax.tree.leaves(old.states), jax.tree.leaves(new.states),
                    strict=True):  # fmt: skip
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(old.states.env_params.track.num_gates, [6, 8])


def _flat(tree):
    from fars_jax.ppo.checkpoint import flat_leaves

    return flat_leaves(tree)
