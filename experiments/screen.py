"""Screen variants and choose one by a rule fixed in advance.

One ``fars-train --sweep`` of the variants (one compiled program), a ``fars-eval`` of
every run, then a ranking of the variants by (the worst seed's final-gate success,
then the mean over seeds), so a GPU job can choose a setting and go on to use it
without a person reading the results in between. Writes, under ``--out``:
``train/`` (the run folder, with ``eval.json``), ``selection.json`` (the ranking, the
chosen variant's full env overrides and its flags) and ``selected_args.txt`` (the
flags that train the choice, for ``experiments.paper`` or ``fars-train``).

    python -m experiments.screen --scenario hard --rewards mamdani,sugeno \\
        --seeds 5,8 --iterations 200 --sweep vd=0,1,5 --sweep vd_progress=0,4 \\
        --env miss_ends_episode=0 --exclude vd=0.0,vd_progress=0.0 --out screens/pay

Any sweepable field can be chosen: the folder's env overrides and a chosen env field or
reward weight are passed on as ``--env FIELD=VALUE``, a PPO scalar as ``--set``, and a
fuzzy field (``rules``, ``mf.*``), which only a sweep can set, as a one-value
``--sweep FIELD=VALUE`` (its runs are then labelled with it).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np


def rank_variants(
    eval_result: dict[str, Any], exclude: Sequence[str] = ()
) -> list[dict[str, Any]]:
    """Variants of an eval.json, best first: by the minimum over its runs (all
    formulations and seeds) of final-gate success, then by the mean.

    Returns dicts: variant_label, sweep (values), min, mean, runs, excluded.
    """
    by_label: dict[str, dict[str, Any]] = {}
    for run in eval_result["runs"]:
        label = run.get("variant_label", "")
        entry = by_label.setdefault(label, {"variant_label": label, "success": []})
        entry["success"].append(run["final_gate_success"])
    out = []
    for label, entry in by_label.items():
        s = np.asarray(entry["success"], float)
        out.append(
            {
                "variant_label": label,
                "min": float(s.min()),
                "mean": float(s.mean()),
                "runs": len(s),
                "excluded": label in exclude,
            }
        )
    out.sort(key=lambda r: (r["excluded"], -r["min"], -r["mean"]))
    return out


def chosen_values(spec: Any, label: str) -> dict[str, Any]:
    """The swept values of the variant labelled ``label`` (``spec``: the folder's
    `SweepSpec`, whose ``variants`` are the sweep's)."""
    from fars_jax.ppo.run import variant_label

    for values in spec.variants:
        if variant_label(values) == label:
            return values
    raise ValueError(f"no variant {label!r} in the sweep")


def is_fuzzy_field(name: str) -> bool:
    """A field only ``--sweep`` can set (a rule table, a membership parameter)."""
    return name == "rules" or name.startswith("mf.")


def flag_for(name: str) -> str:
    """The option that sets a swept field outside a sweep: ``--set`` for a PPO
    scalar, ``--sweep`` (one value) for a fuzzy field, ``--env`` for the rest."""
    from fars_jax.ppo.config import HYPER_FIELDS

    if name in HYPER_FIELDS:
        return "--set"
    return "--sweep" if is_fuzzy_field(name) else "--env"


def choice_flags(env_overrides: dict[str, Any], values: dict[str, Any]) -> list[str]:
    """The command-line flags that train the chosen variant: the folder's env
    overrides and ``values`` (the swept ones), each with the flag that sets it."""
    flags = [f"--env {k}={v}" for k, v in env_overrides.items() if k not in values]
    return flags + [f"{flag_for(k)} {k}={v}" for k, v in values.items()]


def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(
        prog="python -m experiments.screen", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument(
        "--exclude",
        action="append",
        default=[],
        metavar="LABEL",
        help="a variant label (as in eval.json) that is trained and ranked but never "
        "chosen, e.g. a control; repeatable",
    )
    args, train_args = p.parse_known_args(argv)
    from fars_jax.options import TRACK_FIELD

    pairs = zip(train_args, train_args[1:], strict=False)
    swept = [value for flag, value in pairs if flag == "--sweep"]
    if any(item.partition("=")[0].strip() == TRACK_FIELD for item in swept):
        p.error(
            "--sweep scenario: a screen chooses settings for one scenario (give "
            "--scenario); the scenario is not a setting to choose"
        )
    from fars_jax.ppo.checkpoint import read_json
    from fars_jax.ppo.cli import eval_main, train_main
    from fars_jax.ppo.run import SweepSpec

    run_dir = args.out / "train"
    if not (run_dir / "timings.json").exists() or not json.loads(
        (run_dir / "timings.json").read_text()
    ).get("finished"):
        resume = ["--resume"] if (run_dir / "config.json").exists() else train_args
        train_main(["--out", str(run_dir), "--no-progress", *resume])
    if not (run_dir / "eval.json").exists():
        eval_main([str(run_dir), "--episodes", str(args.episodes)])
    spec = SweepSpec.from_dict(read_json(run_dir / "config.json"))
    result = json.loads((run_dir / "eval.json").read_text())
    ranking = rank_variants(result, args.exclude)
    best = next(r for r in ranking if not r["excluded"])
    values = chosen_values(spec, best["variant_label"])
    env = {
        **spec.env_overrides,
        **{k: v for k, v in values.items() if flag_for(k) == "--env"},
    }
    flags = " ".join(choice_flags(spec.env_overrides, values))
    selection = {
        "ranking": ranking,
        "chosen": best["variant_label"],
        "env": env,
        "flags": flags,
    }
    (args.out / "selection.json").write_text(json.dumps(selection, indent=2) + "\n")
    (args.out / "selected_args.txt").write_text(flags + "\n")
    for r in ranking:
        mark = "*" if r is best else ("x" if r["excluded"] else " ")
        print(
            f"{mark} {r['variant_label'] or '(none)':<40} min {r['min']:6.1%} "
            f"mean {r['mean']:6.1%} ({r['runs']} runs)"
        )
    print(f"chosen: {best['variant_label']} -> {flags}", file=sys.stderr)


if __name__ == "__main__":
    main()
