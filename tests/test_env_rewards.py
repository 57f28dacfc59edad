"""The reward formulations as pure functions (env-level checks: test_env_racing.py)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fars_jax.env import REWARDS, RewardWeights
from fars_jax.env.racing import EnvConfig
from fars_jax.env.rewards import (
    REWARD_TERMS,
    StepGeometry,
    reward_index,
    reward_terms,
    shaping,
    vd_value,
)
from fars_jax.fuzzy import vd_reward

DT = 0.01


def test_reward_index():
    assert [reward_index(r) for r in REWARDS] == [0, 1, 2]
    assert reward_index(2) == 2
    traced = jax.jit(lambda i: reward_index(i) + 0)(jnp.int32(1))
    assert int(traced) == 1
    with pytest.raises(ValueError, match=r"nonfuzzy.*mamdani.*sugeno"):
        reward_index("pfbrs")
    with pytest.raises(ValueError, match="out of range"):
        reward_index(-1)


def test_shaping_form_and_telescoping():
    w = RewardWeights()
    assert float(shaping(jnp.float32(-1.0), jnp.float32(-2.0), 0.9)) == pytest.approx(
        1.1
    )
    # gamma = 1 (default): the shaping sums to Phi(end) - Phi(start) along any path
    d = jnp.array([2.0, 1.7, 1.9, 1.2, 0.4])
    phi = -w.dist * d
    total = jnp.sum(jax.vmap(shaping, (0, 0, None))(phi[1:], phi[:-1], w.gamma))
    np.testing.assert_allclose(total, phi[-1] - phi[0], rtol=1e-6)


@pytest.mark.parametrize("idx", [0, 1, 2])
def test_vd_value_static_matches_switch(idx):
    d = jnp.linspace(0.0, 6.0, 7)
    v = jnp.linspace(0.0, 8.0, 7)
    static = vd_value(idx, d, v)
    traced = jax.jit(vd_value)(jnp.int32(idx), d, v)
    np.testing.assert_allclose(static, traced, atol=1e-7)
    if idx == 0:
        np.testing.assert_array_equal(static, 0.0)
    else:
        np.testing.assert_allclose(
            static, vd_reward(d, v, method=REWARDS[idx]), rtol=1e-6
        )


def _geometry(**kw):
    base = dict(
        passed=jnp.bool_(False),
        terminated=jnp.bool_(False),
        hovering=jnp.bool_(False),
        dist=jnp.float32(1.0),
        dist_prev=jnp.float32(1.2),
        off_axis=jnp.float32(0.3),
        off_axis_prev=jnp.float32(0.4),
        vd=jnp.float32(0.6),
        vd_prev=jnp.float32(0.5),
        goal_dist=jnp.float32(3.0),
    )
    base.update({k: jnp.asarray(v) for k, v in kw.items()})
    return StepGeometry(**base)


@pytest.mark.parametrize("idx", [0, 1, 2])
def test_reward_terms_each_way_of_paying_vd(idx):
    geo = _geometry()
    per_step = RewardWeights(vd=5.0, vd_progress=0.0)
    for mode, w in [
        ("per_step", per_step),
        ("potential", per_step.for_vd_mode("potential")),
        ("progress", RewardWeights(vd=0.0, vd_progress=4.0)),
    ]:
        t = reward_terms(idx, w, geo, DT)
        assert tuple(t) == REWARD_TERMS
        if idx == 0:
            assert float(t["vd"]) == 0.0
            assert float(t["dist"]) == pytest.approx(w.dist * (1.2 - 1.0), rel=1e-5)
            continue
        assert float(t["dist"]) == 0.0
        expect = {
            "per_step": 5.0 * 0.6 * DT,
            "potential": 5.0 * (0.6 - 0.5),
            "progress": 4.0 * 0.6 * (1.2 - 1.0),
        }[mode]
        assert float(t["vd"]) == pytest.approx(expect, rel=1e-5)
        assert float(t["center"]) == pytest.approx(0.1, rel=1e-5)
        parts = sum(float(t[k]) for k in REWARD_TERMS if k != "total")
        assert float(t["total"]) == pytest.approx(parts, rel=1e-6)
    with pytest.raises(ValueError, match="potential.*per_step"):
        RewardWeights().for_vd_mode("pfbrs")


def test_vd_mode_potential_needs_a_per_step_weight_to_move():
    from fars_jax.env.racing import make_config
    from fars_jax.ppo.config import PPOConfig
    from fars_jax.ppo.run import SweepSpec, check_sweep

    # with the defaults (vd = 0, R paid per metre) the shortcut would change nothing
    spec = SweepSpec("easy", ("mamdani",), (0,), PPOConfig(num_envs=8),
                     {"vd_mode": "potential"})  # fmt: skip
    with pytest.raises(ValueError, match="vd is 0"):
        check_sweep(spec)
    cfg = make_config(vd_mode="potential", vd=5.0, vd_progress=0.0)
    w = cfg.weights.for_vd_mode(cfg.vd_mode)
    assert (w.vd, w.vd_potential, w.vd_progress) == (0.0, 5.0, 0.0)
    # flat weights and drone fields reach the config together with its own fields
    cfg = make_config(decimation=2, gate=12.0, mass=1.0)
    assert (cfg.decimation, cfg.weights.gate, cfg.drone.mass) == (2, 12.0, 1.0)


def test_reward_terms_events_scale_with_weights():
    geo = _geometry(passed=True, terminated=True, hovering=True)
    t = reward_terms(1, RewardWeights(gate=20.0, die=3.0, final=1.0), geo, DT)
    assert float(t["gate"]) == 20.0 and float(t["die"]) == -3.0
    assert float(t["final"]) == pytest.approx(np.exp(-3.0) * DT, rel=1e-5)


def test_reward_terms_vmap_over_formulations_and_weights():
    idx = jnp.arange(3, dtype=jnp.int32)
    weights = jax.tree.map(lambda x: jnp.full((3,), x), RewardWeights())
    weights = weights.replace(
        vd_potential=jnp.array([1.0, 2.0, 4.0]),
        vd=jnp.zeros(3),
        vd_progress=jnp.zeros(3),
    )
    out = jax.jit(jax.vmap(lambda i, w: reward_terms(i, w, _geometry(), DT)))(
        idx, weights
    )
    r_dist, r_vd = np.asarray(out["dist"]), np.asarray(out["vd"])
    assert r_dist[0] == pytest.approx(0.4, rel=1e-5) and np.all(r_dist[1:] == 0)
    assert r_vd[0] == 0.0
    np.testing.assert_allclose(r_vd[1:], [2.0 * 0.1, 4.0 * 0.1], rtol=1e-4)


def test_fuzzy_gradients_are_finite():
    g = jax.grad(lambda d, v: vd_value(1, d, v), (0, 1))(
        jnp.float32(1.2), jnp.float32(2.5)
    )
    assert all(np.isfinite(np.asarray(x)) for x in g)


def test_coefficients_keep_gates_dominant():
    """Design guard (docs/rewards.md). The default pays R per metre of approach
    (vd_progress R (d_prev - d)) and nothing per step, so standing still earns
    nothing; approaching a gate from 2 m at the best R is worth less than passing
    it. The paper's per-step form stays one preset away (paper-literal)."""
    w = RewardWeights()
    cfg = EnvConfig()
    assert cfg.vd_mode == "per_step" and w.vd == 0.0 and w.vd_potential == 0.0
    assert 0 < w.vd_progress * (5 / 6) * 2.0 < w.gate
    assert cfg.miss_ends_episode == 0.0 and cfg.entry_offset > 0
    # A crossing attempt is worth making when it succeeds more than a third of the
    # time (c3 = c1 / 2); at c3 = c1 PPO preferred a safe hover
    # (docs/RESULTS_ARCHIVE_2026-12-13.md).
    assert 0 < w.die < w.gate
    # progress shaping: approaching a gate from 2 m pays a few units, below the bonus
    assert 1.0 <= 2.0 * w.dist < w.gate
    assert w.gamma == 1.0


