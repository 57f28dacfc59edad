"""Membership functions and operators vs scikit-fuzzy; gradient safety."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import skfuzzy as skf

from fars_jax.fuzzy import membership as mf
from fars_jax.fuzzy import operators as ops

RNG = np.random.default_rng(0)
N_CASES = 20


def _x32(n=400, lo=-2.0, hi=2.0):
    # Round to float32 first so both implementations see the same inputs.
    x = RNG.uniform(lo, hi, n).astype(np.float32)
    return x, x.astype(np.float64)


def _sorted(k, lo=-1.5, hi=1.5):
    return np.sort(RNG.uniform(lo, hi, k)).astype(np.float32).astype(np.float64)


def _close(ours, ref, atol=1e-6):
    np.testing.assert_allclose(
        np.asarray(ours, dtype=np.float64), ref, atol=atol, rtol=0
    )


@pytest.mark.parametrize("case", range(N_CASES))
def test_vs_skfuzzy(case):
    x32, x = _x32()
    # Include the breakpoints themselves: ties are where implementations differ.
    abcd = _sorted(4)
    x32 = np.concatenate([x32, abcd.astype(np.float32)])
    x = x32.astype(np.float64)
    abc = abcd[:3]
    _close(mf.trimf(x32, abc), skf.trimf(x, abc))
    _close(mf.trapmf(x32, abcd), skf.trapmf(x, abcd))
    a, b, c, d = abcd
    _close(mf.smf(x32, a, b), skf.smf(x, a, b))
    _close(mf.zmf(x32, a, b), skf.zmf(x, a, b))
    _close(mf.pimf(x32, a, b, c, d), skf.pimf(x, a, b, c, d))
    lo = min(x.min(), a) - 1.0
    hi = max(x.max(), d) + 1.0
    _close(mf.left_shoulder(x32, a, b), skf.trapmf(x, [lo, lo, a, b]))
    _close(mf.right_shoulder(x32, c, d), skf.trapmf(x, [c, d, hi, hi]))

    m1, m2 = abcd[1], abcd[2]
    s1, s2 = RNG.uniform(0.1, 1.0, 2)
    _close(mf.gaussmf(x32, m1, s1), skf.gaussmf(x, m1, s1))
    _close(mf.gauss2mf(x32, m1, s1, m2, s2), skf.gauss2mf(x, m1, s1, m2, s2))
    wa, wb = RNG.uniform(0.2, 1.5), RNG.uniform(0.3, 3.0)
    _close(mf.gbellmf(x32, wa, wb, m1), skf.gbellmf(x, wa, wb, m1))
    c1, c2 = RNG.uniform(-8, 8, 2)
    _close(mf.sigmf(x32, m1, c1), skf.sigmf(x, m1, c1))
    _close(mf.dsigmf(x32, m1, c1, m2, c2), skf.dsigmf(x, m1, c1, m2, c2))
    _close(mf.psigmf(x32, m1, c1, m2, c2), skf.psigmf(x, m1, c1, m2, c2))


def test_degenerate_values_match_skfuzzy_where_defined():
    x = np.array([-1.0, 0.0, 0.25, 0.5, 1.0, 2.0])
    for p in ([0.0, 0.0, 1.0], [0.0, 1.0, 1.0], [0.5, 0.5, 0.5]):
        _close(mf.trimf(x, p), skf.trimf(x, p))
    for p in ([0.0, 0.0, 0.5, 1.0], [0.0, 0.5, 1.0, 1.0], [0.5, 0.5, 0.5, 0.5]):
        _close(mf.trapmf(x, p), skf.trapmf(x, p))
    _close(mf.zmf(x, 0.5, 0.5), skf.zmf(x, 0.5, 0.5))


def test_degenerate_conventions():
    x = jnp.array([-1.0, 0.0, 0.5, 1.0])
    np.testing.assert_array_equal(mf.gaussmf(x, 0.5, 0.0), [0, 0, 1, 0])
    np.testing.assert_array_equal(mf.gbellmf(x, 0.0, 2.0, 0.5), [0, 0, 1, 0])
    np.testing.assert_array_equal(mf.smf(x, 0.5, 0.5), [0, 0, 1, 1])
    np.testing.assert_array_equal(mf.left_shoulder(x, 0.5, 0.5), [1, 1, 1, 0])
    np.testing.assert_array_equal(mf.right_shoulder(x, 0.5, 0.5), [0, 0, 1, 1])


def test_params_broadcast_and_vmap():
    x = jnp.linspace(0, 1, 11)
    abc = jnp.array([[0.0, 0.5, 1.0], [0.2, 0.4, 0.6]])  # (2, 3)
    out = mf.trimf(x[:, None], abc)  # (11, 2)
    assert out.shape == (11, 2)
    vm = jax.vmap(lambda p: mf.trimf(x, p))(abc)  # (2, 11)
    np.testing.assert_allclose(vm.T, out)


# (name, params) with breakpoints and degenerate settings.
GRAD_CASES = [
    ("trimf", [0.0, 0.5, 1.0]),
    ("trimf", [0.5, 0.5, 1.0]),
    ("trimf", [0.5, 0.5, 0.5]),
    ("trapmf", [0.0, 0.0, 0.5, 1.0]),
    ("trapmf", [0.5, 0.5, 0.5, 0.5]),
    ("gaussmf", [0.5, 0.0]),
    ("gaussmf", [0.5, 0.2]),
    ("gauss2mf", [0.5, 0.0, 0.5, 0.0]),
    ("gbellmf", [0.2, 0.25, 0.5]),
    ("gbellmf", [0.0, 2.0, 0.5]),
    ("sigmf", [0.5, 0.0]),
    ("dsigmf", [0.2, 5.0, 0.8, 5.0]),
    ("psigmf", [0.2, 5.0, 0.8, -5.0]),
    ("smf", [0.5, 0.5]),
    ("smf", [0.0, 1.0]),
    ("zmf", [0.5, 0.5]),
    ("pimf", [0.0, 0.0, 1.0, 1.0]),
    ("pimf", [0.5, 0.5, 0.5, 0.5]),
    ("left_shoulder", [0.5, 0.5]),
    ("right_shoulder", [0.0, 0.0]),
]


@pytest.mark.parametrize(("name", "params"), GRAD_CASES)
def test_grad_finite_at_breakpoints_and_degenerate(name, params):
    p = jnp.asarray(params, dtype=jnp.float32)
    # Breakpoints, the midpoints used by smf/zmf/pimf, and generic points.
    xs = jnp.concatenate([p, jnp.array([-0.5, 0.0, 0.25, 0.5, 0.75, 1.0, 1.5])])
    f = lambda x, p: mf.evaluate(name, x, p)  # noqa: E731
    # One compiled program per case: values and both gradients.
    vg = jax.jit(jax.vmap(jax.value_and_grad(f, (0, 1)), (0, None)))
    vals, (gx, gp) = vg(xs, p)
    for arr in (vals, gx, gp):
        assert bool(jnp.all(jnp.isfinite(arr))), (name, params, arr)
        assert float(jnp.max(jnp.abs(arr))) < 1e6
    assert bool(jnp.all((vals >= -1.0) & (vals <= 1.0)))


def test_unknown_mf_raises():
    with pytest.raises(ValueError, match="choose from"):
        mf.evaluate("nope", 0.0, [0.0])


def test_operators():
    mu = jnp.array([[0.2, 0.7], [1.0, 0.0], [0.5, 0.5]])
    np.testing.assert_allclose(ops.fuzzy_and(mu, "min"), [0.2, 0.0, 0.5])
    np.testing.assert_allclose(ops.fuzzy_and(mu, "prod"), [0.14, 0.0, 0.25])
    np.testing.assert_allclose(ops.fuzzy_or(mu, "max"), [0.7, 1.0, 0.5])
    np.testing.assert_allclose(ops.fuzzy_or(mu, "probsum"), [0.76, 1.0, 0.75], 1e-6)
    np.testing.assert_allclose(ops.probsum(0.2, 0.7), 0.76, 1e-6)
    np.testing.assert_allclose(ops.fuzzy_not(mu), 1.0 - mu)
    np.testing.assert_allclose(
        ops.weighted(jnp.array([0.5, 1.0]), jnp.array([0.5, 0.2])), [0.25, 0.2]
    )
    with pytest.raises(ValueError, match="choose from"):
        ops.fuzzy_and(mu, "max")
    with pytest.raises(ValueError, match="choose from"):
        ops.fuzzy_or(mu, "min")
