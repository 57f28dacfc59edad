"""PPO numerics: GAE against a plain loop, config validation, learning on a probe task,
seeds and formulations vmapped in one program."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.agents.ppo import losses as brax_losses
from brax.training.agents.ppo.losses import compute_gae as brax_gae
from conftest import (
    LOSS_KWARGS,
    assert_learned_the_probe,
    probe_config,
    probe_minibatch,
    train_probe,
)

from fars_jax.ppo.config import (
    PRESETS,
    PPOConfig,
    PPOHyper,
    parse_overrides,
    preset,
)
from fars_jax.ppo.gae import compute_gae
from fars_jax.ppo.loss import BRAX_MIN_STD, ppo_loss, scale_policy_noise
from fars_jax.ppo.probe import TargetProbe
from fars_jax.ppo.train import (
    Trainer,
    adapt_learning_rate,
    entropy_cost_at,
    kl_target_at,
    noise_scale_at,
)

PROBE_CFG = probe_config()


def gae_loop(rewards, values, bootstrap, termination, truncation, gamma, lam):
    """Textbook GAE, one env at a time, written as plainly as possible.

    A terminated step has no future; a truncated step's transition is dropped
    (Brax's convention) and the recursion restarts there.
    """
    T, B = rewards.shape
    adv = np.zeros((T, B))
    for b in range(B):
        acc = 0.0
        for t in reversed(range(T)):
            next_v = values[t + 1, b] if t + 1 < T else bootstrap[b]
            if truncation[t, b]:
                acc = 0.0
                adv[t, b] = 0.0
                continue
            nonterminal = 1.0 - termination[t, b]
            delta = rewards[t, b] + gamma * nonterminal * next_v - values[t, b]
            acc = delta + gamma * lam * nonterminal * acc
            adv[t, b] = acc
    return adv + values, adv


@pytest.mark.parametrize("gae", [compute_gae, brax_gae], ids=["prefix_scan", "brax"])
def test_gae_matches_plain_loop(gae):
    rng = np.random.default_rng(0)
    T, B = 12, 5
    rewards = rng.normal(size=(T, B))
    values = rng.normal(size=(T, B))
    bootstrap = rng.normal(size=(B,))
    termination = (rng.random((T, B)) < 0.15).astype(np.float64)
    truncation = ((rng.random((T, B)) < 0.1) & (termination == 0)).astype(np.float64)
    vs, adv = gae(
        jnp.asarray(truncation, jnp.float32),
        jnp.asarray(termination, jnp.float32),
        jnp.asarray(rewards, jnp.float32),
        jnp.asarray(values, jnp.float32),
        jnp.asarray(bootstrap, jnp.float32),
        lambda_=0.9,
        discount=0.97,
    )
    vs_ref, adv_ref = gae_loop(
        rewards, values, bootstrap, termination, truncation, 0.97, 0.9
    )
    # Brax's advantages use the lambda-return of the next step; vs are the targets.
    np.testing.assert_allclose(
        np.asarray(vs),
        vs_ref * (1 - truncation) + values * truncation,
        rtol=1e-5,
        atol=1e-5,
    )
    mask = truncation == 0
    np.testing.assert_allclose(
        np.asarray(adv)[mask],
        (
            rewards
            + 0.97
            * (1 - termination)
            * np.concatenate([vs_ref[1:], bootstrap[None]], 0)
            - values
        )[mask],
        rtol=1e-5,
        atol=1e-5,
    )


def test_gae_hand_computed():
    # One env, 3 steps, no termination: lambda = 1 gives discounted returns.
    r = jnp.array([[1.0], [2.0], [3.0]])
    v = jnp.zeros((3, 1))
    vs, adv = compute_gae(
        jnp.zeros((3, 1)),
        jnp.zeros((3, 1)),
        r,
        v,
        jnp.array([10.0]),
        lambda_=1.0,
        discount=0.5,
    )
    # G2 = 3 + 0.5*10 = 8; G1 = 2 + 0.5*8 = 6; G0 = 1 + 0.5*6 = 4
    np.testing.assert_allclose(np.asarray(vs)[:, 0], [4.0, 6.0, 8.0], rtol=1e-6)


def test_truncation_bootstrap_folds_value_into_reward():
    cfg = PPOConfig(num_envs=4, horizon=4, num_minibatches=2, discount=0.9)
    trainer = Trainer(cfg, TargetProbe(episode_length=3))
    state = trainer.init(jax.random.PRNGKey(0), 0)
    _, _, _, data, _, _ = trainer._rollout(state, jax.random.PRNGKey(1))
    out = trainer._bootstrap_truncation(state, data)
    trunc = np.asarray(data.extras["state_extras"]["truncation"])
    values = np.asarray(
        trainer.networks.value_network.apply(
            state.normalizer, state.params.value, data.observation
        )
    )
    np.testing.assert_allclose(
        np.asarray(out.reward),
        np.asarray(data.reward) + 0.9 * trunc * values,
        rtol=1e-6,
    )
    assert trunc.sum() > 0
    assert np.all(np.asarray(out.extras["state_extras"]["truncation"]) == 0)
    # A truncated step is terminal for GAE after folding: discount = 0 there.
    assert np.all(np.asarray(out.discount)[trunc > 0] == 0)


def test_loss_matches_brax_compute_ppo_loss():
    # ppo_loss is Brax's loss with GAE as a prefix scan: same value, metrics and
    # gradients on a real rollout, with truncations and terminations in it, after the
    # policy has moved from the behaviour one (so ratios and KL are not trivial).
    cfg = PPOConfig(num_envs=8, horizon=16, num_minibatches=2, discount=0.9)
    trainer, state, data = probe_minibatch(cfg)
    assert float(jnp.sum(data.extras["state_extras"]["truncation"])) > 0
    params = jax.tree_util.tree_map(
        lambda p: p + 0.05 * jax.random.normal(jax.random.PRNGKey(2), p.shape),
        state.params,
    )
    kwargs = LOSS_KWARGS
    args = (state.normalizer, data, jax.random.PRNGKey(3), trainer.networks)

    def ours(p):
        return ppo_loss(p, *args, **kwargs)

    def brax(p):
        return brax_losses.compute_ppo_loss(p, *args, **kwargs)

    (l1, m1), g1 = jax.value_and_grad(ours, has_aux=True)(params)
    (l2, m2), g2 = jax.value_and_grad(brax, has_aux=True)(params)
    np.testing.assert_allclose(float(l1), float(l2), rtol=1e-5, atol=1e-6)
    for k in m1:
        np.testing.assert_allclose(float(m1[k]), float(m2[k]), rtol=1e-4, atol=1e-6)
    assert float(m1["kl_mean"]) > 1e-4  # the perturbation moved the policy
    for a, b in zip(
        jax.tree_util.tree_leaves(g1), jax.tree_util.tree_leaves(g2), strict=True
    ):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)


def test_kl_adaptive_schedule():
    cfg = PPOConfig(kl_target=0.01, learning_rate=1e-3)
    lr = jnp.asarray(1e-3)
    assert float(adapt_learning_rate(lr, jnp.asarray(0.05), cfg)) == pytest.approx(
        1e-3 / 1.5
    )
    assert float(adapt_learning_rate(lr, jnp.asarray(0.001), cfg)) == pytest.approx(
        1.5e-3
    )
    assert float(adapt_learning_rate(lr, jnp.asarray(0.01), cfg)) == pytest.approx(1e-3)
    fixed = dataclasses.replace(cfg, kl_target=None)
    assert float(adapt_learning_rate(lr, jnp.asarray(1.0), fixed)) == pytest.approx(
        1e-3
    )


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"num_envs": 10, "num_minibatches": 4}, "does not split"),
        ({"horizon": 0}, "horizon must be a positive integer"),
        ({"discount": 1.5}, "discount must be in"),
        ({"activation": "gelu"}, "valid choices: elu"),
        ({"learning_rate": 1.0}, "must lie in"),
        ({"obs_norm_clip": 0.0}, "obs_norm_clip must be > 0 or None"),
        ({"kl_stop": 0.0}, "kl_stop must be > 0 or None"),
        ({"entropy_final": -0.01}, "entropy_final must be >= 0"),
        ({"kl_final": 0.0}, "kl_final must be > 0 or None"),
        ({"kl_target": None, "kl_final": 0.002}, "set kl_target too"),
        ({"obs_norm_iterations": -1}, "obs_norm_iterations must be an integer >= 0"),
        ({"policy_average": 1.0}, r"policy_average must be in \[0, 1\)"),
        ({"noise_final": 0.0}, "noise_final must be > 0 or None"),
        (
            {"noise_final": 0.3, "policy_distribution": "normal"},
            "use policy_distribution=tanh_normal or noise_final=none",
        ),
        ({"noise_final": 0.3, "gae": "brax_scan"}, "noise_final needs gae=prefix"),
    ],
)
def test_config_rejects_impossible_settings(overrides, message):
    with pytest.raises(ValueError, match=message):
        PPOConfig(**overrides)


def test_presets_and_round_trip():
    paper = PRESETS["paper"]
    assert (paper.num_envs, paper.horizon, paper.iterations) == (2048, 128, 400)
    assert paper.policy_hidden == (128, 128) and paper.learning_rate == 4e-4
    assert paper.clip_epsilon == 0.2 and paper.entropy_cost == 0.01
    assert paper.batch_size == 2048 * 128 and paper.minibatch_envs == 512
    assert PPOConfig.from_dict(paper.to_dict()) == paper
    with pytest.raises(ValueError, match="valid: paper, cpu"):
        preset("gpu")
    with pytest.raises(ValueError, match="unknown PPOConfig fields"):
        PPOConfig.from_dict({"num_env": 3})
    # a config.json from before obs_norm_clip existed: trained (and so loads) unclipped
    old = {k: v for k, v in paper.to_dict().items() if k != "obs_norm_clip"}
    assert paper.obs_norm_clip == 10.0
    assert PPOConfig.from_dict(old).obs_norm_clip is None
    # ... and from before policy_average: kept no average (its checkpoints hold none)
    old = {k: v for k, v in paper.to_dict().items() if k != "policy_average"}
    assert (paper.policy_average, PRESETS["cpu"].policy_average) == (0.95, None)
    assert PPOConfig.from_dict(old).policy_average is None


def test_parse_overrides_types_each_field():
    got = parse_overrides(
        [
            "normalize_observations=False",
            "kl_target=None",
            "obs_norm_clip=5",
            "policy_hidden=64,64,32",
            "num_envs=256",
            "activation=tanh",
            "obs_norm_iterations=100",
        ]
    )
    assert got == {
        "normalize_observations": False,
        "kl_target": None,
        "obs_norm_clip": 5.0,
        "policy_hidden": (64, 64, 32),
        "num_envs": 256,
        "activation": "tanh",
        "obs_norm_iterations": 100,
    }
    assert type(got["obs_norm_clip"]) is float and type(got["num_envs"]) is int
    with pytest.raises(ValueError, match="num_envs='2.5': expected int"):
        parse_overrides(["num_envs=2.5"])
    with pytest.raises(ValueError, match="learning_rate='none': expected float$"):
        parse_overrides(["learning_rate=none"])  # not an optional field


@pytest.mark.parametrize("clip", [10.0, None])
def test_a_feature_constant_so_far_reaches_the_policy_clipped(clip):
    """The racing env's phase flag is 0 until the first lap: its running std sits at
    the 1e-6 floor, so the first 1 normalises to ~1e6 unless clipped."""
    from brax.training.acme import running_statistics

    from fars_jax.ppo.train import make_networks

    class Spec:
        observation_size, action_size = 3, 2

    cfg = dataclasses.replace(PRESETS["cpu"], obs_norm_clip=clip)
    nets = make_networks(cfg, Spec())
    norm = running_statistics.init_state(jax.ShapeDtypeStruct((3,), jnp.float32))
    seen = jnp.array([[0.5, -1.0, 0.0], [1.5, 1.0, 0.0]])  # dim 2 always 0
    norm = running_statistics.update(norm, seen)
    params = nets.policy_network.init(jax.random.PRNGKey(0))
    obs = jnp.array([1.0, 0.0, 1.0])  # dim 2 changes for the first time
    out = nets.policy_network.apply(norm, params, obs)
    hidden_in = nets.policy_network.apply(norm, params, obs.at[2].set(0.0))
    shift = float(jnp.max(jnp.abs(out - hidden_in)))
    if clip is None:
        assert shift > 1e3  # the unclipped input blows the output up
    else:
        assert shift < 50.0 and bool(jnp.all(jnp.isfinite(out)))


@pytest.mark.parametrize("normalize", [False, True])
def test_policy_shift_metrics_split_normaliser_from_parameters(normalize):
    """kl_normalizer: the same parameters under the updated normaliser; kl_iteration:
    the next behaviour policy. Brax's KL of identical Gaussians is act * log(1+1e-5)."""
    cfg = PPOConfig(
        num_envs=8,
        horizon=8,
        num_minibatches=2,
        normalize_observations=normalize,
        policy_last_layer_scale=1.0,  # outputs that depend on the inputs from the start
    )
    probe = TargetProbe()
    trainer = Trainer(cfg, probe)
    state = trainer.init(jax.random.PRNGKey(0), 0)
    new_state, m = jax.jit(trainer.iteration)(state)
    floor = probe.action_size * np.log1p(1e-5)
    kl_norm, kl_iter = float(m["kl_normalizer"]), float(m["kl_iteration"])
    if normalize:  # the first update moves the normaliser off (mean 0, std 1)
        assert kl_norm > 10 * floor
    else:
        assert kl_norm == pytest.approx(floor, rel=1e-2)  # float32 rounding
    assert kl_iter > 10 * floor  # the SGD moved the parameters
    # kl_iteration is the KL of the next rollout's own distribution parameters.
    _, _, _, data, _, _ = trainer._rollout(state, jax.random.split(state.key, 3)[1])
    obs = jnp.swapaxes(data.observation, 0, 1)[: cfg.minibatch_envs]
    old = jnp.swapaxes(data.extras["policy_extras"]["distribution_params"], 0, 1)
    dist = trainer.networks.parametric_action_distribution
    new = trainer.networks.policy_network.apply(
        new_state.normalizer, new_state.params.policy, obs
    )
    a, b = dist.create_dist(new), dist.create_dist(old[: cfg.minibatch_envs])
    expected = float(jnp.mean(a.kl_divergence(b)))
    assert kl_iter == pytest.approx(expected, rel=1e-4)
    # policy_mean_abs: the behaviour policy's mean pre-tanh action, whole batch.
    loc = old[..., : probe.action_size]
    assert float(m["policy_mean_abs"]) == pytest.approx(
        float(jnp.mean(jnp.abs(loc))), rel=1e-5
    )
    if not normalize:
        assert float(m["kl_normalizer_feature"]) == -1.0


def test_grad_norm_is_measured_before_the_clip():
    """grad_norm: the global norm of the SGD step's gradient before
    max_grad_norm clips it (the same under any clip), grad_norm_policy/_value its
    parts; grad_clipped: the fraction of steps it clipped."""

    def one_step(max_grad_norm):
        cfg = PPOConfig(
            num_envs=8,
            horizon=8,
            num_minibatches=1,
            update_epochs=1,
            max_grad_norm=max_grad_norm,
        )
        trainer = Trainer(cfg, TargetProbe())
        state = trainer.init(jax.random.PRNGKey(0), 0)
        return jax.jit(trainer.iteration)(state)[1]

    tight, loose = one_step(1e-8), one_step(1e9)
    assert float(tight["grad_norm"]) > 1e-6
    assert float(tight["grad_norm"]) == pytest.approx(float(loose["grad_norm"]))
    assert (float(tight["grad_clipped"]), float(loose["grad_clipped"])) == (1.0, 0.0)
    # the actor's and the critic's parts, each non-zero, make up the whole
    parts = np.array([float(tight[f"grad_norm_{n}"]) for n in ("policy", "value")])
    assert parts.min() > 0
    assert np.hypot(*parts) == pytest.approx(float(tight["grad_norm"]), rel=1e-5)


def test_feature_attribution_names_the_one_feature_whose_statistics_moved():
    """kl_normalizer_feature: the index of the observation feature whose statistics
    update alone moves the policy most; with one feature moved it is that one, and
    its KL is kl_normalizer's (the minibatch here is within FEATURE_KL_SAMPLES)."""
    cfg = PPOConfig(
        num_envs=8, horizon=8, num_minibatches=2, policy_last_layer_scale=1.0
    )
    probe = TargetProbe()
    trainer = Trainer(cfg, probe)
    state = trainer.init(jax.random.PRNGKey(0), 0)
    _, _, _, data, _, _ = trainer._rollout(state, jax.random.PRNGKey(1))
    data, _ = trainer._update_batch(state, data)  # [N, T]
    floor = probe.action_size * np.log1p(1e-5)
    for j in range(probe.observation_size):
        moved = state.normalizer.replace(
            mean=state.normalizer.mean.at[j].add(0.5),
            std=state.normalizer.std.at[j].multiply(0.5),
        )
        out = trainer._policy_shift(state, data, state.params, moved)
        assert int(out["kl_normalizer_feature"]) == j
        assert float(out["kl_normalizer_feature_kl"]) > 10 * floor
        assert float(out["kl_normalizer_feature_kl"]) == pytest.approx(
            float(out["kl_normalizer"]), rel=1e-5
        )
    # Nothing moved: every feature's KL is the floor.
    out = trainer._policy_shift(state, data, state.params, state.normalizer)
    assert float(out["kl_normalizer_feature_kl"]) == pytest.approx(floor, rel=1e-2)


@pytest.mark.parametrize("until", [0, 2])
def test_obs_norm_iterations_fixes_the_statistics_after_that_many(until):
    cfg = PPOConfig(num_envs=8, horizon=8, num_minibatches=2)
    probe = TargetProbe()

    def normalizers(**kw):
        trainer = Trainer(dataclasses.replace(cfg, **kw), probe)
        state = trainer.init(jax.random.PRNGKey(0), 0)
        step = jax.jit(trainer.iteration)
        out = []
        for _ in range(4):
            state, _ = step(state)
            out.append(state.normalizer)
        return out

    free, fixed = normalizers(), normalizers(obs_norm_iterations=until)
    first = Trainer(cfg, probe).init(jax.random.PRNGKey(0), 0).normalizer
    # Up to `until` updates both runs are the same program; after it, the statistics
    # stay where the `until`-th update left them while the free run's go on moving.
    settled = fixed[until - 1] if until else first
    for i in range(4):
        ref = free[i] if i < until else settled
        np.testing.assert_array_equal(fixed[i].mean, ref.mean)
        np.testing.assert_array_equal(fixed[i].std, ref.std)
    assert not np.array_equal(free[3].mean, free[2].mean)


def test_kl_stop_skips_the_steps_after_the_threshold():
    cfg = PPOConfig(num_envs=8, horizon=8, num_minibatches=2, update_epochs=3)
    probe = TargetProbe()
    state = Trainer(cfg, probe).init(jax.random.PRNGKey(0), 0)

    def one(**kw):
        # The PPO scalars are run state (PPOHyper): the variant's go in with it.
        new_cfg = dataclasses.replace(cfg, **kw)
        trainer = Trainer(new_cfg, probe)
        hyper = PPOHyper.from_config(new_cfg)
        return jax.jit(trainer.iteration)(state.replace(hyper=hyper))

    free, m_free = one()
    assert "sgd_steps" not in m_free
    # Any policy's KL to itself is ~4e-5 (Brax's +1e-5): a 1e-9 bar stops at once.
    frozen, m_frozen = one(kl_stop=1e-9)
    assert float(m_frozen["sgd_steps"]) == 0.0
    jax.tree_util.tree_map(np.testing.assert_array_equal, frozen.params, state.params)
    # ...while the lr still follows the KLs it sees (~4e-5 < target / 2: x1.5 a step;
    # frozen with the parameters it could only ever grow).
    assert float(frozen.learning_rate) == pytest.approx(
        min(cfg.lr_max, float(state.learning_rate) * 1.5**6), rel=1e-5
    )
    # A bar never reached changes nothing.
    loose, m_loose = one(kl_stop=1e9)
    assert float(m_loose["sgd_steps"]) == 1.0
    # (to float contraction: the selects change XLA's fusion, ~1e-7 relative; an
    # element near 0 moved 2e-9 in one CI run, so atol sits at 1e-7 of weights of
    # ~0.1, far under the iteration's steps, which move each weight array by ~6e-3)
    jax.tree_util.tree_map(
        lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7),
        loose.params,
        free.params,
    )
    # At the mean of the free run's pre-step KLs (the first is the ~4e-5 floor, and
    # they grow): the first steps are taken, then it stops part-way.
    _, m_mid = one(kl_stop=float(m_free["kl"]))
    assert 0.0 < float(m_mid["sgd_steps"]) < 1.0
    assert float(m_mid["kl_iteration"]) < float(m_free["kl_iteration"])