def test_approach_distance_leads_round_to_the_entry_side():
    from fars_jax.env.racing import approach_distance

    g, n = jnp.array([0.0, 0.0, 1.0]), jnp.array([1.0, 0.0, 0.0])
    racing = jnp.bool_(True)
    front = jnp.array([-2.0, 0.5, 1.0])
    behind = jnp.array([1.0, 0.5, 1.0])
    a = jnp.float32(1.0)
    d_front = float(approach_distance(front, g, n, a, racing))
    assert d_front == pytest.approx(float(jnp.linalg.norm(front - g)), rel=1e-6)
    entry = g - a * n
    d_behind = float(approach_distance(behind, g, n, a, racing))
    assert d_behind == pytest.approx(float(jnp.linalg.norm(behind - entry)) + 1.0)
    # behind the gate the path is longer than the straight line: crossing the plane
    # outside the opening costs the jump; a = 0 is the straight distance either side
    assert d_behind > float(jnp.linalg.norm(behind - g))
    straight = float(approach_distance(behind, g, n, jnp.float32(0.0), racing))
    assert straight == pytest.approx(float(jnp.linalg.norm(behind - g)), rel=1e-6)
    # hovering (the goal as target): no side
    hover = float(approach_distance(behind, g, n, a, jnp.bool_(False)))
    assert hover == pytest.approx(float(jnp.linalg.norm(behind - g)), rel=1e-6)


