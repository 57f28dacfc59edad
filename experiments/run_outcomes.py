"""What each run of a study did: its evaluation beside its training curve, and a label.

The table of :mod:`experiments.figures` pools seeds; a mean over seeds of 80% can be
four seeds at 100% and one at 0%. This module keeps the runs apart. For every run of
``eval.json`` it reports the evaluation, the training milestones from
``metrics.jsonl`` and the optimiser's state over the last ``TAIL`` iterations, and
labels the run from its evaluation (:func:`classify`):

- ``races``: the final gate is passed in at least ``RACES_AT`` of the episodes;
- ``parked``: fewer than ``PARKED_GATES`` gates an episode and fewer than
  ``PARKED_COLLISIONS`` collisions: the policy hovers where it starts (on the H200
  sweep: in front of gate 0, where the per-step fuzzy reward pays most);
- ``crashes``: at least ``CRASHES_AT`` of the episodes end in a collision;
- ``partial``: anything else (passes some gates, rarely finishes, rarely crashes).

``python -m experiments.paper`` writes ``RESULTS/runs.md`` and ``RESULTS/runs.json``
with the table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from experiments.figures import convergence_iteration, ordered, seed_curves
from experiments.paper_numbers import FORMULATIONS, SCENARIOS

OUTCOMES: tuple[str, ...] = ("races", "parked", "crashes", "partial")
RACES_AT = 0.5
PARKED_GATES = 0.1
PARKED_COLLISIONS = 0.05
CRASHES_AT = 0.5
MILESTONE = 0.5
"""A run's ``first_gate_iteration`` is the first with ``gates_passed >= MILESTONE``,
its ``half_finish_iteration`` the first with ``success_rate >= MILESTONE``."""
TAIL = 10
"""Iterations at the end of training over which the optimiser's state is summarised."""


def classify(run: Mapping[str, Any]) -> str:
    """The outcome label of one ``eval.json`` run entry (see the module docstring)."""
    if run["final_gate_success"] >= RACES_AT:
        return "races"
    collisions = run.get("collision_rate", 0.0)
    if run["mean_gates_passed"] < PARKED_GATES and collisions < PARKED_COLLISIONS:
        return "parked"
    if collisions >= CRASHES_AT:
        return "crashes"
    return "partial"


def gate_losses(per_gate_success: Sequence[float]) -> list[float | None]:
    """(G,) per-gate success -> (G,) share of the episodes reaching each gate that
    do not pass it: ``1 - s[k] / s[k-1]`` (``s[-1] = 1``); None where no episode
    reaches the gate.

    The per-gate curve falls by what every earlier gate lost; this isolates each
    gate's own loss, so a course's hard gates stand out whatever precedes them.
    """
    losses: list[float | None] = []
    reached = 1.0
    for passed in per_gate_success:
        losses.append(None if reached <= 0 else 1.0 - float(passed) / reached)
        reached = float(passed)
    return losses


def pooled_gate_losses(
    rows: Sequence[Mapping[str, Any]],
) -> dict[tuple[str, str], list[float | None]]:
    """{(scenario, formulation): (G,) gate losses of the runs' pooled episodes}.

    Every run of a study evaluates the same number of episodes, so pooling is the
    seed mean of ``per_gate_success`` taken through :func:`gate_losses`.
    """
    curves: dict[tuple[str, str], list[Sequence[float]]] = {}
    for row in rows:
        curves.setdefault((row["scenario"], row["reward"]), []).append(
            row["per_gate_success"]
        )
    return {
        key: gate_losses(np.mean(np.asarray(c, float), axis=0).tolist())
        for key, c in curves.items()
    }


def _first_at(iterations: np.ndarray, values: np.ndarray, bar: float) -> int | None:
    hit = np.nonzero(np.nan_to_num(values, nan=-np.inf) >= bar)[0]
    return int(iterations[hit[0]]) if hit.size else None


