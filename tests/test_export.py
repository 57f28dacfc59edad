"""fars-export, the C-engine replay and fars-eval --video on a tiny CPU-trained run:
ONNX and numpy equal the JAX policy, metadata round-trips, the replay and the video
fly fars-eval's own episodes, bad input exits 2 writing nothing."""

from __future__ import annotations

import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import copy_of_tiny_run

from fars_jax.env.racing import OBS_LAYOUT
from fars_jax.export import (
    METADATA_FORMAT,
    act,
    export_main,
    load_npz,
    load_policy,
    network_output,
    read_metadata,
)
from fars_jax.ppo.checkpoint import select_run
from fars_jax.ppo.cli import eval_main, train_main
from fars_jax.ppo.evaluate import evaluate_runs
from fars_jax.ppo.run import load_run
from fars_jax.replay import main as replay_main
from fars_jax.replay import replay

EPISODES, SEED = 4, 7


@pytest.fixture(scope="module")
def trained(tiny_trained_once, tmp_path_factory):
    """``fars-train TINY``'s folder (conftest; test_ppo_cli's run: trained once a
    session, this module's copy)."""
    return copy_of_tiny_run(tiny_trained_once, tmp_path_factory, "export")


@pytest.fixture(scope="module")
def exported(trained, tmp_path_factory):
    d = tmp_path_factory.mktemp("policies")
    for fmt in ("onnx", "npz"):
        export_main([str(trained), "--run", "1", "--out", str(d / f"p.{fmt}")])
    return d / "p.onnx", d / "p.npz"


@pytest.fixture(scope="module")
def eval_outcomes(trained):
    loaded = load_run(trained)
    return evaluate_runs(
        loaded.trainer, loaded.states, EPISODES, seed=SEED, batch_size=4
    )


def test_onnx_and_numpy_equal_the_jax_policy(trained, exported):
    loaded = load_run(trained)
    state = select_run(loaded.states, 1)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(1000, 33)).astype(np.float32) * 3
    obs[:50] *= 1e3  # beyond the normaliser's clip
    want = np.asarray(
        jax.jit(loaded.trainer.policy(state))(jnp.asarray(obs), jax.random.key(0))[0]
    )
    assert np.ptp(want) > 0.1  # a policy that does something
    onnx_path, npz_path = exported
    np.testing.assert_allclose(load_policy(onnx_path)(obs), want, atol=1e-5, rtol=0)
    np.testing.assert_allclose(act(load_npz(npz_path), obs), want, atol=1e-5, rtol=0)
    np.testing.assert_allclose(load_policy(npz_path)(obs[:1]), want[:1], atol=1e-5)
    # the last layer before the squash: the stochastic policy's mean and raw scale
    logits = loaded.trainer.networks.policy_network.apply(
        state.normalizer, state.params.policy, jnp.asarray(obs)
    )
    out = network_output(load_npz(npz_path), obs)
    assert out.shape == (1000, 8)
    np.testing.assert_allclose(out, np.asarray(logits), atol=1e-4, rtol=1e-5)


def test_metadata_round_trips(trained, exported):
    onnx_meta, npz_meta = (read_metadata(p) for p in exported)
    assert onnx_meta == npz_meta
    assert onnx_meta["format"] == METADATA_FORMAT
    assert (onnx_meta["scenario"], onnx_meta["reward"], onnx_meta["seed"]) == (
        "easy", "mamdani", 4,
    )  # fmt: skip
    assert onnx_meta["run_index"] == 1 and onnx_meta["iteration"] == 2
    assert onnx_meta["weights"] == "last"
    layout = onnx_meta["observation"]["layout"]
    assert [(x["name"], x["size"]) for x in layout] == list(OBS_LAYOUT)
    assert layout[-1]["start"] + layout[-1]["size"] == 33
    action = onnx_meta["action"]
    assert action["order"] == ["thrust_fl", "thrust_fr", "thrust_rl", "thrust_rr"]
    assert action["mapping"] == "hover" and action["range"] == [-1.0, 1.0]
    assert onnx_meta["control_hz"] == pytest.approx(100.0)
    assert onnx_meta["policy"]["std_scale"] == 1.0  # no noise schedule
    assert "std = std_scale * (softplus(" in onnx_meta["policy"]["sampled"]
    json.dumps(onnx_meta)  # plain JSON