def _loop_vd_reward(method: str, weights: RewardWeights, d, v) -> float:
    """Sum of the vd term along a path of approach distances ``d`` (m) flown at
    speeds ``v`` (m/s), step by step with the real fuzzy system."""
    d, v = jnp.asarray(d, jnp.float32), jnp.asarray(v, jnp.float32)
    r = vd_reward(d, v, method=method)
    zero = jnp.zeros_like(d[1:])
    geo = StepGeometry(
        passed=zero.astype(bool),
        terminated=zero.astype(bool),
        hovering=zero.astype(bool),
        dist=d[1:],
        dist_prev=d[:-1],
        off_axis=zero,
        off_axis_prev=zero,
        vd=r[1:],
        vd_prev=r[:-1],
        goal_dist=zero,
    )
    idx = REWARDS.index(method)
    terms = jax.vmap(lambda g: reward_terms(idx, weights, g, DT))(geo)
    return float(jnp.sum(terms["vd"]))


@pytest.mark.parametrize("method", ["mamdani", "sugeno"])
def test_progress_payment_is_pumped_by_a_loop_unless_retreat_costs_the_most(method):
    """Approach at 5 m/s, retreat at 1 m/s, between 3.5 m and 2.5 m of the gate, ten
    times: with the symmetric payment (vd_retreat = 0) the loop earns (far + fast
    pays high, far + slow costs low), more than a gate bonus; the default half
    charge (vd_retreat = 0.5) cuts what it earns under a gate bonus; with
    vd_retreat = 1 every metre back costs vd_progress, so it loses."""
    leg_in = np.linspace(3.5, 2.5, 21)  # 1 m at 5 m/s: 20 steps of 5 cm
    leg_out = np.linspace(2.5, 3.5, 101)  # 1 m at 1 m/s: 100 steps of 1 cm
    d = np.concatenate([leg_in] + [np.concatenate([leg_out[1:], leg_in[1:]])] * 9)
    d = np.concatenate([d, leg_out[1:]])
    v = np.where(np.diff(d, prepend=d[0] + 0.05) < 0, 5.0, 1.0)
    assert d[0] == d[-1] == 3.5  # a closed loop: no net progress
    symmetric = _loop_vd_reward(method, RewardWeights(vd_retreat=0.0), d, v)
    assert symmetric > RewardWeights().gate  # the pump pays more than a gate
    assert RewardWeights().vd_retreat == 0.5
    half = _loop_vd_reward(method, RewardWeights(), d, v)
    assert half < RewardWeights().gate < symmetric
    strict = _loop_vd_reward(method, RewardWeights(vd_retreat=1.0), d, v)
    assert strict < 0.0 < half


def test_vd_retreat_one_makes_every_closed_loop_lose():
    """Random paths that end where they started (any speeds): with vd_retreat = 1 the
    progress term never sums above zero; vd_retreat changes nothing on approach."""
    rng = np.random.default_rng(0)
    w = RewardWeights(vd_retreat=1.0)
    for _ in range(20):
        steps = rng.normal(0.0, 0.05, 200)
        d = 2.0 + np.concatenate([[0.0], np.cumsum(steps - steps.mean())])
        d = np.abs(d)
        d[-1] = d[0]
        v = rng.uniform(0.0, 6.0, d.shape)
        assert _loop_vd_reward("mamdani", w, d, v) <= 1e-5
    approach = np.linspace(4.0, 0.2, 50)
    speeds = np.full(50, 3.0)
    assert _loop_vd_reward("sugeno", w, approach, speeds) == pytest.approx(
        _loop_vd_reward("sugeno", RewardWeights(), approach, speeds), rel=1e-6
    )


@pytest.mark.parametrize("method", ["mamdani", "sugeno"])
def test_env_pays_the_monotone_table_by_default_and_the_papers_when_asked(method):
    """EnvConfig.rules picks both systems' rule table: "monotone" by default, the
    paper's with rules="paper" (the paper-literal preset); near and fast is where the
    tables differ (paper: low; monotone: medium)."""
    from fars_jax.env.racing import make_config
    from fars_jax.fuzzy import vd_system

    d, v = jnp.float32(0.2), jnp.float32(4.5)  # near, high speed
    systems = {
        "monotone": getattr(make_config().params(), method),  # the default
        "paper": getattr(make_config(rules="paper").params(), method),
    }
    for rules, system in systems.items():
        np.testing.assert_array_equal(
            system.rules.consequents, vd_system(method, rules).rules.consequents
        )
    r = {k: float(vd_reward(d, v, method, system)) for k, system in systems.items()}
    assert r["monotone"] > r["paper"] + 0.2
    with pytest.raises(ValueError, match="unknown rules 'zigzag'; valid choices"):
        make_config(rules="zigzag")