def _finite(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


_REDUCE = {"mean": np.nanmean, "median": np.nanmedian, "max": np.nanmax}


def _tail(values: np.ndarray, how: str) -> float | None:
    """The last ``TAIL`` values reduced by ``how`` (NaNs ignored; None if all NaN)."""
    tail = values[-TAIL:]
    if not np.any(np.isfinite(tail)):
        return None
    return _finite(float(_REDUCE[how](tail)))


def run_rows(
    eval_by_scenario: Mapping[str, Mapping[str, Any]],
    metrics_by_scenario: Mapping[str, Sequence[Mapping[str, Any]]],
) -> list[dict[str, Any]]:
    """One dict per evaluated run, in scenario, formulation, then ``eval.json`` order.

    Keys: ``scenario``, ``reward``, ``seed``, ``outcome`` (:func:`classify`), the
    evaluation's ``final_gate_success``, ``mean_gates_passed``, ``collision_rate``,
    ``mean_lap_time``; from training: ``first_gate_iteration``,
    ``half_finish_iteration``, ``convergence_iteration`` (the table's rule on this
    run's ``gates_passed``), ``per_gate_success`` and its ``gate_losses``, and over
    the last ``TAIL`` iterations ``tail_success_rate`` and ``tail_episode_length``
    (means), ``tail_learning_rate`` (median), ``tail_kl_iteration`` (max) and
    ``tail_policy_std`` (mean). A value the metrics cannot give (no metrics, or a
    key older runs did not log) is None.
    """
    rows = []
    for scenario in ordered([*eval_by_scenario], SCENARIOS):
        runs = eval_by_scenario[scenario].get("runs", [])
        metrics = metrics_by_scenario.get(scenario, [])
        by_run: dict[tuple[str, int], list[Mapping[str, Any]]] = {}
        for row in metrics:
            by_run.setdefault((row["reward"], int(row["seed"])), []).append(row)
        order = ordered((r["reward"] for r in runs), FORMULATIONS)
        for run in sorted(runs, key=lambda r: order.index(r["reward"])):
            mine = by_run.get((run["reward"], int(run["seed"])), [])

            def curve(key: str, mine=mine, reward=run["reward"]) -> np.ndarray:
                # one run's (I,) curve: NaN where null or not logged, the last of
                # rows repeated by a resumed run
                return seed_curves(mine, key, reward)[1].reshape(-1)

            its = seed_curves(mine, "iteration", run["reward"])[0]
            gates = curve("gates_passed")
            success = curve("success_rate")
            converged = None
            if its.size and np.all(np.isfinite(gates)):
                converged = convergence_iteration(its, gates)
            rows.append(
                {
                    "scenario": scenario,
                    "reward": run["reward"],
                    "seed": int(run["seed"]),
                    "outcome": classify(run),
                    "final_gate_success": run["final_gate_success"],
                    "mean_gates_passed": run["mean_gates_passed"],
                    "collision_rate": run.get("collision_rate"),
                    "mean_lap_time": run.get("mean_lap_time"),
                    "per_gate_success": list(run["per_gate_success"]),
                    "gate_losses": gate_losses(run["per_gate_success"]),
                    "first_gate_iteration": _first_at(its, gates, MILESTONE),
                    "half_finish_iteration": _first_at(its, success, MILESTONE),
                    "convergence_iteration": converged,
                    "tail_success_rate": _tail(success, "mean"),
                    "tail_episode_length": _tail(curve("episode_length"), "mean"),
                    "tail_learning_rate": _tail(curve("learning_rate"), "median"),
                    "tail_kl_iteration": _tail(curve("kl_iteration"), "max"),
                    "tail_policy_std": _tail(curve("policy_std"), "mean"),
                }
            )
    return rows


def outcome_counts(
    rows: Sequence[Mapping[str, Any]],
) -> dict[str, dict[str, dict[str, int]]]:
    """{scenario: {formulation: {outcome: runs}}} with every outcome present (0s)."""
    counts: dict[str, dict[str, dict[str, int]]] = {}
    for row in rows:
        per = counts.setdefault(row["scenario"], {}).setdefault(
            row["reward"], dict.fromkeys(OUTCOMES, 0)
        )
        per[row["outcome"]] += 1
    return counts


def _cell(value: Any, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def outcomes_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """Markdown: outcome counts per scenario and formulation, then a line per run."""
    lines = [
        "| Scenario | Formulation | " + " | ".join(OUTCOMES) + " |",
        "|" + "---|" * (2 + len(OUTCOMES)),
    ]
    for scenario, per in outcome_counts(rows).items():
        for reward, counts in per.items():
            cells = [str(counts[o]) for o in OUTCOMES]
            lines.append(f"| {scenario} | {reward} | " + " | ".join(cells) + " |")
    header = [
        "Scenario",
        "Formulation",
        "Seed",
        "Outcome",
        "Final gate %",
        "Gates",
        "Collisions %",
        "Lap s",
        f"Gates >= {MILESTONE} at",
        f"Success >= {MILESTONE} at",
        "Converged at",
        f"Success, last {TAIL}",
        "Episode length",
        "lr (median)",
        "KL iteration (max)",
        "Action std",
    ]
    lines += ["", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        collisions = r["collision_rate"]
        cells = [
            r["scenario"],
            r["reward"],
            str(r["seed"]),
            r["outcome"],
            f"{100 * r['final_gate_success']:.1f}",
            f"{r['mean_gates_passed']:.2f}",
            "-" if collisions is None else f"{100 * collisions:.1f}",
            _cell(r["mean_lap_time"], ".2f"),
            _cell(r["first_gate_iteration"], "d"),
            _cell(r["half_finish_iteration"], "d"),
            _cell(r["convergence_iteration"], "d"),
            _cell(r["tail_success_rate"], ".2f"),
            _cell(r["tail_episode_length"], ".0f"),
            _cell(r["tail_learning_rate"], ".1e"),
            _cell(r["tail_kl_iteration"], ".3g"),
            _cell(r["tail_policy_std"], ".2f"),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", *gate_losses_table(rows)]
    lines.append(
        f"\nOutcome (from the evaluation): races, final gate >= {RACES_AT:.0%}; "
        f"parked, < {PARKED_GATES} gates and < {PARKED_COLLISIONS:.0%} collisions; "
        f"crashes, collisions >= {CRASHES_AT:.0%}; partial, anything else. "
        "Milestones: first training iteration at which the stochastic policy's "
        f"gates_passed / success_rate reach {MILESTONE}; converged at: the table's "
        f"rule on this run's gates_passed. Last {TAIL}: the final {TAIL} training "
        "iterations. Lost at gate k: of the episodes that reach gate k (pooled over "
        "seeds), the share that does not pass it."
    )
    return "\n".join(lines) + "\n"


def gate_losses_table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Markdown lines: per scenario and formulation, % lost at each gate (pooled)."""
    pooled = pooled_gate_losses(rows)
    width = max((len(v) for v in pooled.values()), default=0)
    header = ["Scenario", "Formulation", *(f"lost at {k}" for k in range(width))]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for (scenario, reward), losses in pooled.items():
        cells = [_cell(None if x is None else 100 * x, ".1f") for x in losses]
        cells += [""] * (width - len(cells))
        lines.append(f"| {scenario} | {reward} | " + " | ".join(cells) + " |")
    return lines