def test_metadata_carries_the_noise_schedules_factor(trained):
    """With ``noise_final`` the std training drew with at the exported iteration is
    the factor times the network's: the metadata says so (the tiny run's 2
    iterations done, its last factor)."""
    import dataclasses

    from fars_jax.export import run_metadata

    loaded = load_run(trained)
    hyper = loaded.states.hyper
    runs = np.asarray(hyper.learning_rate).shape[0]
    scheduled = loaded.states.replace(
        hyper=hyper.replace(noise_final=jnp.full((runs,), 0.25, jnp.float32))
    )
    meta = run_metadata(dataclasses.replace(loaded, states=scheduled), 1, "x")
    assert meta["policy"]["std_scale"] == pytest.approx(0.25)


def test_replay_flies_fars_evals_episodes(exported, eval_outcomes):
    for path in exported:
        flights, env = replay(path, episodes=EPISODES, seed=SEED)
        assert env.scenario.name == "easy"
        gates = [f.gates_passed for f in flights]
        collision = [f.collision for f in flights]
        assert gates == eval_outcomes.gates_passed[1].tolist()
        assert collision == eval_outcomes.collision[1].tolist()


def test_replay_cli_prints_per_gate_success(exported, capsys):
    replay_main([str(exported[0]), "--episodes", "2", "--eval-episodes", str(EPISODES),
                 "--seed", str(SEED)])  # fmt: skip
    out = capsys.readouterr().out
    assert "easy: 2 episodes" in out and "success" in out


def test_video_shows_fars_evals_episodes(trained, tmp_path, eval_outcomes):
    import imageio.v3 as iio

    out = tmp_path / "v.gif"
    # episodes 1 and 2 of the evaluation (--video-from 1), fars-eval's own
    args = ["--video", "2", "--video-from", "1", "--episodes", str(EPISODES),
            "--seed", str(SEED)]  # fmt: skip
    eval_main([str(trained), *args, "--run", "1", "--camera", "top", "--out", str(out)])
    frames = iio.imread(out)
    assert frames.ndim == 4 and frames.shape[1:] == (270, 480, 3) and len(frames) > 2
    clips = json.loads(out.with_suffix(".json").read_text())["clips"]
    assert [(c["run"], c["episode"]) for c in clips] == [(1, 1), (1, 2)]
    gates, collision = eval_outcomes.gates_passed[1], eval_outcomes.collision[1]
    assert [c["gates_passed"] for c in clips] == gates[1:3].tolist()
    assert [c["collision"] for c in clips] == collision[1:3].tolist()