def test_entropy_final_takes_the_bonus_down_a_straight_line():
    """With ``entropy_final`` the loss's entropy bonus is ``entropy_cost`` at the
    first iteration, ``entropy_final`` at the last, between them in between."""
    cfg = PPOConfig(num_envs=8, horizon=8, num_minibatches=2, update_epochs=1,
                    iterations=5, entropy_cost=0.01)  # fmt: skip
    probe = TargetProbe()
    state = Trainer(cfg, probe).init(jax.random.PRNGKey(0), 0)

    def entropy_loss(iteration: int, **kw) -> float:
        new_cfg = dataclasses.replace(cfg, **kw)
        start = state.replace(
            hyper=PPOHyper.from_config(new_cfg), iteration=jnp.int32(iteration)
        )
        _, metrics = jax.jit(Trainer(new_cfg, probe).iteration)(start)
        return float(metrics["loss/entropy"])

    constant = [entropy_loss(i) for i in (0, 2, 4)]
    assert constant[0] == constant[1] == constant[2] != 0.0  # Brax's: no schedule
    first, mid, last = (entropy_loss(i, entropy_final=0.0) for i in (0, 2, 4))
    assert first == constant[0] and last == 0.0
    assert constant[0] < mid < 0.0  # (the loss is minus the bonus times entropy)
    hyper = PPOHyper.from_config(dataclasses.replace(cfg, entropy_final=0.002))
    at = [float(entropy_cost_at(hyper, jnp.int32(i), 5)) for i in (0, 2, 4, 9)]
    assert at == pytest.approx([0.01, 0.006, 0.002, 0.002])


