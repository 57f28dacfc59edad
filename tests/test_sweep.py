"""Variants as data: a --sweep trains in one program and equals its runs trained
separately; swept weights, PPO scalars and fuzzy systems reach what they change."""

from __future__ import annotations

import dataclasses
import json
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fars_jax.env import make
from fars_jax.env.params import set_field
from fars_jax.fuzzy import vd_reward, vd_spec
from fars_jax.fuzzy.cli import surface
from fars_jax.fuzzy.spec import system_from_spec
from fars_jax.ppo.cli import train_main
from fars_jax.ppo.config import PPOConfig, PPOHyper
from fars_jax.ppo.run import (
    SweepSpec,
    build,
    parse_skip_variants,
    parse_sweep,
    sweep_variants,
)

CFG = PPOConfig(
    num_envs=4,
    horizon=8,
    iterations=2,
    update_epochs=1,
    num_minibatches=1,
    chunk_iterations=2,
    checkpoint_every=2,
)


SWEEP = SweepSpec(
    "easy",
    ("mamdani",),
    (3,),
    CFG,
    sweep={"vd": (2.0, 5.0), "entropy_cost": (0.01, 0.05)},
)


@pytest.fixture(scope="module")
def trained():
    """The 4-variant sweep, the same sweep in another order, and every variant on
    its own; all through one Trainer, so the 4-run program and the 1-run program
    are each compiled once (the values are data)."""
    trainer, _ = build(SWEEP)

    def train(spec):
        _, inputs = build(spec)
        final, metrics = trainer.run_chunk(trainer.init_runs(*inputs), CFG.iterations)
        return jax.device_get((final, metrics))

    reordered = dataclasses.replace(
        SWEEP, sweep={"vd": (5.0, 2.0), "entropy_cost": (0.01, 0.05)}
    )
    alone = [
        train(
            dataclasses.replace(SWEEP, sweep={k: (v,) for k, v in r["sweep"].items()})
        )
        for r in SWEEP.runs
    ]
    return trainer, train(SWEEP), (reordered, train(reordered)), alone


def _leaves(final, i):
    return [np.asarray(x[i]) for x in jax.tree.leaves(final.params)]


def test_sweep_runs_equal_the_same_runs_in_another_order_bit_for_bit(trained):
    _, (final, metrics), (reordered, (final2, metrics2)), _ = trained
    labels2 = [r["variant_label"] for r in reordered.runs]
    for i, run in enumerate(SWEEP.runs):
        j = labels2.index(run["variant_label"])
        for key in ("reward/total", "reward/vd", "loss/total", "kl"):
            np.testing.assert_array_equal(metrics[key][i], metrics2[key][j])
        for a, b in zip(_leaves(final, i), _leaves(final2, j), strict=True):
            np.testing.assert_array_equal(a, b)


def test_sweep_runs_equal_each_variant_trained_alone(trained):
    _, (final, metrics), _, alone = trained
    for i, (one_final, one_metrics) in enumerate(alone):
        # Not bit-equal: XLA on CPU vectorises a batch of 4 runs differently from a
        # batch of 1, and the float reassociation grows through the rollout
        # (measured: ~1e-6 relative after the first iteration's update, ~1e-3 on
        # the second iteration's loss). Within one batch size it is bit-equal
        # (the test above).
        for key in ("reward/total", "reward/vd", "loss/total", "kl"):
            np.testing.assert_allclose(
                metrics[key][i, 0], one_metrics[key][0, 0], rtol=1e-4, atol=1e-7
            )
            np.testing.assert_allclose(
                metrics[key][i], one_metrics[key][0], rtol=5e-3, atol=1e-5
            )
        for a, b in zip(_leaves(final, i), _leaves(one_final, 0), strict=True):
            np.testing.assert_allclose(a, b, rtol=5e-3, atol=1e-3)
    # the variants differ from one another (the values reached the program)
    assert not np.allclose(metrics["reward/vd"][0], metrics["reward/vd"][2])
    assert not np.allclose(metrics["loss/entropy"][0], metrics["loss/entropy"][1])


def test_sweep_compiles_once_per_batch_size(trained):
    trainer = trained[0]
    # 4 runs (two sweeps in different orders) and 1 run (four variants): 2 programs
    assert trainer.run_chunk._cache_size() == 2


