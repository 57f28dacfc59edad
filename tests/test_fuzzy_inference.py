"""Mamdani / Sugeno inference and defuzzification vs scikit-fuzzy and simpful."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import simpful as sf
import skfuzzy as skf
from skfuzzy import control as ctrl

from fars_jax.fuzzy import (
    DEFUZZIFY_METHODS,
    MamdaniSystem,
    defuzz,
    mamdani,
    spec_from_system,
    sugeno,
    system_from_spec,
)

N_SYSTEMS = 6


def _tri_terms(rng, names):
    """Grid-aligned triangles (multiples of 0.01) covering [0, 1]."""
    peaks = np.round(np.sort(rng.uniform(0.0, 1.0, len(names))), 2)
    peaks[0], peaks[-1] = 0.0, 1.0
    terms = {}
    for i, n in enumerate(names):
        a = peaks[i - 1] if i > 0 else 0.0
        c = peaks[i + 1] if i + 1 < len(names) else 1.0
        # Random overlap so that some points fire no rule at all.
        a = max(0.0, round(a - rng.uniform(0, 0.1), 2))
        terms[n] = {"mf": "trimf", "params": [float(a), float(peaks[i]), float(c)]}
    return terms


def _random_spec(seed, n_rules=None, weights=False):
    rng = np.random.default_rng(seed)
    names_a = ["a0", "a1", "a2"][: rng.integers(2, 4)]
    names_b = ["b0", "b1", "b2"][: rng.integers(2, 4)]
    out_names = ["o0", "o1", "o2"]
    combos = list(itertools.product(names_a, names_b))
    k = n_rules or int(rng.integers(2, len(combos) + 1))
    chosen = [combos[i] for i in rng.choice(len(combos), k, replace=False)]
    rules = [
        {
            "if": {"x": a, "y": b},
            "then": str(rng.choice(out_names)),
            "weight": float(np.round(rng.uniform(0.2, 1.0), 2)) if weights else 1.0,
        }
        for a, b in chosen
    ]
    # Output triangles whose edges span at least 0.05 inside the universe: a
    # vertical edge between two samples is ill-posed for any sampled method.
    out_terms = {}
    for n in out_names:
        b = round(float(rng.uniform(0.0, 1.0)), 2)
        a = round(max(0.0, b - float(rng.uniform(0.05, 0.6))), 2)
        c = round(min(1.0, b + float(rng.uniform(0.05, 0.6))), 2)
        a = 0.0 if b < 0.05 else min(a, round(b - 0.05, 2))
        c = 1.0 if b > 0.95 else max(c, round(b + 0.05, 2))
        out_terms[n] = {"mf": "trimf", "params": [a, b, c]}
    return {
        "inputs": [
            {
                "name": "x",
                "scale": 1.0,
                "universe": [0.0, 1.0],
                "terms": _tri_terms(rng, names_a),
            },
            {
                "name": "y",
                "scale": 1.0,
                "universe": [0.0, 1.0],
                "terms": _tri_terms(rng, names_b),
            },
        ],
        "output": {"universe": [0.0, 1.0], "resolution": 101, "terms": out_terms},
        "rules": rules,
        "and": "min",
        "implication": "min",
        "aggregation": "max",
        "defuzzify": "centroid",
    }


def _skfuzzy_mamdani(spec, points, method="centroid"):
    grid = np.linspace(0.0, 1.0, 101)
    x, y = ctrl.Antecedent(grid, "x"), ctrl.Antecedent(grid, "y")
    z = ctrl.Consequent(grid, "z", defuzzify_method=method)
    for var, s in ((x, spec["inputs"][0]), (y, spec["inputs"][1])):
        for n, t in s["terms"].items():
            var[n] = skf.trimf(grid, t["params"])
    for n, t in spec["output"]["terms"].items():
        z[n] = skf.trimf(grid, t["params"])
    rules = []
    for r in spec["rules"]:
        then = z[r["then"]] if r["weight"] == 1.0 else z[r["then"]] % r["weight"]
        rules.append(ctrl.Rule(x[r["if"]["x"]] & y[r["if"]["y"]], then))
    sim = ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))
    out = []
    for px, py in points:
        sim.input["x"], sim.input["y"] = px, py
        try:
            sim.compute()
            out.append(sim.output["z"])
        except (ValueError, KeyError, AssertionError):  # no rule fired
            out.append(np.nan)
    return np.array(out)


@pytest.mark.parametrize("seed", range(N_SYSTEMS))
def test_mamdani_centroid_vs_skfuzzy(seed):
    spec = _random_spec(seed, weights=seed % 2 == 1)
    pts = np.random.default_rng(100 + seed).uniform(0, 1, (12, 2)).round(3)
    ref = _skfuzzy_mamdani(spec, pts)
    system = system_from_spec(spec)
    ours = np.asarray(mamdani(system, jnp.asarray(pts[:, 0]), jnp.asarray(pts[:, 1])))
    fired = np.isfinite(ref)
    assert fired.sum() >= 3
    # The contract is 1e-3; inserting the cut crossing points (as skfuzzy does)
    # makes the two agree to float32 rounding.
    np.testing.assert_allclose(ours[fired], ref[fired], atol=1e-5)
    # Where skfuzzy found no firing rule, we return the documented default.
    np.testing.assert_array_equal(ours[~fired & (ours != 0.0)], [])


@pytest.mark.parametrize("seed", range(2))
def test_mamdani_bisector_vs_skfuzzy(seed):
    spec = _random_spec(seed)
    spec["defuzzify"] = "bisector"
    pts = np.random.default_rng(300 + seed).uniform(0, 1, (8, 2)).round(3)
    ref = _skfuzzy_mamdani(spec, pts, "bisector")
    ours = np.asarray(jax.jit(mamdani)(system_from_spec(spec), pts[:, 0], pts[:, 1]))
    fired = np.isfinite(ref)
    # Mostly equal to 1e-6; skfuzzy's bisector sometimes snaps to a sample
    # (its running area skips zero-area segments), e.g. 0.41 where the exact
    # split of the same curve is 0.4085: hence the looser bound.
    np.testing.assert_allclose(ours[fired], ref[fired], atol=2e-3)
    assert np.median(np.abs(ours[fired] - ref[fired])) < 1e-5


def _simpful_sugeno(spec, points, weights=None):
    fs = sf.FuzzySystem(show_banner=False, verbose=False)
    for s in spec["inputs"]:
        sets = [
            sf.FuzzySet(function=sf.Triangular_MF(*t["params"]), term=n)
            for n, t in s["terms"].items()
        ]
        fs.add_linguistic_variable(
            s["name"], sf.LinguisticVariable(sets, universe_of_discourse=[0, 1])
        )
    for n, t in spec["output"]["terms"].items():
        fs.set_crisp_output_value(n, t["constant"])
    rules = []
    for i, r in enumerate(spec["rules"]):
        w = "" if weights is None else f" WEIGHT {weights[i]}"
        cond = f"(x IS {r['if']['x']}) AND (y IS {r['if']['y']})"
        rules.append(f"IF {cond} THEN (z IS {r['then']}){w}")
    fs.add_rules(rules)
    out = []
    for px, py in points:
        fs.set_variable("x", px)
        fs.set_variable("y", py)
        out.append(fs.Sugeno_inference(["z"], ignore_warnings=True)["z"])
    return np.array(out)


def _sugeno_spec(seed):
    spec = _random_spec(seed)
    rng = np.random.default_rng(seed + 50)
    spec["output"] = {
        "terms": {
            n: {"constant": round(float(rng.uniform(-1, 2)), 3)}
            for n in ("o0", "o1", "o2")
        }
    }
    return spec


@pytest.mark.parametrize("seed", range(N_SYSTEMS))
def test_sugeno_zero_order_vs_simpful_x64(seed):
    spec = _sugeno_spec(seed)
    pts = np.random.default_rng(200 + seed).uniform(0, 1, (12, 2))
    ref = _simpful_sugeno(spec, pts)
    with jax.enable_x64(True):
        system = system_from_spec(spec)
        ours = np.asarray(
            sugeno(system, jnp.asarray(pts[:, 0]), jnp.asarray(pts[:, 1]))
        )
        assert ours.dtype == np.float64
    # simpful also returns 0.0 when nothing fires, like our default.
    np.testing.assert_allclose(ours, ref, atol=1e-9, rtol=0)


def test_rule_weights_scale_firing_strength():
    spec = _sugeno_spec(3)
    w = [0.5, 0.25, 1.0, 0.8, 0.3, 0.6, 0.9, 0.7, 0.4][: len(spec["rules"])]
    pts = np.array([[0.3, 0.6], [0.55, 0.45], [0.8, 0.2]])
    with jax.enable_x64(True):
        plain = system_from_spec(spec)
        for r, wi in zip(spec["rules"], w, strict=True):
            r["weight"] = wi
        system = system_from_spec(spec)
        ours = np.asarray(
            sugeno(system, jnp.asarray(pts[:, 0]), jnp.asarray(pts[:, 1]))
        )
        # MATLAB semantics by hand: sum(w a z) / sum(w a).
        from fars_jax.fuzzy.sugeno import rule_outputs
        from fars_jax.fuzzy.system import firing_strengths, normalized_inputs

        u = normalized_inputs(plain.inputs, [pts[:, 0], pts[:, 1]])
        alpha = np.asarray(firing_strengths(plain.inputs, plain.rules, u))
        z = np.asarray(rule_outputs(plain, u))
    wa = alpha * np.asarray(w)
    np.testing.assert_allclose(ours, (wa * z).sum(-1) / wa.sum(-1), atol=1e-12)
    # simpful weights the numerator only: sum(w a z) / sum(a). Documented difference.
    np.testing.assert_allclose(
        _simpful_sugeno(spec, pts, w), (wa * z).sum(-1) / alpha.sum(-1), atol=1e-9
    )


def test_first_order_sugeno_by_hand():
    spec = _sugeno_spec(1)
    spec["output"]["terms"]["o0"] = {"linear": [2.0, -1.0, 0.5]}
    with jax.enable_x64(True):
        system = system_from_spec(spec)
        from fars_jax.fuzzy.system import firing_strengths, normalized_inputs

        pts = np.array([[0.2, 0.7], [0.6, 0.1]])
        u = np.asarray(normalized_inputs(system.inputs, [pts[:, 0], pts[:, 1]]))
        w = np.asarray(firing_strengths(system.inputs, system.rules, u))
        ours = np.asarray(sugeno(system, pts[:, 0], pts[:, 1]))
    const = {n: t.get("constant") for n, t in spec["output"]["terms"].items()}
    z = np.array(
        [
            [
                2.0 * p[0] - 1.0 * p[1] + 0.5 if r["then"] == "o0" else const[r["then"]]
                for r in spec["rules"]
            ]
            for p in u
        ]
    )
    ref = np.where(w.sum(-1) > 0, (w * z).sum(-1) / np.maximum(w.sum(-1), 1e-300), 0.0)
    np.testing.assert_allclose(ours, ref, atol=1e-12)


CURVES = [
    lambda x: skf.trimf(x, [0.1, 0.3, 0.8]),
    lambda x: skf.trapmf(x, [0.0, 0.2, 0.5, 0.9]),
    lambda x: np.fmax(
        skf.trimf(x, [0.0, 0.2, 0.4]) * 0.6, skf.trimf(x, [0.3, 0.7, 1.0])
    ),
    lambda x: np.fmin(skf.trapmf(x, [0.2, 0.4, 0.6, 1.0]), 0.7),  # flat top: ties
    lambda x: skf.gaussmf(x, 0.37, 0.11),
]


@pytest.mark.parametrize("method", DEFUZZIFY_METHODS)
@pytest.mark.parametrize("curve", range(len(CURVES)))
def test_defuzz_vs_skfuzzy(method, curve):
    x = np.linspace(0.0, 1.0, 101)
    mu = CURVES[curve](x)
    ref = skf.defuzz(x, mu, method)
    with jax.enable_x64(True):
        ours = float(defuzz(jnp.asarray(x), jnp.asarray(mu), method))
    assert abs(ours - ref) < 1e-9, (method, curve, ours, ref)
    # float32 too, with a float32-sized tolerance.
    ours32 = float(
        defuzz(jnp.asarray(x, jnp.float32), jnp.asarray(mu, jnp.float32), method)
    )
    assert abs(ours32 - ref) < 1e-5


def test_centroid_beats_plain_average():
    # A clipped shoulder, as Mamdani produces: the piecewise-linear centroid is
    # far closer to the continuous one than sum(x mu) / sum(mu).
    shape = lambda x: np.fmax(  # noqa: E731
        np.fmin(skf.trimf(x, [0.0, 0.0, 0.5]), 0.7),
        np.fmin(skf.trimf(x, [0.0, 0.5, 1.0]), 0.3),
    )
    x = np.linspace(0.0, 1.0, 101)
    fine = np.linspace(0.0, 1.0, 400001)
    exact = skf.centroid(fine, shape(fine))
    with jax.enable_x64(True):
        ours = float(defuzz(jnp.asarray(x), jnp.asarray(shape(x)), "centroid"))
    plain = (x * shape(x)).sum() / shape(x).sum()
    assert abs(ours - exact) < 1e-4
    assert abs(ours - exact) * 10 < abs(plain - exact)


@pytest.mark.parametrize("method", DEFUZZIFY_METHODS)
def test_empty_curve_gives_default_and_zero_grad(method):
    x = jnp.linspace(0.0, 1.0, 11)
    f = lambda mu: defuzz(x, mu, method, default=0.25)  # noqa: E731
    mu = jnp.zeros(11)
    assert float(f(mu)) == 0.25
    g = jax.grad(f)(mu)
    assert bool(jnp.all(jnp.isfinite(g))) and float(jnp.max(jnp.abs(g))) < 1e6


def _no_fire_spec():
    spec = _random_spec(0, n_rules=1)
    spec["inputs"][0]["terms"] = {"a0": {"mf": "trimf", "params": [0.0, 0.1, 0.2]}}
    spec["inputs"][1]["terms"] = {"b0": {"mf": "trimf", "params": [0.0, 0.1, 0.2]}}
    spec["rules"] = [{"if": {"x": "a0", "y": "b0"}, "then": "o0", "weight": 1.0}]
    return spec


@pytest.mark.parametrize("kind", ["mamdani", "sugeno"])
def test_no_rule_fires_default_value_and_grad(kind):
    spec = _no_fire_spec()
    if kind == "sugeno":
        spec["output"] = {"terms": {"o0": {"constant": 0.7}}}
    spec["default"] = 0.0
    system = system_from_spec(spec)
    infer = mamdani if kind == "mamdani" else sugeno
    # One compiled program: value and gradients w.r.t. the inputs and the system.
    vg = jax.jit(
        jax.value_and_grad(lambda s, x, y: infer(s, x, y), (0, 1, 2), allow_int=True)
    )
    value, (gs, gx, gy) = vg(system, 0.9, 0.9)
    assert float(value) == 0.0
    assert float(gx) == 0.0 and float(gy) == 0.0
    # Gradient w.r.t. the system's own parameters: finite.
    for leaf in jax.tree_util.tree_leaves(gs):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert bool(jnp.all(jnp.isfinite(leaf)))


def test_inputs_clipped_to_universe():
    spec = _random_spec(2)
    spec["inputs"][0]["scale"] = 2.0
    system = system_from_spec(spec)
    inside = mamdani(system, jnp.array([2.0, 0.0]), jnp.array([1.0, 0.0]))
    outside = mamdani(system, jnp.array([7.0, -3.0]), jnp.array([5.0, -1.0]))
    np.testing.assert_allclose(inside, outside)


@pytest.mark.parametrize(
    ("implication", "aggregation"),
    [("prod", "sum"), ("min", "probsum"), ("prod", "max")],
)
def test_mamdani_operator_variants_finite_and_in_universe(implication, aggregation):
    spec = _random_spec(4)
    spec["implication"], spec["aggregation"] = implication, aggregation
    system = system_from_spec(spec)
    pts = jnp.linspace(0, 1, 23)
    f = lambda x, y: mamdani(system, x, y)  # noqa: E731
    out, g = jax.jit(jax.vmap(jax.value_and_grad(f, (0, 1))))(pts, pts[::-1])
    assert bool(jnp.all(jnp.isfinite(out))) and bool(jnp.all((out >= 0) & (out <= 1)))
    assert all(bool(jnp.all(jnp.isfinite(gi))) for gi in g)


def test_jit_vmap_over_system_parameters():
    system = system_from_spec(_random_spec(5))
    shifts = jnp.linspace(-0.05, 0.05, 4)

    def shifted(s, d):
        inp = s.inputs[0].replace(params=s.inputs[0].params.at[:, :3].add(d))
        return s.replace(inputs=(inp, *s.inputs[1:]))

    one = lambda d: mamdani(shifted(system, d), 0.4, 0.6)  # noqa: E731
    out, dout = jax.jit(jax.vmap(jax.value_and_grad(one)))(shifts)
    assert out.shape == dout.shape == (4,)
    assert bool(jnp.all(jnp.isfinite(dout)))
    one_jit = jax.jit(one)
    for i, d in enumerate(shifts):
        np.testing.assert_allclose(out[i], one_jit(d), atol=1e-6)
    g = jax.jit(jax.grad(lambda s: mamdani(s, 0.4, 0.6), allow_int=True))(system)
    assert isinstance(g, MamdaniSystem)
    assert all(
        bool(jnp.all(jnp.isfinite(x)))
        for x in jax.tree_util.tree_leaves(g)
        if jnp.issubdtype(x.dtype, jnp.floating)
    )


@pytest.mark.parametrize("kind", ["mamdani", "sugeno"])
def test_spec_round_trip(kind):
    spec = _random_spec(1, weights=True) if kind == "mamdani" else _sugeno_spec(1)
    system = system_from_spec(spec)
    again = spec_from_system(system)
    assert again["rules"] == spec["rules"]
    assert again["inputs"] == spec["inputs"]
    assert again["output"]["terms"] == spec["output"]["terms"]
    np.testing.assert_allclose(
        mamdani(system_from_spec(again), 0.3, 0.4)
        if kind == "mamdani"
        else sugeno(system_from_spec(again), 0.3, 0.4),
        mamdani(system, 0.3, 0.4) if kind == "mamdani" else sugeno(system, 0.3, 0.4),
    )


def test_spec_or_not_and_any():
    spec = _random_spec(0)
    spec["rules"] = [
        {"if": {"x": "not a0"}, "then": "o1", "weight": 1.0},
        {"if": {"x": "a0", "y": "b0"}, "then": "o0", "weight": 1.0, "op": "or"},
    ]
    system = system_from_spec(spec)
    from fars_jax.fuzzy.system import firing_strengths, normalized_inputs

    u = normalized_inputs(system.inputs, [jnp.array(0.05), jnp.array(0.5)])
    w = firing_strengths(system.inputs, system.rules, u)
    mx = system.inputs[0].memberships(u[..., 0])[0]
    my = system.inputs[1].memberships(u[..., 1])[0]
    np.testing.assert_allclose(w, [1 - mx, max(mx, my)], atol=1e-6)
    assert spec_from_system(system)["rules"] == spec["rules"]


def test_spec_errors_name_valid_choices():
    spec = _random_spec(0)
    spec["rules"][0]["then"] = "nope"
    with pytest.raises(ValueError, match="choose from"):
        system_from_spec(spec)
    spec = _random_spec(0)
    spec["aggregation"] = "mean"
    with pytest.raises(ValueError, match="choose from"):
        system_from_spec(spec)