def test_kl_final_moves_the_adaptive_lrs_target_down_a_straight_line():
    """With ``kl_final`` the KL target the lr adapts to is ``kl_target`` at the
    first iteration and ``kl_final`` at the last; ``kl_final == kl_target`` trains
    as no schedule does (to float rounding: another program, other fusions)."""
    cfg = PPOConfig(num_envs=8, horizon=8, num_minibatches=2, update_epochs=1,
                    iterations=5, kl_target=0.008, learning_rate=1e-3)  # fmt: skip
    hyper = PPOHyper.from_config(dataclasses.replace(cfg, kl_final=0.002))
    at = [float(kl_target_at(hyper, jnp.int32(i), 5)) for i in (0, 2, 4, 9)]
    assert at == pytest.approx([0.008, 0.005, 0.002, 0.002])
    assert kl_target_at(PPOHyper.from_config(cfg, kl_target=None), 0, 5) is None
    probe = TargetProbe()
    state = Trainer(cfg, probe).init(jax.random.PRNGKey(0), 0)

    def one(iteration: int, **kw):
        new_cfg = dataclasses.replace(cfg, **kw)
        start = state.replace(
            hyper=PPOHyper.from_config(new_cfg), iteration=jnp.int32(iteration)
        )
        return jax.jit(Trainer(new_cfg, probe).iteration)(start)

    # The first iteration's KLs sit far under 0.008 / 2: the lr grows each step.
    plain_first, plain_last = one(0), one(4)
    assert float(plain_last[0].learning_rate) > 1e-3
    # A target of 1e-9 at the last iteration: the same KLs are far over it.
    tiny_first, tiny_last = one(0, kl_final=1e-9), one(4, kl_final=1e-9)
    assert float(tiny_first[0].learning_rate) == float(plain_first[0].learning_rate)
    assert float(tiny_last[0].learning_rate) < 1e-3
    same = one(4, kl_final=0.008)
    jax.tree_util.tree_map(
        lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7),
        (same[0].params, same[0].learning_rate, same[1]["kl"]),
        (plain_last[0].params, plain_last[0].learning_rate, plain_last[1]["kl"]),
    )