def test_doubled_gate_weight_doubles_the_gate_reward_on_a_pass():
    env = make("easy", "mamdani")
    state = env.reset(jax.random.PRNGKey(0))
    track = state.info["track"]
    g = track.gate_pos[0]
    n = track.gate_normal[0]
    start = env.make_state(
        track,
        g - 0.2 * n,
        jnp.array([1.0, 0.0, 0.0, 0.0]),
        3.0 * n,
        jnp.zeros(3),
        jax.random.PRNGKey(1),
    )
    base = env.params
    params = jax.tree.map(lambda *x: jnp.stack(x), base, set_field(base, "gate", 20.0))

    def fly(p):
        def step(s, _):
            s = env.step(s, jnp.zeros(4), p)
            return s, s.metrics["reward/gate"]

        return jax.lax.scan(step, start, None, length=15)[1].sum()

    totals = np.asarray(jax.jit(jax.vmap(fly))(params))
    assert totals[0] == pytest.approx(10.0) and totals[1] == pytest.approx(20.0)


def test_custom_fuzzy_spec_changes_r_vd_as_its_surface_predicts(tmp_path):
    spec = vd_spec("mamdani", "monotone")
    spec["inputs"][0]["terms"]["near"]["params"] = [0.0, 0.0, 0.2, 0.5]
    env = make("easy", "mamdani", vd=5.0, vd_progress=0.0)  # R paid per step
    params = env.params.replace(mamdani=system_from_spec(spec))
    state = env.reset(jax.random.PRNGKey(4))
    out = jax.jit(env.step)(state, jnp.zeros(4), params)
    plain = jax.jit(env.step)(state, jnp.zeros(4))
    p, v = out.pipeline_state.qpos[:3], out.pipeline_state.qvel[:3]
    d = float(jnp.linalg.norm(p - state.info["track"].gate_pos[0]))
    speed = float(jnp.linalg.norm(v))
    # fars-fuzzy surface of the same spec, at that (distance, speed) point
    data = surface("mamdani", 2, spec)
    assert data["system"] == spec
    r = float(vd_reward(jnp.asarray(d), jnp.asarray(speed), system=params.mamdani))
    w = env.params.weights
    np.testing.assert_allclose(out.metrics["reward/vd"], w.vd * r * env.dt, rtol=1e-5)
    assert out.metrics["reward/vd"] != plain.metrics["reward/vd"]
    # the surface's own corners are that system's values
    corner = float(vd_reward(jnp.float32(0.0), jnp.float32(0.0), system=params.mamdani))
    assert data["reward"][0][0] == pytest.approx(corner, abs=1e-6)


def test_bad_sweeps_are_refused_with_the_valid_fields(tmp_path, capsys):
    for args, message in [
        (["--sweep", "num_envs=4,8"], "not a traced field; sweepable:"),
        (["--sweep", "vd"], "expected FIELD=V1,V2"),
        (["--sweep", "vd=1,abc"], "could not convert"),
        (["--sweep", "vd=1,1"], "duplicates"),
        (["--sweep", "rules=paper,zigzag"], "unknown rule table"),
        (["--sweep", "mf.distance.close.1=0.1,0.2"], "unknown term"),
        (["--set", "kl_stop=none", "--sweep", "kl_stop=0.1,0.2"], "is off"),
        (
            ["--env", "vd_mode=potential", "--env", "vd=5", "--sweep", "vd=1,2"],
            "sweep vd_potential instead",
        ),
        (["--env", "vd_mode=potential"], "vd is 0 (the defaults pay R per metre"),
        (["--fuzzy-spec", str(tmp_path / "missing.json")], "cannot read"),
        (["--sweep", "vd=1,2", "--skip-variant", "gate=1"], "gate is not swept"),
        (["--sweep", "vd=1,2", "--skip-variant", "vd=3"], "not among its swept"),
        (
            ["--sweep", "vd=1,2", "--skip-variant", "vd=1", "--skip-variant", "vd=2"],
            "leaves no variant",
        ),
    ]:
        out = tmp_path / "never"
        with pytest.raises(SystemExit) as err:
            train_main(["--out", str(out), "--iterations", "1", *args])
        assert err.value.code == 2, args
        assert message in capsys.readouterr().err, args
        assert not out.exists()


