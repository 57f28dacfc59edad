"""The FARS velocity-distance reward r_vd: heuristic, continuity, safety."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fars_jax.fuzzy import (
    DISTANCE_SCALE_M,
    SPEED_SCALE_MPS,
    VD_METHODS,
    MamdaniSystem,
    SugenoSystem,
    system_from_spec,
    vd_reward,
    vd_spec,
    vd_system,
)

N = 41
D = np.linspace(0.0, DISTANCE_SCALE_M, N)  # rows
V = np.linspace(0.0, SPEED_SCALE_MPS, N)  # columns


@pytest.fixture(scope="module", params=VD_METHODS)
def surface(request):
    f = jax.jit(lambda d, v: vd_reward(d[:, None], v[None, :], method=request.param))
    return request.param, np.asarray(f(jnp.asarray(D), jnp.asarray(V)))


def test_contract():
    assert VD_METHODS == ("mamdani", "sugeno")
    assert isinstance(vd_system("mamdani"), MamdaniSystem)
    assert isinstance(vd_system("sugeno"), SugenoSystem)
    with pytest.raises(ValueError, match="mamdani"):
        vd_reward(1.0, 1.0, method="tsk")
    with pytest.raises(ValueError, match="choose from"):
        vd_spec("nope")


@pytest.mark.parametrize("method", VD_METHODS)
def test_shapes_broadcast_and_range(method):
    d = jnp.linspace(-1.0, 8.0, 6)[:, None, None]
    v = jnp.linspace(-2.0, 10.0, 4)[None, :, None] * jnp.ones((1, 1, 3))
    r = vd_reward(d, v, method=method)
    assert r.shape == (6, 4, 3)
    assert bool(jnp.all((r >= 0.0) & (r <= 1.0)))
    assert vd_reward(jnp.ones(5), 2.0, method=method).shape == (5,)


def test_heuristic(surface):
    method, r = surface
    far, near = D >= 3.0, D <= 0.5  # fully "far" / fully "near" (memberships = 1)
    fast, slow = V >= 3.9, V <= 0.9  # fully "high" / fully "low" speed
    # Far from the gate, fast beats slow.
    assert r[np.ix_(far, fast)].min() > r[np.ix_(far, slow)].max()
    # Near the gate, slow beats fast.
    assert r[np.ix_(near, slow)].min() > r[np.ix_(near, fast)].max()
    # At low speed, nearer is better than farther: non-increasing in distance,
    # strictly better near than far.
    low = r[:, slow]
    assert np.all(np.diff(low, axis=0) <= 1e-6), method
    assert low[near].min() > low[far].max()


def test_mamdani_continuous_sugeno_plateaus():
    n = 201
    d = jnp.linspace(0.0, DISTANCE_SCALE_M, n)
    v = jnp.linspace(0.0, SPEED_SCALE_MPS, n)
    for method in VD_METHODS:
        r = np.asarray(
            jax.jit(lambda a, b, m=method: vd_reward(a, b, m))(d[:, None], v)
        )
        jump = max(np.abs(np.diff(r, axis=0)).max(), np.abs(np.diff(r, axis=1)).max())
        # A step of 1/200 of each range moves the reward by a small amount.
        assert jump < 0.03, (method, jump)
        if method == "sugeno":
            # Constant rule outputs: where a single rule fires the surface is flat.
            corner = r[: n // 10, : n // 10]
            np.testing.assert_allclose(corner, 5.0 / 6.0, atol=1e-6)


@pytest.mark.parametrize("method", VD_METHODS)
def test_grad_finite_everywhere(method):
    # Breakpoints of every membership function (in metres, m/s), the universe
    # edges, and outside the universe.
    spec = vd_spec(method)
    dpts = {0.0, -1.0, DISTANCE_SCALE_M, 9.0}
    vpts = {0.0, -1.0, SPEED_SCALE_MPS, 12.0}
    for t in spec["inputs"][0]["terms"].values():
        dpts |= {p * DISTANCE_SCALE_M for p in t["params"]}
    for t in spec["inputs"][1]["terms"].values():
        vpts |= {p * SPEED_SCALE_MPS for p in t["params"]}
    dd, vv = np.meshgrid(sorted(dpts), sorted(vpts), indexing="ij")
    f = lambda a, b: vd_reward(a, b, method)  # noqa: E731
    g = jax.jit(jax.vmap(jax.grad(f, (0, 1))))(dd.ravel(), vv.ravel())
    for gi in g:
        assert bool(jnp.all(jnp.isfinite(gi))) and float(jnp.max(jnp.abs(gi))) < 1e6


@pytest.mark.parametrize("method", VD_METHODS)
def test_vmap_over_membership_parameter(method):
    system = vd_system(method)
    shifts = jnp.array([0.0, 0.05, 0.1])

    def reward(shift):
        inp = system.inputs[0]
        inp = inp.replace(params=inp.params.at[1, :3].add(shift))  # move "medium"
        s = system.replace(inputs=(inp, system.inputs[1]))
        return vd_reward(jnp.array([1.5, 2.0]), jnp.array([2.0, 2.0]), method, system=s)

    out = jax.jit(jax.vmap(reward))(shifts)
    assert out.shape == (3, 2)
    np.testing.assert_allclose(out[0], vd_reward(jnp.array([1.5, 2.0]), 2.0, method))
    assert not np.allclose(out[0], out[2])
    with pytest.raises(ValueError, match="needs a"):
        vd_reward(1.0, 1.0, "sugeno", system=vd_system("mamdani"))


def test_sugeno_constants_are_mamdani_centroids():
    m, s = vd_spec("mamdani"), vd_spec("sugeno")
    assert m["inputs"] == s["inputs"] and m["rules"] == s["rules"]
    for name, t in m["output"]["terms"].items():
        a, b, c = t["params"]
        assert s["output"]["terms"][name]["constant"] == pytest.approx((a + b + c) / 3)
    # Where exactly one rule fires fully, both methods give that rule's centroid.
    for method in VD_METHODS:
        assert float(vd_reward(0.0, 0.0, method)) == pytest.approx(5.0 / 6.0, abs=1e-5)
        assert float(vd_reward(0.0, 6.0, method)) == pytest.approx(1.0 / 6.0, abs=1e-5)


def test_spec_builds_same_system():
    for method in VD_METHODS:
        a = vd_reward(jnp.array([0.7, 2.2]), jnp.array([1.3, 4.4]), method)
        b = vd_reward(
            jnp.array([0.7, 2.2]),
            jnp.array([1.3, 4.4]),
            method,
            system=system_from_spec(vd_spec(method)),
        )
        np.testing.assert_array_equal(a, b)