def test_scale_policy_noise_multiplies_brax_tanh_normal_std():
    """The logits' Gaussian under Brax's tanh-normal keeps its mean and has
    ``factor`` times the std, down to Brax's floor; factor 1 is the identity."""
    from brax.training.distribution import NormalTanhDistribution

    dist = NormalTanhDistribution(event_size=3)  # make_ppo_networks' distribution
    raw = jnp.asarray([[-3.0, 0.0, 4.0], [-12.0, 0.5, 1.0]])
    logits = jnp.concatenate([jnp.ones_like(raw) * 0.3, raw], axis=-1)
    before = dist.create_dist(logits)
    for factor in (0.25, 0.5, 1.0, 2.0):
        after = dist.create_dist(scale_policy_noise(logits, factor))
        np.testing.assert_array_equal(after.loc, before.loc)
        want = np.maximum(factor * np.asarray(before.scale), BRAX_MIN_STD + 1e-6)
        np.testing.assert_allclose(after.scale, want, rtol=1e-5)
    # raw -12: a std at the floor already, which no factor under 1 takes lower
    assert float(dist.create_dist(scale_policy_noise(logits, 0.25)).scale[1, 0]) > (
        BRAX_MIN_STD
    )


def test_noise_final_scales_the_std_training_draws_down_a_straight_line():
    """With ``noise_final`` the rollout draws its actions, and the loss reads them,
    with the network's std times a factor from 1 (first iteration) to
    ``noise_final`` (last); the mode and the network are left as they are."""
    cfg = PPOConfig(num_envs=8, horizon=8, num_minibatches=2, update_epochs=1,
                    iterations=5, noise_final=0.25)  # fmt: skip
    hyper = PPOHyper.from_config(cfg)
    at = [float(noise_scale_at(hyper, jnp.int32(i), 5)) for i in (0, 2, 4, 9)]
    assert at == pytest.approx([1.0, 0.625, 0.25, 0.25])
    plain_cfg = dataclasses.replace(cfg, noise_final=None)
    assert noise_scale_at(PPOHyper.from_config(plain_cfg), 0, 5) is None
    probe = TargetProbe()
    scaled, plain = Trainer(cfg, probe), Trainer(plain_cfg, probe)
    last = scaled.init(jax.random.PRNGKey(0), 0).replace(iteration=jnp.int32(4))
    obs = last.env_state.obs
    # the schedule is the run's (its state's scalars, as a sweep traces them)
    last_plain = last.replace(hyper=PPOHyper.from_config(plain_cfg))
    net = plain.policy_logits(last_plain, obs)
    dist = scaled.networks.parametric_action_distribution
    std = dist.create_dist(scaled.policy_logits(last, obs)).scale
    np.testing.assert_allclose(std, 0.25 * dist.create_dist(net).scale, rtol=1e-5)
    action, extras = scaled.policy(last, deterministic=False)(obs, jax.random.key(1))
    np.testing.assert_array_equal(
        extras["distribution_params"], scaled.policy_logits(last, obs)
    )
    mode, _ = scaled.policy(last)(obs, jax.random.key(1))
    np.testing.assert_array_equal(mode, jnp.tanh(net[:, : probe.action_size]))

    # One iteration from the same state: the loss sees a quarter of the std at the
    # last iteration (its steps move the network's std by under 5% here), and the
    # network's own std at the first.
    def policy_std(trainer, state, iteration):
        start = state.replace(iteration=jnp.int32(iteration))
        return float(jax.jit(trainer.iteration)(start)[1]["policy_std"])

    first = policy_std(plain, last_plain, 0)
    assert policy_std(scaled, last, 0) == pytest.approx(first, rel=1e-4)
    assert policy_std(scaled, last, 4) == pytest.approx(
        0.25 * policy_std(plain, last_plain, 4), rel=0.05
    )