def test_skip_variant_leaves_out_the_matching_variants_only():
    sweep = parse_sweep(["die=5,10", "discount=0.99,0.995", "kl_target=0.008,0.016"])
    skip = parse_skip_variants(
        ["kl_target=0.016,die=10", "kl_target=0.016,discount=0.995"], sweep
    )
    assert skip == ({"kl_target": 0.016, "die": 10.0},
                    {"kl_target": 0.016, "discount": 0.995})  # fmt: skip
    kept = sweep_variants(sweep, skip)
    # the 2 x 2 crash grid at the control's KL target, and the KL target alone
    assert len(sweep_variants(sweep)) == 8 and len(kept) == 5
    assert {"die": 5.0, "discount": 0.99, "kl_target": 0.016} in kept
    assert all(v["kl_target"] == 0.008 for v in kept if v["die"] == 10.0)
    spec = SweepSpec("hard", ("nonfuzzy",), (5, 8), CFG, sweep=sweep,
                     skip_variants=skip)  # fmt: skip
    assert [r["variant"] for r in spec.runs] == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4]
    again = SweepSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
    assert again.runs == spec.runs and again.skip_variants == skip
    for items, message in [
        (["die"], "expected FIELD=VALUE"),
        (["die=5,die=10"], "die given twice"),
        (["rules=paper"], "rules is not swept (swept: die, discount, kl_target)"),
    ]:
        with pytest.raises(ValueError, match=re.escape(message)):
            parse_skip_variants(items, sweep)


def test_parse_sweep_and_hyper_overrides():
    assert parse_sweep(["vd=1,2", "rules=paper,monotone"]) == {
        "vd": (1.0, 2.0),
        "rules": ("paper", "monotone"),
    }
    hyper = PPOHyper.from_config(CFG, entropy_cost=0.03)
    assert float(hyper.entropy_cost) == pytest.approx(0.03)
    with pytest.raises(ValueError, match="clip_epsilon must be in"):
        PPOHyper.from_config(CFG, clip_epsilon=1.5)


@pytest.fixture(scope="module")
def cli_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "run"
    train_main(
        [
            "--out", str(out), "--no-progress", "--scenario", "easy",
            "--rewards", "mamdani", "--seeds", "1,2", "--num-envs", "4",
            "--horizon", "4", "--iterations", "2", "--chunk", "1",
            "--checkpoint-every", "1",
            "--set", "update_epochs=1", "--set", "num_minibatches=1",
            "--sweep", "rules=paper,monotone",
        ]
    )  # fmt: skip
    return out


def _rows(folder):
    return [json.loads(x) for x in (folder / "metrics.jsonl").read_text().splitlines()]


def test_sweep_cli_writes_variants_everywhere(cli_sweep):
    config = json.loads((cli_sweep / "config.json").read_text())
    assert [r["variant_label"] for r in config["runs"]] == [
        "rules=paper",
        "rules=paper",
        "rules=monotone",
        "rules=monotone",
    ]  # seeds inner
    assert sorted(r["variant"] for r in _rows(cli_sweep)) == [0] * 4 + [1] * 4


