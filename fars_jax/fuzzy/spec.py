"""JSON-able description of a fuzzy system, and conversion to the pytree form.

The shape (also the ``"system"`` field of ``fars-fuzzy surface --format json``)::

    {"inputs": [{"name": "distance", "scale": 5.0, "universe": [0.0, 1.0],
                 "terms": {"near": {"mf": "trapmf", "params": [0, 0, 0.1, 0.3]}, ...}},
                ...],
     "output": {"universe": [0.0, 1.0], "resolution": 101,
                "terms": {"low": {"mf": "trimf", "params": [0, 0, 0.5]}, ...}},
     # Sugeno instead: "output": {"terms": {"low": {"constant": 0.1667}, ...}},
     "rules": [{"if": {"distance": "far", "speed": "high"}, "then": "high",
                "weight": 1.0}, ...],
     "and": "min", "implication": "min", "aggregation": "max",
     "defuzzify": "centroid"}

"mf" is the scikit-fuzzy function name (plus ``left_shoulder``/``right_shoulder``)
and "params" its parameters in scikit-fuzzy's order, on the universe scale.
A first-order Sugeno term is ``{"linear": [c_1, ..., c_n, c_0]}`` (MATLAB order,
on the normalized inputs). Optional keys: a rule's ``"op": "or"``, a
``"not <term>"`` antecedent, an input left out of ``"if"`` (not tested), the
system's ``"or"`` ("max" | "probsum") and ``"default"`` (output when no rule
fires, 0.0).
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import numpy as np

from fars_jax.fuzzy import membership
from fars_jax.fuzzy.defuzzify import DEFUZZIFY_METHODS
from fars_jax.fuzzy.operators import AND_METHODS, OR_METHODS
from fars_jax.fuzzy.system import (
    AGGREGATIONS,
    IMPLICATIONS,
    FuzzySystem,
    MamdaniSystem,
    Rules,
    SugenoSystem,
    Variable,
)

Spec = dict[str, Any]


def _choice(spec: Spec, key: str, valid: tuple[str, ...], default: str) -> str:
    value = spec.get(key, default)
    if value not in valid:
        raise ValueError(f"{key!r} is {value!r}; choose from {valid}")
    return value


def _variable(spec: Spec, scale: float | None = None) -> Variable:
    terms = tuple(spec["terms"])
    if not terms:
        raise ValueError(f"variable {spec.get('name')!r} has no terms")
    mfs, rows = [], []
    for term in terms:
        t = spec["terms"][term]
        n = membership.num_params(t["mf"])
        params = [float(p) for p in t["params"]]
        if len(params) != n:
            raise ValueError(f"{t['mf']} of term {term!r} needs {n} params")
        mfs.append(t["mf"])
        rows.append(params + [0.0] * (membership.MAX_PARAMS - n))
    lo, hi = (float(v) for v in spec.get("universe", (0.0, 1.0)))
    if not hi > lo:
        raise ValueError(f"universe of {spec.get('name')!r} must have lo < hi")
    return Variable(
        params=jnp.asarray(rows, dtype=float),
        scale=jnp.asarray(float(spec.get("scale", 1.0) if scale is None else scale)),
        universe=jnp.asarray([lo, hi]),
        name=str(spec.get("name", "output")),
        terms=terms,
        mfs=tuple(mfs),
    )


def _rules(
    spec: Spec, inputs: tuple[Variable, ...], out_terms: tuple[str, ...]
) -> Rules:
    names = [v.name for v in inputs]
    ante, neg, use_or, cons, weights = [], [], [], [], []
    if not spec["rules"]:
        raise ValueError("a system needs at least one rule")
    for rule in spec["rules"]:
        unknown = set(rule["if"]) - set(names)
        if unknown:
            raise ValueError(
                f"rule tests unknown inputs {sorted(unknown)}; inputs: {names}"
            )
        row, nrow = [], []
        for var in inputs:
            term = rule["if"].get(var.name)
            negate = isinstance(term, str) and term.startswith("not ")
            if negate:
                term = term[4:]
            row.append(-1 if term is None else var.term_index(term))
            nrow.append(negate)
        if rule["then"] not in out_terms:
            raise ValueError(
                f"unknown output term {rule['then']!r}; choose from {out_terms}"
            )
        op = rule.get("op", "and")
        if op not in ("and", "or"):
            raise ValueError(f"rule op {op!r}; choose from ('and', 'or')")
        ante.append(row)
        neg.append(nrow)
        use_or.append(op == "or")
        cons.append(out_terms.index(rule["then"]))
        weights.append(float(rule.get("weight", 1.0)))
    return Rules(
        antecedents=jnp.asarray(ante, dtype=jnp.int32),
        negated=jnp.asarray(neg, dtype=bool),
        use_or=jnp.asarray(use_or, dtype=bool),
        consequents=jnp.asarray(cons, dtype=jnp.int32),
        weights=jnp.asarray(weights, dtype=float),
    )


def is_sugeno(spec: Spec) -> bool:
    """True when the output terms are constants / linear functions."""
    terms = spec["output"]["terms"].values()
    return all("constant" in t or "linear" in t for t in terms)


def system_from_spec(spec: Spec) -> FuzzySystem:
    """Build the pytree form (MamdaniSystem or SugenoSystem) of a spec dict."""
    inputs = tuple(_variable(v) for v in spec["inputs"])
    n = len(inputs)
    and_method = _choice(spec, "and", AND_METHODS, "min")
    or_method = _choice(spec, "or", OR_METHODS, "max")
    default = jnp.asarray(float(spec.get("default", 0.0)))
    out_terms = tuple(spec["output"]["terms"])
    rules = _rules(spec, inputs, out_terms)
    if is_sugeno(spec):
        coef = []
        for term in out_terms:
            t = spec["output"]["terms"][term]
            if "constant" in t:
                coef.append([0.0] * n + [float(t["constant"])])
            else:
                lin = [float(c) for c in t["linear"]]
                if len(lin) != n + 1:
                    raise ValueError(f"linear term {term!r} needs {n + 1} coefficients")
                coef.append(lin)
        return SugenoSystem(
            inputs=inputs,
            rules=rules,
            coefficients=jnp.asarray(coef, dtype=float),
            default=default,
            output_terms=out_terms,
            and_method=and_method,
            or_method=or_method,
        )
    out = spec["output"]
    return MamdaniSystem(
        inputs=inputs,
        output=_variable({**out, "name": out.get("name", "output")}, scale=1.0),
        rules=rules,
        default=default,
        resolution=int(out.get("resolution", 101)),
        and_method=and_method,
        or_method=or_method,
        implication=_choice(spec, "implication", IMPLICATIONS, "min"),
        aggregation=_choice(spec, "aggregation", AGGREGATIONS, "max"),
        defuzzify=_choice(spec, "defuzzify", DEFUZZIFY_METHODS, "centroid"),
    )


def _floats(a: Any) -> list[float]:
    """Shortest decimal that round-trips at the array's own precision (so a
    float32 0.96 is written 0.96, not 0.9599999785)."""
    return [float(str(v)) for v in np.asarray(a).ravel()]


def _terms_spec(var: Variable) -> dict[str, Any]:
    params = np.asarray(var.params)
    return {
        term: {"mf": mf, "params": _floats(params[t, : membership.num_params(mf)])}
        for t, (term, mf) in enumerate(zip(var.terms, var.mfs, strict=True))
    }


def spec_from_system(system: FuzzySystem) -> Spec:
    """Inverse of :func:`system_from_spec` (concrete, not traced, systems)."""
    inputs = [
        {
            "name": v.name,
            "scale": _floats(v.scale)[0],
            "universe": _floats(v.universe),
            "terms": _terms_spec(v),
        }
        for v in system.inputs
    ]
    r = system.rules
    ante, neg = np.asarray(r.antecedents), np.asarray(r.negated)
    if isinstance(system, SugenoSystem):
        out_terms = system.output_terms
        coef = np.asarray(system.coefficients)
        terms = {}
        for k, term in enumerate(out_terms):
            if np.all(coef[k, :-1] == 0):
                terms[term] = {"constant": _floats(coef[k, -1])[0]}
            else:
                terms[term] = {"linear": _floats(coef[k])}
        output: dict[str, Any] = {"terms": terms}
    else:
        out_terms = system.output.terms
        output = {
            "universe": _floats(system.output.universe),
            "resolution": system.resolution,
            "terms": _terms_spec(system.output),
        }
    rules = []
    for i in range(ante.shape[0]):
        cond = {}
        for j, v in enumerate(system.inputs):
            if ante[i, j] >= 0:
                term = v.terms[ante[i, j]]
                cond[v.name] = f"not {term}" if neg[i, j] else term
        rule: dict[str, Any] = {
            "if": cond,
            "then": out_terms[int(r.consequents[i])],
            "weight": _floats(r.weights[i])[0],
        }
        if bool(r.use_or[i]):
            rule["op"] = "or"
        rules.append(rule)
    spec: Spec = {"inputs": inputs, "output": output, "rules": rules}
    spec["and"] = system.and_method
    if isinstance(system, SugenoSystem):
        # MATLAB's sugfis: product implication, sum aggregation, weighted average.
        spec.update(implication="prod", aggregation="sum", defuzzify="wtaver")
    else:
        spec.update(
            implication=system.implication,
            aggregation=system.aggregation,
            defuzzify=system.defuzzify,
        )
    return spec