def test_policy_average_is_the_moving_average_and_leaves_training_alone():
    """With ``policy_average`` d the run state carries a = d a + (1 - d) p after
    each iteration, a starting at the initial weights; the parameters, optimiser
    and metrics are those of the same run without it, bit for bit."""
    cfg = PPOConfig(num_envs=8, horizon=8, num_minibatches=2, update_epochs=1,
                    iterations=3, policy_average=None)  # fmt: skip
    probe, key = TargetProbe(), jax.random.PRNGKey(4)
    plain = Trainer(cfg, probe)
    kept = Trainer(dataclasses.replace(cfg, policy_average=0.75), probe)
    s_plain, s_kept = plain.init(key, 0), kept.init(key, 0)
    assert s_plain.average_policy is None
    with pytest.raises(ValueError, match="kept no average"):
        Trainer.with_average_policy(s_plain)
    expected = s_kept.params.policy
    for _ in range(3):
        s_plain, m_plain = jax.jit(plain.iteration)(s_plain)
        s_kept, m_kept = jax.jit(kept.iteration)(s_kept)
        expected = jax.tree.map(
            lambda a, p: 0.75 * a + 0.25 * p, expected, s_kept.params.policy
        )
        for a, b in zip(jax.tree.leaves(s_plain.params), jax.tree.leaves(s_kept.params),
                        strict=True):  # fmt: skip
            np.testing.assert_array_equal(a, b)
        for name in m_plain:
            np.testing.assert_array_equal(m_plain[name], m_kept[name])
        kept_average = jax.tree.leaves(s_kept.average_policy)
        for a, b in zip(jax.tree.leaves(expected), kept_average, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    last = jax.tree.leaves(s_kept.params.policy)
    average = jax.tree.leaves(s_kept.average_policy)
    assert any(not np.allclose(a, b) for a, b in zip(last, average, strict=True))
    swapped = Trainer.with_average_policy(s_kept)
    for a, b in zip(jax.tree.leaves(swapped.params.policy), average, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.fixture(scope="module")
def probe_sweep():
    """Four runs in one program: (seed, formulation) (0, 0), (1, 0), (0, 1), (0, 0)."""
    final, metrics = train_probe(PROBE_CFG, (0, 1, 0, 0), (0, 0, 1, 0))
    return final, jax.device_get(metrics)


def test_ppo_learns_probe_to_near_optimum(probe_sweep):
    final, metrics = probe_sweep
    assert_learned_the_probe(metrics["reward/total"])
    # The deterministic policies solve their own formulation: a = +x or a = -x.
    trainer = Trainer(PROBE_CFG, TargetProbe())
    x = jnp.array([[0.5, -0.3, 0.0], [-0.6, 0.2, 0.0]])
    for run, sign in ((0, 1.0), (2, -1.0)):
        state = jax.tree_util.tree_map(lambda a, r=run: a[r], final)
        action, _ = trainer.policy(state)(x, jax.random.PRNGKey(0))
        np.testing.assert_allclose(
            np.asarray(action), sign * np.asarray(x[:, :2]), atol=0.2
        )


def test_seeds_differ_and_same_seed_repeats(probe_sweep):
    final, metrics = probe_sweep
    params = [np.asarray(a) for a in jax.tree_util.tree_leaves(final.params)]
    assert any(not np.allclose(a[0], a[1]) for a in params)  # seed 0 vs seed 1
    assert any(not np.allclose(a[0], a[2]) for a in params)  # formulation 0 vs 1
    for a in params:  # the same (seed, formulation) twice in one program: identical
        np.testing.assert_array_equal(a[0], a[3])
    np.testing.assert_array_equal(
        metrics["reward/total"][0], metrics["reward/total"][3]
    )


def test_chunks_equal_one_scan():
    cfg = dataclasses.replace(PROBE_CFG, iterations=4, num_envs=8, num_minibatches=2)
    trainer = Trainer(cfg, TargetProbe())
    keys = jnp.stack([jax.random.PRNGKey(3)])
    s = trainer.init_runs(keys, jnp.array([0]))
    a, _ = trainer.run_chunk(s, 4)
    b, _ = trainer.run_chunk(trainer.run_chunk(s, 1)[0], 3)
    for x, y in zip(
        jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True
    ):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-6)