def test_branch_continues_a_run_exactly_and_under_a_variant(
    cli_sweep, tmp_path, capsys
):
    same = tmp_path / "same"
    train_main(["--from", f"{cli_sweep}:1", "--out", str(same), "--no-progress"])
    config = json.loads((same / "config.json").read_text())
    assert config["branched_from"]["iteration"] == 1
    # no change: iteration 2 of the branch is iteration 2 of the source, bit for bit
    want = [r for r in _rows(cli_sweep) if r["iteration"] == 2]
    got = _rows(same)
    assert [r["iteration"] for r in got] == [2] * 4
    for a, b in zip(want, got, strict=True):
        for key in ("reward/total", "loss/total", "kl", "learning_rate"):
            assert a[key] == b[key], key
    # --seeds picks some of the runs: seed 2 of each variant, as it went on in the
    # source (a smaller program: equal to float rounding, not bit for bit)
    some = tmp_path / "some"
    train_main(["--from", f"{cli_sweep}:1", "--out", str(some), "--no-progress",
                "--seeds", "2"])  # fmt: skip
    config = json.loads((some / "config.json").read_text())
    assert config["seeds"] == [2] and config["branched_from"]["runs"] == [1, 3]
    want2 = [r for r in want if r["seed"] == 2]
    got2 = _rows(some)
    assert [(r["seed"], r["variant"]) for r in got2] == [(2, 0), (2, 1)]
    for a, b in zip(want2, got2, strict=True):
        for key in ("reward/total", "loss/total", "learning_rate"):
            assert b[key] == pytest.approx(a[key], rel=1e-4, abs=1e-6), key
    # under a variant: each source run continues under each new value
    var = tmp_path / "var"
    # (--skip-variant: the paper table's runs under gate 10 only)
    train_main(
        ["--from", str(cli_sweep), "--out", str(var), "--iterations", "3",
         "--no-progress", "--sweep", "gate=10,20", "--env", "miss_ends_episode=0",
         "--skip-variant", "rules=paper,gate=20"]
    )  # fmt: skip
    config = json.loads((var / "config.json").read_text())
    assert config["branched_from"] == {"dir": str(cli_sweep), "iteration": 2,
                                       "runs": [0, 1, 2, 3, 2, 3]}  # fmt: skip
    assert config["env"] == {"miss_ends_episode": 0}
    assert config["skip_variants"] == [{"rules": "paper", "gate": 20.0}]
    assert [r["iteration"] for r in _rows(var)] == [3] * 6
    _figures_read_a_branch_with_its_history(cli_sweep, same, some, var)
    # --sweep of a swept field picks its variants (a study's Hard runs): the
    # monotone runs, as they went on in the source
    part = tmp_path / "part"
    train_main(["--from", f"{cli_sweep}:1", "--out", str(part), "--no-progress",
                "--sweep", "rules=monotone"])  # fmt: skip
    config = json.loads((part / "config.json").read_text())
    assert config["sweep"] == {"rules": ["monotone"]}
    assert config["branched_from"]["runs"] == [2, 3]
    assert [r["variant_label"] for r in config["runs"]] == ["rules=monotone"] * 2
    for a, b in zip(want[2:], _rows(part), strict=True):
        assert (a["seed"], b["variant"]) == (b["seed"], 0)
        for key in ("reward/total", "loss/total", "learning_rate"):
            assert b[key] == pytest.approx(a[key], rel=1e-4, abs=1e-6), key
    for args, message in [
        (["--iterations", "2"], "pass --iterations above it"),
        (["--num-envs", "8", "--iterations", "3"], "num_envs is 4"),
        (["--sweep", "rules=monotone,paper,paper", "--iterations", "3"], "duplicate"),
        (["--seeds", "3", "--iterations", "3"], "seeds 3 not in the source folder"),
        # the default's value, said: a pick (not "nothing said, all runs")
        (["--seed", "0", "--iterations", "3"], "seeds 0 not in the source folder"),
        (["--reward", "sugeno", "--iterations", "3"], "rewards sugeno not in the"),
        (["--scenario", "hard", "--iterations", "3"], "keeps the source folder's"),
        (
            ["--set", "value_normalization=true", "--iterations", "3"],
            "trained in the other units",
        ),
    ]:
        bad = tmp_path / "bad"
        with pytest.raises(SystemExit) as err:
            train_main(["--from", str(cli_sweep), "--out", str(bad), *args])
        assert err.value.code == 2 and not bad.exists(), args
        assert message in capsys.readouterr().err, args
    with pytest.raises(SystemExit) as err:  # a value the source did not train
        train_main(["--from", str(var), "--out", str(bad), "--iterations", "4",
                    "--sweep", "gate=20,30"])  # fmt: skip
    assert err.value.code == 2 and not bad.exists()
    assert (
        "--sweep gate=30.0: not swept in the source folder (its gate: 10.0, 20.0)"
        in capsys.readouterr().err
    )


def _figures_read_a_branch_with_its_history(source, same, some, var):
    """The figures' reader puts a branch's source rows up to the branch iteration
    first, as the runs they became, so curves and milestones count from iteration 1;
    without the source folder, the branch's own rows."""
    import shutil

    from experiments.figures import read_metrics

    def plain(row):
        return {k: v for k, v in row.items() if k != "reward"}  # groups renamed

    source_rows = _rows(source)
    got = read_metrics(same / "metrics.jsonl")
    assert [r["iteration"] for r in got] == [1] * 4 + [2] * 4
    assert [plain(r) for r in got[:4]] == [plain(r) for r in source_rows[:4]]
    got = read_metrics(some / "metrics.jsonl")  # seed 2 of each variant: runs 1, 3
    assert [(r["iteration"], r["seed"], r["variant"]) for r in got] == [
        (1, 2, 0), (1, 2, 1), (2, 2, 0), (2, 2, 1)]  # fmt: skip
    assert got[1]["loss/total"] == source_rows[3]["loss/total"]
    # under a new variant: runs 0, 1, 2, 3, 2, 3 of the source, iterations 1-2
    got = read_metrics(var / "metrics.jsonl")
    assert [r["iteration"] for r in got] == [1] * 6 + [2] * 6 + [3] * 6
    by_source, own = [0, 1, 2, 3, 2, 3], _rows(var)
    for j, row in enumerate(got[6:12]):
        assert row["variant"] == own[j]["variant"]
        assert row["loss/total"] == source_rows[4 + by_source[j]]["loss/total"]
    gone = source.parent / "moved"
    shutil.move(source, gone)
    try:
        assert [r["iteration"] for r in read_metrics(var / "metrics.jsonl")] == [3] * 6
    finally:
        shutil.move(gone, source)