def _bad_inputs(trained, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    no_ckpt = tmp_path / "no_ckpt"
    no_ckpt.mkdir()
    shutil.copy(trained / "config.json", no_ckpt / "config.json")
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    return [
        (empty, ["--out", str(tmp_path / "p.onnx")], "config.json not found"),
        (no_ckpt, ["--out", str(tmp_path / "p.onnx")], "no checkpoint found"),
        (trained, ["--run", "4", "--out", str(tmp_path / "p.onnx")], "--run 0..3"),
        (trained, ["--out", str(tmp_path / "nope" / "p.onnx")], "does not exist"),
        (trained, ["--out", str(a_file / "p.npz")], "does not exist"),
        (trained, ["--out", str(tmp_path / "p.txt")], "--format onnx|npz"),
    ]


def test_bad_input_exits_2_with_one_line_writing_nothing(trained, tmp_path, capsys):
    cases = _bad_inputs(trained, tmp_path)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    for run_dir, args, needle in cases:
        video = [a.replace("p.onnx", "v.mp4").replace("p.npz", "v.gif") for a in args]
        for main, argv, want in (
            (export_main, args, needle),
            (eval_main, [*video, "--video", "1"], needle.replace("--format onnx|npz",
                                                                 ".mp4 or .gif")),
        ):  # fmt: skip
            with pytest.raises(SystemExit) as err:
                main([str(run_dir), *argv])
            assert err.value.code == 2, (main, argv)
            msg = capsys.readouterr().err.strip()
            assert msg.startswith("error: ") and "\n" not in msg, msg
            assert want in msg, msg
    # episodes past the evaluation's, and --video-from without --video
    late = ["--video", "2", "--video-from", str(EPISODES - 1), "--episodes",
            str(EPISODES), "--out", str(tmp_path / "v.gif")]  # fmt: skip
    for argv, want in (
        (late, f"--video-from {EPISODES - 1} with --video 2 must be in 0.."),
        (["--video-from", "1"], "--run and --video-from select what a --video shows"),
    ):
        with pytest.raises(SystemExit) as err:
            eval_main([str(trained), *argv])
        assert err.value.code == 2 and want in capsys.readouterr().err, argv
    assert sorted(p.name for p in tmp_path.rglob("*")) == before
    assert not list(trained.glob("eval_video*"))


def test_replay_against_an_eval_json_prints_the_gap(trained, exported, capsys):
    """--against takes fars-eval's tracks from its eval.json and prints its per-gate
    success beside the replay's: on fars-eval's own episodes the gap is 0."""
    out = trained.parent / "eval_against.json"
    eval_main([str(trained), "--episodes", str(EPISODES), "--seed", str(SEED),
               "--out", str(out)])  # fmt: skip
    capsys.readouterr()
    replay_main([str(exported[1]), "--against", str(out)])
    text = capsys.readouterr().out
    assert f"easy: {EPISODES} episodes (seed {SEED})" in text
    assert "fars-eval " in text and "largest gap 0.0 points" in text
    # bad input: not an eval.json, another run's, more episodes than it has
    bad = trained.parent / "not_eval.json"
    bad.write_text("{}")
    for args, message in (
        (["--against", str(bad)], "not a fars-eval eval.json"),
        (["--against", str(out), "--episodes", "9"], "> the 4 episodes"),
    ):
        with pytest.raises(SystemExit) as exit_info:
            replay_main([str(exported[1]), *args])
        assert exit_info.value.code == 2
        assert message in capsys.readouterr().err
    other = json.loads(out.read_text())
    other["runs"][1]["seed"] = 999
    bad.write_text(json.dumps(other))
    with pytest.raises(SystemExit):
        replay_main([str(exported[1]), "--against", str(bad)])
    assert "is not the policy's" in capsys.readouterr().err
    # fars-eval --policy sample scored sampled actions; the replay flies the mode
    bad.write_text(json.dumps({**json.loads(out.read_text()), "policy": "sample"}))
    with pytest.raises(SystemExit) as exit_info:
        replay_main([str(exported[1]), "--against", str(bad)])
    assert exit_info.value.code == 2
    assert "scored the policy's sample" in capsys.readouterr().err
    # an evaluation of the other weights than those exported
    bad.write_text(json.dumps({**json.loads(out.read_text()), "weights": "average"}))
    with pytest.raises(SystemExit) as exit_info:
        replay_main([str(exported[1]), "--against", str(bad)])
    assert exit_info.value.code == 2
    assert "flew the average weights" in capsys.readouterr().err


def test_replay_video_shows_the_c_engine_flights(exported, tmp_path, capsys):
    """--video N renders the first N C-engine flights; FILE.json says what they were
    (the same outcomes the replay counts)."""
    import imageio.v3 as iio

    out = tmp_path / "replay.gif"
    args = ["--episodes", "2", "--eval-episodes", str(EPISODES), "--seed", str(SEED)]
    replay_main([str(exported[1]), *args, "--video", "2", "--camera", "side",
                 "--out", str(out)])  # fmt: skip
    assert f"wrote {out}" in capsys.readouterr().out
    frames = iio.imread(out)
    assert frames.ndim == 4 and frames.shape[1:] == (270, 480, 3) and len(frames) > 2
    assert np.abs(np.diff(frames.astype(np.int16), axis=0)).max() > 0  # it moves
    info = json.loads(out.with_suffix(".json").read_text())
    flights, _ = replay(exported[1], episodes=2, seed=SEED, eval_episodes=EPISODES)
    assert [c["episode"] for c in info["clips"]] == [0, 1]
    assert [c["gates_passed"] for c in info["clips"]] == [
        f.gates_passed for f in flights
    ]
    assert info["camera"] == "side" and info["episodes"] == EPISODES
    assert all(len(f.gates) == len(f.qpos) for f in flights)
    # --video-of: the crashed flights only, by their episode; none of a kind: exit 1
    flights, _ = replay(exported[1], episodes=EPISODES, seed=SEED)
    crashed = [e for e, f in enumerate(flights) if f.collision]
    args = ["--episodes", str(EPISODES), "--seed", str(SEED), "--video", "4"]
    assert crashed and not any(f.lap_steps > 0 for f in flights)  # a 2-iteration policy
    replay_main([str(exported[1]), *args, "--video-of", "crashes",
                 "--out", str(out)])  # fmt: skip
    clips = json.loads(out.with_suffix(".json").read_text())["clips"]
    assert [c["episode"] for c in clips] == crashed
    assert all(c["collision"] for c in clips)
    out.unlink()
    with pytest.raises(SystemExit) as err:
        replay_main([str(exported[1]), *args, "--video-of", "laps",
                     "--out", str(out)])  # fmt: skip
    assert "no laps among the 4 episodes flown" in str(err.value.code)
    assert not out.exists()


def test_replay_video_bad_input_exits_2_before_flying(exported, tmp_path, capsys):
    policy = str(exported[1])
    cases = [
        (["--video", "3", "--episodes", "2"], "--video 3 must be in 1..--episodes (2)"),
        (["--video", "0", "--episodes", "2"], "--video 0 must be in 1.."),
        (["--out", str(tmp_path / "v.gif")], "--out names the --video file"),
        (["--video-of", "crashes"], "--video-of chooses what a --video shows"),
        (["--video", "1", "--video-of", "wins"], "invalid choice: 'wins'"),
        (["--video", "1", "--out", str(tmp_path / "v.avi")], ".mp4 or .gif"),
        (["--video", "1", "--out", str(tmp_path / "no" / "v.gif")], "does not exist"),
    ]
    for args, want in cases:
        with pytest.raises(SystemExit) as err:
            replay_main([policy, "--episodes", "2", *args])
        assert err.value.code == 2, args
        msg = capsys.readouterr().err
        assert want in msg, msg
    assert list(tmp_path.iterdir()) == []


def test_average_weights_from_a_branch_through_resume_eval_and_export(
    trained, tmp_path, capsys
):
    """A folder that kept no average refuses ``--weights average`` (exit 2, the way
    out named, nothing written); a branch with ``--set policy_average`` starts the
    average at the branch's weights and carries it through a resume exactly;
    fars-eval and fars-export fly it by default, and the last weights when named."""
    for main, args in ((eval_main, ["--episodes", "2"]),
                       (export_main, ["--out", str(tmp_path / "no.npz")])):  # fmt: skip
        with pytest.raises(SystemExit) as err:
            main([str(trained), *args, "--weights", "average"])
        assert err.value.code == 2
        assert "--set policy_average=DECAY" in capsys.readouterr().err
    assert not (trained / "eval_average.json").exists()
    assert not (tmp_path / "no.npz").exists()
    branch = ["--from", str(trained), "--no-progress", "--set", "policy_average=0.5"]
    train_main([*branch, "--iterations", "4", "--out", str(tmp_path / "straight")])
    out = tmp_path / "avg"
    train_main([*branch, "--iterations", "3", "--out", str(out)])
    train_main(["--out", str(out), "--resume", "--iterations", "4", "--no-progress"])
    last, average = load_run(out, weights="last"), load_run(out)
    straight = load_run(tmp_path / "straight", weights="average")
    assert (last.weights, average.weights, average.iteration) == ("last", "average", 4)
    for a, b in zip(
        jax.tree.leaves(straight.states.params.policy),
        jax.tree.leaves(average.states.params.policy),
        strict=True,
    ):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)  # the resume's
    # the average is not the last weights, nor the branch's (iteration 2) weights
    source = load_run(trained)
    for other in (last, source):
        assert any(
            not np.allclose(a, b)
            for a, b in zip(jax.tree.leaves(other.states.params.policy),
                            jax.tree.leaves(average.states.params.policy), strict=True)
        )  # fmt: skip
    eval_main([str(out), "--episodes", "2"])
    eval_main([str(out), "--episodes", "2", "--weights", "last"])
    for name, weights in (("eval.json", "average"), ("eval_last.json", "last")):
        scores = json.loads((out / name).read_text())
        assert (scores["weights"], scores["iteration"]) == (weights, 4)
    obs = np.random.default_rng(1).normal(size=(200, 33)).astype(np.float32)
    for loaded, args in ((average, []), (last, ["--weights", "last"])):
        npz = tmp_path / f"{loaded.weights}.npz"
        export_main([str(out), "--run", "1", *args, "--out", str(npz)])
        assert read_metadata(npz)["weights"] == loaded.weights
        state = select_run(loaded.states, 1)
        pi = jax.jit(loaded.trainer.policy(state))
        want = pi(jnp.asarray(obs), jax.random.key(0))[0]
        np.testing.assert_allclose(act(load_npz(npz), obs), want, atol=1e-5, rtol=0)