def test_env_presets_expand_before_explicit_env_items():
    from fars_jax.env.racing import ENV_PRESETS, env_preset_items, make_config
    from fars_jax.ppo.cli import _spec_from_args, _train_parser

    parser = _train_parser()
    args = parser.parse_args(
        ["--out", "x", "--env-preset", "paper-literal", "--env", "vd=2"]
    )
    spec = _spec_from_args(args, parser)
    assert spec.env_overrides == {**ENV_PRESETS["paper-literal"], "vd": 2}
    cfg = make_config(**spec.env_overrides)
    assert cfg.miss_ends_episode == 0.0 and cfg.weights.vd_progress == 0.0
    assert cfg.rules == "paper"  # the paper's rule table, not the default monotone
    with pytest.raises(ValueError, match="unknown env preset 'nope'; valid:"):
        env_preset_items("nope")


def test_dated_presets_restore_the_defaults_of_their_dates():
    """Half the retreat charge and the closed-form contacts are the defaults; the
    presets of the defaults before them charge nothing for a metre back (2026-12-15,
    2026-12-21, each with its table) and use MJX's contacts (all three)."""
    from fars_jax.env.racing import ENV_PRESETS, make_config

    now = make_config()
    assert now.weights.vd_retreat == 0.5 and now.rules == "monotone"
    assert now.contacts == "analytic"
    dated = (
        ("defaults-2026-12-15", 0.0, "paper"),
        ("defaults-2026-12-21", 0.0, "monotone"),
        ("defaults-2026-12-23", 0.5, "monotone"),
    )
    for name, retreat, rules in dated:
        cfg = make_config(**ENV_PRESETS[name])
        assert (cfg.weights.vd_retreat, cfg.rules, cfg.contacts) == (
            retreat,
            rules,
            "mjx",
        ), name


def test_a_miss_ends_the_episode_only_where_miss_ends_episode():
    env = make("easy", "nonfuzzy")
    state = env.reset(jax.random.PRNGKey(0))
    track = state.info["track"]
    g, n = track.gate_pos[0], track.gate_normal[0]
    side = jnp.array([-n[1], n[0], 0.0])
    start = env.make_state(
        track,
        g - 0.3 * n + 1.0 * side,  # beside the opening
        jnp.array([1.0, 0.0, 0.0, 0.0]),
        3.0 * n,
        jnp.zeros(3),
        jax.random.PRNGKey(1),
    )
    base = set_field(env.params, "miss_ends_episode", 1.0)
    params = jax.tree.map(
        lambda *x: jnp.stack(x), base, set_field(base, "miss_ends_episode", 0.0)
    )

    def fly(p):
        def step(s, _):
            s = env.step(s, jnp.zeros(4), p)
            return s, (s.metrics["miss"], s.done, s.metrics["reward/die"])

        return jax.lax.scan(step, start, None, length=20)[1]

    miss, done, die = (np.asarray(x) for x in jax.jit(jax.vmap(fly))(params))
    assert miss[0].sum() == 1 and miss[1].sum() == 1  # both cross outside once
    t = int(np.argmax(miss[0]))
    assert done[0, t] == 1 and die[0, t] == -base.weights.die
    assert done[1].sum() == 0 and die[1].sum() == 0  # the episode goes on


@pytest.mark.parametrize(
    "item, message",
    [
        ("die=abc", "die must be a number, got 'abc'"),
        ("weights=1", "set weights flat"),
        ("drone=1", "set its fields flat"),
        ("episode_seconds=x", "episode_seconds must be a number"),
    ],
)
def test_bad_env_values_exit_2_before_anything_is_written(
    tmp_path, capsys, item, message
):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as err:
        train_main(["--out", str(out), "--env", item])
    assert err.value.code == 2 and message in capsys.readouterr().err
    assert not out.exists()
