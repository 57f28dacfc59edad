"""The paper's figures and results table, as pure functions over the run artifacts.

Inputs are the files ``fars-train`` and ``fars-eval`` write (docs/ARCHITECTURE.md), read
with plain ``json``:

- ``metrics``: the rows of ``DIR/metrics.jsonl`` (one dict per iteration and run), see
  :func:`read_metrics`;
- ``eval``: the parsed ``DIR/eval.json``, see :func:`read_eval`;
- ``traj``: the dict of numpy arrays from ``fars_jax.ppo.evaluate.trajectories``.

Every plotting function returns a :class:`matplotlib.figure.Figure` built without
``pyplot`` (no global state, no GUI backend: PNGs are rendered by Agg), so callers
save it with :func:`save_figure` and tests inspect its artists. Each artist that
carries data has a ``gid`` naming what it is (``mean:<formulation>``,
``band:<formulation>``, ``gate:<i>:<status>``, ...).

Spread over seeds is always the min-max range (not a standard deviation): with five
seeds the range is what the paper's shaded bands and vertical lines show, and it hides
nothing.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from experiments.paper_numbers import FORMULATIONS, SCENARIOS, claim

PALETTE: dict[str, str] = {
    "nonfuzzy": "#4C72B0",  # blue
    "mamdani": "#DD8452",  # orange
    "sugeno": "#8172B3",  # purple
}
"""One colour per formulation, used by every figure."""
VARIANT_COLORS: tuple[str, ...] = (
    "#55A868",  # green
    "#C44E52",  # red
    "#8C8C8C",  # grey
    "#CCB974",  # sand
    "#64B5CD",  # light blue
    "#937860",  # brown
    "#DA8BC3",  # pink
)
"""Further colours, for the groups of a sweep (`formulation [variant]`)."""


def color_of(name: str, names: Sequence[str]) -> str:
    """A formulation's `PALETTE` colour; a sweep's groups (``mamdani [vd=2.0]``) get
    one colour each, in the order of ``names``."""
    if name in PALETTE and all(n in PALETTE for n in names):
        return PALETTE[name]
    others = [n for n in names if "[" in n or n not in PALETTE]
    if name not in others:
        return PALETTE.get(name, "black")
    colors = [*PALETTE.values(), *VARIANT_COLORS]
    return colors[others.index(name) % len(colors)]


GATE_COLORS: dict[str, str] = {
    "passed": "#2CA02C",  # green
    "active": "#FFD000",  # yellow
    "pending": "#D62728",  # red
}
"""Trajectory-plot gate colours: passed, active (next unpassed), the others."""

CURVE_KEYS: tuple[tuple[str, str], ...] = (
    ("reward/gate", "gate-pass reward"),
    ("reward/final", "hover (final-goal) reward"),
    ("reward/total", "total reward"),
)
"""``metrics.jsonl`` keys of the training-curve panels, with their titles."""

CONVERGENCE_TOL = 0.05
"""Relative band around the final value inside which a curve counts as converged."""

CONVERGENCE_HALF_WINDOW = 5
"""Half width (iterations) of the centred moving average applied before the rule."""


# --------------------------------------------------------------------------- reading


def _folder_config(folder: Path) -> dict[str, Any]:
    """A run folder's parsed ``config.json``; empty without a readable one."""
    try:
        return json.loads((folder / "config.json").read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def _variant_groups(config: Mapping[str, Any]) -> dict[tuple[str, int, int], str]:
    """(reward, seed, variant) -> the run's group (``mamdani [vd=2.0]``) for the runs
    of a sweep's ``config`` (empty without runs or without variants)."""
    from fars_jax.ppo.evaluate import run_group

    return {
        (r["reward"], int(r["seed"]), int(r["variant"])): run_group(r)
        for r in config.get("runs", [])
        if "variant" in r
    }


def _jsonl_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a ``metrics.jsonl``; a truncated last line is dropped, a malformed
    line anywhere else raises ``ValueError`` naming it."""
    lines = path.read_text().splitlines()
    rows = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError as err:
            if i == len(lines) - 1:
                break
            raise ValueError(f"{path}:{i + 1}: not JSON ({err})") from err
    return rows


def _run_key(entry: Mapping[str, Any]) -> tuple[Any, int, Any]:
    """(reward, seed, variant) of a config.json run or a metrics row: the run it is."""
    return entry["reward"], int(entry["seed"]), entry.get("variant")


def _with_history(
    config: Mapping[str, Any], rows: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    """``rows`` (of the folder whose ``config`` this is) after the rows of the runs it
    was branched from (``fars-train --from``, config.json's ``branched_from``) up to
    the branch iteration, each relabelled as the branch run it became (a source run
    continued under several new variants feeds each of them); the source's own history
    first. Unchanged when the folder is no branch or its source is gone (curves then
    start at the branch)."""
    branch = config.get("branched_from")
    if not branch:
        return rows
    source = Path(branch["dir"])
    source_config = _folder_config(source)
    if not (source / "metrics.jsonl").exists() or "runs" not in source_config:
        return rows
    source_runs = source_config["runs"]
    by_run: dict[tuple[Any, int, Any], list[dict[str, Any]]] = {}
    before = _with_history(source_config, _jsonl_rows(source / "metrics.jsonl"))
    for row in before:
        if row["iteration"] <= branch["iteration"]:
            by_run.setdefault(_run_key(row), []).append(row)
    history = []
    for run, i in zip(config["runs"], branch["runs"], strict=True):
        for row in by_run.get(_run_key(source_runs[i]), []):
            row = {k: v for k, v in row.items() if k != "variant"}
            row.update(reward=run["reward"], seed=run["seed"])
            if "variant" in run:
                row["variant"] = run["variant"]
            history.append(row)
    history.sort(key=lambda row: row["iteration"])  # stable: run order within one
    return history + rows


def read_metrics(path: str | Path) -> list[dict[str, Any]]:
    """Reads ``metrics.jsonl``: one dict per line, a branch's history first.

    A run killed mid-write can leave a truncated last line; that line is dropped. A
    malformed line anywhere else raises ``ValueError`` naming it. A folder trained
    with ``fars-train --from`` starts with its source's rows up to the branch
    iteration (while the source folder is where config.json's ``branched_from`` says),
    so its curves, milestones and convergence count from iteration 1. In a sweep (rows
    with ``variant``) each row's ``reward`` becomes its group, formulation and variant
    (``mamdani [vd=2.0]``, from the folder's config.json), so every figure and table
    treats each variant as its own formulation.
    """
    config = _folder_config(Path(path).parent)
    rows = _with_history(config, _jsonl_rows(Path(path)))
    groups = _variant_groups(config)
    for row in rows:
        key = (row.get("reward"), int(row.get("seed", -1)), row.get("variant"))
        if row.get("variant") is not None and key in groups:
            row["reward"] = groups[key]
    return rows


def read_eval(path: str | Path) -> dict[str, Any]:
    """Reads ``eval.json``; in a sweep each run's ``reward`` becomes its ``group`` (as
    in `read_metrics`)."""
    result = json.loads(Path(path).read_text())
    for run in result.get("runs", []):
        if "variant" in run and "group" in run:
            run["reward"] = run["group"]
    return result


def _study_runs(folder: Path) -> list[tuple[str, str, str]]:
    """Per run of a scenario sweep's config.json, in stacking order: (scenario, its
    group in the folder, e.g. ``mamdani [scenario=hard,vd=2.0]``, its group within
    the scenario, ``mamdani [vd=2.0]``)."""
    from fars_jax.options import TRACK_FIELD
    from fars_jax.ppo.evaluate import run_group
    from fars_jax.ppo.run import variant_label

    config = json.loads((folder / "config.json").read_text())
    out = []
    for run in config["runs"]:
        swept = dict(run.get("sweep", {}))
        scenario = str(swept.pop(TRACK_FIELD, config["scenario"]))
        rest = variant_label(swept)
        inner = f"{run['reward']} [{rest}]" if rest else str(run["reward"])
        out.append((scenario, run_group(run), inner))
    return out


def _study_groups(folder: Path) -> dict[str, tuple[str, str]]:
    """A scenario sweep's group in the folder -> (its scenario, its group within it)."""
    return {group: (scenario, inner) for scenario, group, inner in _study_runs(folder)}


def read_study_metrics(folder: str | Path) -> dict[str, list[dict[str, Any]]]:
    """A ``--sweep scenario=...`` folder's metrics rows by scenario (`read_study`);
    empty without metrics.jsonl."""
    folder = Path(folder)
    metrics_by: dict[str, list[dict[str, Any]]] = {}
    if (folder / "metrics.jsonl").exists():
        where = _study_groups(folder)
        for row in read_metrics(folder / "metrics.jsonl"):
            scenario, row["reward"] = where[row["reward"]]
            metrics_by.setdefault(scenario, []).append(row)
    return metrics_by


def read_study_eval(
    folder: str | Path, eval_name: str = "eval.json"
) -> dict[str, dict[str, Any]]:
    """A ``--sweep scenario=...`` folder's evaluation ``eval_name`` by scenario
    (`read_study`); empty without that file."""
    folder = Path(folder)
    eval_by: dict[str, dict[str, Any]] = {}
    if (folder / eval_name).exists():
        where = _study_groups(folder)
        result = read_eval(folder / eval_name)
        for i, row in enumerate(result["runs"]):
            scenario, inner = where[row["group"]]
            part = eval_by.setdefault(
                scenario,
                {**result, "scenario": scenario, "runs": [], "formulations": {}},
            )
            part["runs"].append({**row, "reward": inner, "run_index": i})
        for group, summary in result["formulations"].items():
            scenario, inner = where[group]
            eval_by[scenario]["formulations"][inner] = summary
    return eval_by


def read_study(
    folder: str | Path, eval_name: str = "eval.json"
) -> tuple[dict[str, list[dict[str, Any]]], dict[str, dict[str, Any]]]:
    """A ``--sweep scenario=...`` folder as per-scenario folders would read:
    (metrics rows by scenario, eval.json by scenario), each run under its scenario
    with its group named without it (``mamdani [scenario=hard]`` -> ``mamdani``), so
    the figures and tables of a one-program study are those of one folder per
    scenario. Eval rows keep ``run_index``, their index in the folder's stacked runs.
    ``eval_name``: the evaluation file read (``eval_sample.json``: that policy's).
    Missing files give empty mappings."""
    return read_study_metrics(folder), read_study_eval(folder, eval_name)


def ordered(names: Iterable[str], order: Sequence[str]) -> list[str]:
    """The distinct ``names``: those in ``order`` first (in order), then the rest."""
    names = set(names)
    return [n for n in order if n in names] + sorted(names - set(order))


def formulations_in(metrics: Iterable[Mapping[str, Any]]) -> list[str]:
    """Formulations present in metrics rows, in the paper's order."""
    return ordered((row["reward"] for row in metrics), FORMULATIONS)


# --------------------------------------------------------------------------- statistics


def seed_curves(
    metrics: Iterable[Mapping[str, Any]], key: str, reward: str
) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """One curve per seed of ``key`` against iteration, for one formulation.

    Rows repeated for the same (seed, iteration), as a resumed run can write, keep the
    last one. Only iterations that every seed has are kept, so the curves align.

    Returns:
        iterations: (I,) int, increasing.
        values: (S, I) float; NaN where a row lacks ``key``.
        seeds: the S seeds, sorted.
    """
    by_seed: dict[int, dict[int, float]] = {}
    for row in metrics:
        if row.get("reward") != reward:
            continue
        value = row.get(key)
        value = math.nan if value is None else float(value)
        by_seed.setdefault(int(row["seed"]), {})[int(row["iteration"])] = value
    if not by_seed:
        return np.zeros(0, int), np.zeros((0, 0)), []
    seeds = sorted(by_seed)
    common = set.intersection(*(set(by_seed[s]) for s in seeds))
    iterations = np.array(sorted(common), dtype=int)
    values = np.array(
        [[by_seed[s][int(it)] for it in iterations] for s in seeds], dtype=float
    ).reshape(len(seeds), len(iterations))
    return iterations, values, seeds


def spread(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, min and max over seeds (axis 0) of a (S, ...) array."""
    values = np.asarray(values, dtype=float)
    return values.mean(axis=0), values.min(axis=0), values.max(axis=0)


def smooth(values: Sequence[float], half_window: int) -> np.ndarray:
    """Centred moving average: point i is the mean over [i - h, i + h] within the data.

    Near the ends the window shrinks to the points that exist (no padding).
    """
    values = np.asarray(values, dtype=float)
    n = len(values)
    csum = np.concatenate([[0.0], np.cumsum(values)])
    idx = np.arange(n)
    lo = np.maximum(idx - half_window, 0)
    hi = np.minimum(idx + half_window + 1, n)
    return (csum[hi] - csum[lo]) / (hi - lo)


def convergence_iteration(
    iterations: Sequence[int],
    values: Sequence[float],
    tol: float = CONVERGENCE_TOL,
    half_window: int = CONVERGENCE_HALF_WINDOW,
) -> int | None:
    """The iteration from which a learning curve stays at its final value.

    The rule: smooth ``values`` with a centred moving average of half width
    ``half_window`` (:func:`smooth`); call ``final`` the smoothed value at the last
    iteration; the curve has converged at the first iteration ``i`` such that the
    smoothed curve stays within ``tol * final`` of ``final`` at ``i`` and at every
    iteration after it. Returns that iteration (a value of ``iterations``, not an
    index), or None when there is no data or ``final <= 0`` (nothing was learned, so
    "within 5% of the final value" has no meaning).

    Applied to the seed mean of ``gates_passed`` this is the table's "converged at".

    Args:
        iterations: (I,) increasing iteration numbers.
        values: (I,) the curve.
        tol: relative half width of the band around the final value.
        half_window: smoothing half width in iterations (0: no smoothing).
    """
    iterations = np.asarray(iterations)
    values = np.asarray(values, dtype=float)
    if values.size == 0 or not np.all(np.isfinite(values)):
        return None
    s = smooth(values, half_window)
    final = s[-1]
    if final <= 0:
        return None
    outside = np.abs(s - final) > tol * final
    if not outside.any():
        return int(iterations[0])
    last_out = int(np.nonzero(outside)[0][-1])
    return int(iterations[last_out + 1])


def gates_convergence(
    metrics: Iterable[Mapping[str, Any]], reward: str, **kwargs: Any
) -> int | None:
    """:func:`convergence_iteration` of the seed mean of ``gates_passed``."""
    iterations, values, _ = seed_curves(metrics, "gates_passed", reward)
    if values.size == 0:
        return None
    return convergence_iteration(iterations, values.mean(axis=0), **kwargs)


# --------------------------------------------------------------------------- figures


def _seeds(n: int) -> str:
    return f"{n} seed" if n == 1 else f"{n} seeds"


def save_figure(fig: Figure, path: str | Path, dpi: int = 150) -> Path:
    """Writes ``fig`` as PNG (creating folders), returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def training_curves(
    metrics_by_scenario: Mapping[str, Sequence[Mapping[str, Any]]],
) -> Figure:
    """Training curves as in the paper's figure: one row per scenario.

    Panels (columns): gate-pass reward (``reward/gate``), hover / final-goal reward
    (``reward/final``) and total reward (``reward/total``), each the mean per env step
    of that term, against iteration (the paper's epoch). Per formulation, the mean over
    seeds is a thick line (gid ``mean:<f>``) and the min-max range over seeds a shaded
    band (gid ``band:<f>``), in :data:`PALETTE` colours.

    The protocol calls this with one scenario at a time (one figure per scenario); a
    mapping with several scenarios gives one row each.

    Args:
        metrics_by_scenario: scenario -> rows of its ``metrics.jsonl``.
    """
    scenarios = ordered(metrics_by_scenario, SCENARIOS)
    ncols = len(CURVE_KEYS)
    fig = Figure(
        figsize=(4.3 * ncols, 3.3 * max(len(scenarios), 1)), layout="constrained"
    )
    axes = fig.subplots(max(len(scenarios), 1), ncols, squeeze=False)
    for r, scenario in enumerate(scenarios):
        metrics = metrics_by_scenario[scenario]
        formulations = formulations_in(metrics)
        for c, (key, title) in enumerate(CURVE_KEYS):
            ax = axes[r, c]
            ax.set_title(f"{scenario}: {title}")
            ax.set_xlabel("iteration (epoch)")
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.set_ylabel("mean per env step")
            ax.grid(alpha=0.3)
            for f in formulations:
                iterations, values, seeds = seed_curves(metrics, key, f)
                if values.size == 0:
                    continue
                mean, lo, hi = spread(values)
                color = color_of(f, formulations)
                ax.fill_between(
                    iterations, lo, hi, color=color, alpha=0.2, lw=0, gid=f"band:{f}"
                )
                ax.plot(
                    iterations,
                    mean,
                    color=color,
                    lw=2.2,
                    label=f"{f} ({_seeds(len(seeds))})",
                    gid=f"mean:{f}",
                )
            if not formulations:
                ax.text(0.5, 0.5, "no data", ha="center", transform=ax.transAxes)
        if formulations:
            axes[r, 0].legend(fontsize="small", title="mean, min-max band")
    return fig


def per_gate_success(eval_by_scenario: Mapping[str, Mapping[str, Any]]) -> Figure:
    """Per-gate success rate: one panel per scenario.

    x is the gate index 1..G; per formulation the mean over seeds of the probability of
    passing gate i is a marker (gid ``mean:<f>``) and the min-max range over seeds a
    vertical line (gid ``range:<f>``). Formulations are offset slightly on x so that
    their markers do not overlap.

    Args:
        eval_by_scenario: scenario -> parsed ``eval.json``.
    """
    scenarios = ordered(eval_by_scenario, SCENARIOS)
    n = max(len(scenarios), 1)
    fig = Figure(figsize=(4.6 * n, 3.4), layout="constrained")
    axes = fig.subplots(1, n, squeeze=False)[0]
    for ax, scenario in zip(axes, scenarios, strict=False):
        runs = eval_by_scenario[scenario].get("runs", [])
        formulations = ordered((run["reward"] for run in runs), FORMULATIONS)
        num_gates = 0
        for k, f in enumerate(formulations):
            rates = np.array(
                [run["per_gate_success"] for run in runs if run["reward"] == f],
                dtype=float,
            )
            mean, lo, hi = spread(rates)
            num_gates = max(num_gates, rates.shape[1])
            x = (
                np.arange(1, rates.shape[1] + 1)
                + (k - (len(formulations) - 1) / 2) * 0.18
            )
            color = color_of(f, formulations)
            ax.vlines(x, lo, hi, color=color, lw=2, gid=f"range:{f}")
            ax.plot(
                x,
                mean,
                ls="none",
                marker="o",
                color=color,
                label=f"{f} ({_seeds(len(rates))})",
                gid=f"mean:{f}",
            )
        ax.set_title(f"{scenario}: per-gate success")
        ax.set_xlabel("gate index")
        ax.set_ylabel("P(pass gate)")
        ax.set_xticks(range(1, num_gates + 1))
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        if formulations:
            ax.legend(fontsize="small", title="mean, min-max", loc="lower left")
    return fig


def iteration_budgets(
    metrics_by_scenario: Mapping[str, Sequence[Mapping[str, Any]]],
) -> dict[str, int]:
    """Scenario -> the last iteration in its metrics rows (the training budget)."""
    return {
        scenario: max(int(row["iteration"]) for row in rows)
        for scenario, rows in metrics_by_scenario.items()
        if rows
    }


def speed_and_spread(
    rows: Sequence[Mapping[str, Any]],
    budgets: Mapping[str, int] | None = None,
) -> Figure:
    """The paper's claim (fuzzy learns faster, varies less), one run per dot.

    One row of two panels per scenario. Left: the training iteration at which half
    the episodes first finish (``half_finish_iteration``), one dot per seed and
    formulation (gid ``half:<f>``); a run that never gets there is an open marker at
    its scenario's budget (gid ``never:<f>``), over a dashed line at the budget.
    Right: the evaluation's final-gate success of each seed (gid ``seeds:<f>``) and
    the mean over seeds as a bar (gid ``mean:<f>``).

    Args:
        rows: `experiments.run_outcomes.run_rows` (keys ``scenario``, ``reward``,
            ``half_finish_iteration``, ``final_gate_success``).
        budgets: scenario -> training iterations (the "never" line,
            :func:`iteration_budgets`); default the latest half-finish iteration of
            the scenario's rows, else 0.
    """
    scenarios = ordered({r["scenario"] for r in rows}, SCENARIOS)
    fig = Figure(figsize=(10.0, 2.9 * max(len(scenarios), 1)), layout="constrained")
    axes = fig.subplots(max(len(scenarios), 1), 2, squeeze=False)
    for i, scenario in enumerate(scenarios):
        mine = [r for r in rows if r["scenario"] == scenario]
        formulations = ordered((r["reward"] for r in mine), FORMULATIONS)
        reached = [r["half_finish_iteration"] for r in mine]
        budget = (budgets or {}).get(scenario) or max(
            (x for x in reached if x is not None), default=0
        )
        left, right = axes[i]
        for k, f in enumerate(formulations):
            color = color_of(f, formulations)
            runs = [r for r in mine if r["reward"] == f]
            y = k + np.linspace(-0.15, 0.15, len(runs)) if len(runs) > 1 else [k]
            half = [r["half_finish_iteration"] for r in runs]
            hit = list(zip(half, y, strict=True))
            got = [(x, yy) for x, yy in hit if x is not None]
            never = [yy for x, yy in hit if x is None]
            if got:
                xs, ys = zip(*got, strict=True)
                left.plot(xs, ys, "o", color=color, gid=f"half:{f}")
            if never:
                left.plot(
                    [budget] * len(never), never, "o", mfc="none", color=color,
                    gid=f"never:{f}",
                )  # fmt: skip
            success = [100.0 * r["final_gate_success"] for r in runs]
            right.barh(
                k, float(np.mean(success)), color=color, alpha=0.35, gid=f"mean:{f}"
            )
            right.plot(success, y, "o", color=color, gid=f"seeds:{f}")
        for ax in (left, right):
            # the names once, left: a sweep's variant labels are long enough to push
            # the right panel off the figure when both carry them
            names = formulations if ax is left else [""] * len(formulations)
            ax.set_yticks(range(len(formulations)), names)
            ax.grid(alpha=0.3, axis="x")
            ax.invert_yaxis()
        if budget:
            left.axvline(budget, ls="--", color="grey", lw=1)
            left.set_xlim(0, 1.05 * budget)
        left.set_title(f"{scenario}: half the training episodes finish")
        left.set_xlabel("iteration (open marker: never, at the budget)")
        right.set_title("final-gate success (bar: mean)")
        right.set_xlabel("% of evaluation episodes")
        right.set_xlim(0, 100)
    return fig


def _gate_endpoints(
    center: np.ndarray, yaw: float, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Ends of a gate's opening seen from above: perpendicular to its normal."""
    tangent = np.array([-math.sin(yaw), math.cos(yaw)])
    return center - radius * tangent, center + radius * tangent


def trajectory_plot(traj: Mapping[str, Any]) -> Figure:
    """Top view (x-y) of a policy flying a few tracks: one panel per track.

    The flown path (alive steps only) is dotted (gid ``path``), its start a dot. Each
    gate is a short segment across its opening: centre ``gate_pos[:2]``, normal
    ``(cos yaw, sin yaw)``, opening perpendicular to it, width ``2 * gate_radius``
    (gid ``gate:<i>:<status>``). Gates passed by the end of the flight are green, the
    active gate (the next unpassed one) yellow, the others red (:data:`GATE_COLORS`).

    A track's flight is its steps up to the first one with ``alive`` False (as
    ``fars_jax.ppo.evaluate.trajectories`` writes them, ``alive`` is True up to and
    including the step that ends the episode); the number of gates passed is the
    largest ``gates_passed`` over those steps. Steps after them are ignored.

    Args:
        traj: dict with ``pos`` (N, T, 3), ``alive`` (N, T) bool, ``gates_passed``
            (N, T) int, ``gate_pos`` (N, G, 3), ``gate_yaw`` (N, G), ``gate_radius``
            float, ``num_gates`` int.
    """
    pos = np.asarray(traj["pos"], dtype=float)
    alive = np.asarray(traj["alive"], dtype=bool)
    passed = np.asarray(traj["gates_passed"])
    gate_pos = np.asarray(traj["gate_pos"], dtype=float)
    gate_yaw = np.asarray(traj["gate_yaw"], dtype=float)
    radius = float(traj["gate_radius"])
    num_gates = int(traj["num_gates"])
    num_tracks, horizon = alive.shape

    ncols = min(num_tracks, 4)
    nrows = math.ceil(num_tracks / ncols)
    fig = Figure(figsize=(4.0 * ncols, 4.0 * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for n in range(num_tracks):
        ax = axes[n]
        dead = np.nonzero(~alive[n])[0]
        end = int(dead[0]) if dead.size else horizon
        k = int(passed[n, :end].max(initial=0))
        k = min(max(k, 0), num_gates)
        path = pos[n, :end, :2]
        ax.plot(path[:, 0], path[:, 1], ls=":", color="black", lw=1.3, gid="path")
        if end:
            ax.plot(*path[0], marker="o", ms=4, color="black", gid="start")
        for i in range(num_gates):
            status = "passed" if i < k else "active" if i == k else "pending"
            a, b = _gate_endpoints(gate_pos[n, i, :2], gate_yaw[n, i], radius)
            ax.plot(
                [a[0], b[0]],
                [a[1], b[1]],
                color=GATE_COLORS[status],
                lw=4,
                solid_capstyle="butt",
                gid=f"gate:{i}:{status}",
            )
            ax.annotate(
                str(i + 1),
                gate_pos[n, i, :2],
                xytext=(4, 4),
                textcoords="offset points",
                fontsize=7,
            )
        ax.set_title(f"track {n + 1}: {k}/{num_gates} gates")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    for ax in axes[num_tracks:]:
        ax.set_visible(False)
    handles = [
        Line2D([], [], ls=":", color="black", label="flown path"),
        *(
            Line2D([], [], color=c, lw=4, label=f"{s} gate")
            for s, c in GATE_COLORS.items()
        ),
    ]
    axes[0].legend(handles=handles, fontsize="x-small", loc="best")
    return fig


# --------------------------------------------------------------------------- table


def _stats(values: Sequence[float]) -> dict[str, float] | None:
    if len(values) == 0:
        return None
    v = np.asarray(values, dtype=float)
    return {
        "mean": float(v.mean()),
        "min": float(v.min()),
        "max": float(v.max()),
        "std": float(v.std()),
    }


def results_rows(
    eval_by_scenario: Mapping[str, Mapping[str, Any]],
    metrics_by_scenario: Mapping[str, Sequence[Mapping[str, Any]]],
    policy_evals: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
) -> list[dict[str, Any]]:
    """The table's data: one dict per (scenario, formulation) present in either input.

    Final-gate success and mean gates passed come from ``eval.json``'s per-run entries
    (mean, min, max and population std over seeds), as does ``mean_lap_time`` (the
    same statistics over the runs that finished a lap; None where none did);
    ``convergence_iteration`` is :func:`gates_convergence` on ``metrics.jsonl``;
    ``paper`` is the paper's claim (:mod:`experiments.paper_numbers`).
    ``meets_paper_success`` compares the seed mean with the paper's lower bound
    (None where the paper states none or we have no evaluation); ``lowest_std`` marks
    the formulation with the lowest std of final-gate success in its scenario.
    ``policy_evals`` maps another evaluation policy (``fars-eval --policy``) to its
    ``eval_<policy>.json`` by scenario; each row's ``final_gate_success_by_policy``
    holds the same statistics of those evaluations (None where it has none).
    """
    policy_evals = policy_evals or {}
    rows = []
    for scenario in ordered([*eval_by_scenario, *metrics_by_scenario], SCENARIOS):
        ev = eval_by_scenario.get(scenario, {})
        metrics = metrics_by_scenario.get(scenario, [])
        runs = ev.get("runs", [])
        names = ordered(
            [*(r["reward"] for r in runs), *formulations_in(metrics)], FORMULATIONS
        )
        scenario_rows = []
        for f in names:
            mine = [r for r in runs if r["reward"] == f]
            success = _stats([r["final_gate_success"] for r in mine])
            gates = _stats([r["mean_gates_passed"] for r in mine])
            laps = _stats(
                [r["mean_lap_time"] for r in mine if r.get("mean_lap_time") is not None]
            )
            iterations, gp, seeds = seed_curves(metrics, "gates_passed", f)
            paper = claim(scenario, f)
            meets = None
            if success is not None and paper.final_gate_success_above is not None:
                meets = success["mean"] > paper.final_gate_success_above
            scenario_rows.append(
                {
                    "scenario": scenario,
                    "formulation": f,
                    "seeds": sorted({int(r["seed"]) for r in mine} | set(seeds)),
                    "num_gates": (len(mine[0]["per_gate_success"]) if mine else None),
                    "episodes": ev.get("episodes"),
                    "final_gate_success": success,
                    "mean_gates_passed": gates,
                    "mean_lap_time": laps,
                    "final_gate_success_by_policy": {
                        policy: _stats(
                            [
                                r["final_gate_success"]
                                for r in by.get(scenario, {}).get("runs", [])
                                if r["reward"] == f
                            ]
                        )
                        for policy, by in policy_evals.items()
                    },
                    "convergence_iteration": (
                        convergence_iteration(iterations, gp.mean(axis=0))
                        if gp.size
                        else None
                    ),
                    "last_iteration": int(iterations[-1]) if gp.size else None,
                    "paper": {
                        "final_gate_success_above": paper.final_gate_success_above,
                        "convergence_epochs": paper.convergence_epochs,
                        "lowest_variance": paper.lowest_variance,
                        "note": paper.note,
                    },
                    "meets_paper_success": meets,
                    "lowest_std": False,
                }
            )
        stds = [
            (row["final_gate_success"]["std"], i)
            for i, row in enumerate(scenario_rows)
            if row["final_gate_success"] is not None
        ]
        if len(stds) > 1:
            scenario_rows[min(stds)[1]]["lowest_std"] = True
        rows.extend(scenario_rows)
    return rows


def _pct(x: float) -> str:
    return f"{100 * x:.1f}"


def _pct_range(stats: Mapping[str, float]) -> str:
    """``mean [min, max]`` of `_stats` in percent."""
    return f"{_pct(stats['mean'])} [{_pct(stats['min'])}, {_pct(stats['max'])}]"


def results_table(
    eval_by_scenario: Mapping[str, Mapping[str, Any]],
    metrics_by_scenario: Mapping[str, Sequence[Mapping[str, Any]]],
    policy_evals: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
) -> str:
    """The results table in Markdown, ours beside the paper's (:func:`results_rows`).

    Columns: scenario, formulation, number of seeds, final-gate success in % (mean
    [min, max] over seeds), its std over seeds (``*`` marks the lowest in the scenario),
    mean gates passed (of G), the lap time in seconds (mean [min, max] over the seeds
    whose deterministic policy finished a lap; "-" where none did), the iteration at
    which gates passed converges (the rule of :func:`convergence_iteration` on the
    seed mean of ``gates_passed``; "not converged" when nothing was learned), then
    the paper's final-gate claim, whether our mean meets it, and the paper's
    convergence epoch. "n/s": not stated by the paper; "n/a": no artifact to
    compute it from. After the final-gate success, one column per policy of
    ``policy_evals`` (:func:`results_rows`): the final-gate success of the same runs
    flown with that ``fars-eval --policy`` (mean [min, max]).
    """
    policies = list(policy_evals or {})
    header = [
        "Scenario",
        "Formulation",
        "Seeds",
        "Final-gate success % mean [min, max]",
        *(f"Final gate, {policy} actions %" for policy in policies),
        "Std (pp)",
        "Gates passed",
        "Lap time (s)",
        "Converged at iter",
        "Paper: final gate",
        "Meets",
        "Paper: converged at epoch",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in results_rows(eval_by_scenario, metrics_by_scenario, policy_evals):
        s = row["final_gate_success"]
        g = row["mean_gates_passed"]
        paper = claim(row["scenario"], row["formulation"])
        if s is None:
            success, std = "n/a", "n/a"
        else:
            success = _pct_range(s)
            std = _pct(s["std"]) + (" *" if row["lowest_std"] else "")
        by_policy = [
            "n/a" if (x := row["final_gate_success_by_policy"][policy]) is None
            else _pct_range(x)
            for policy in policies
        ]  # fmt: skip
        gates = "n/a" if g is None else f"{g['mean']:.2f} / {row['num_gates']}"
        lap = row["mean_lap_time"]
        if s is None:
            lap_time = "n/a"
        elif lap is None:
            lap_time = "-"
        else:
            lap_time = f"{lap['mean']:.2f} [{lap['min']:.2f}, {lap['max']:.2f}]"
        if row["last_iteration"] is None:
            conv = "n/a"
        elif row["convergence_iteration"] is None:
            conv = "not converged"
        else:
            conv = f"{row['convergence_iteration']} (of {row['last_iteration']})"
        meets = {None: "-", True: "yes", False: "no"}[row["meets_paper_success"]]
        paper_conv = paper.convergence_text
        if paper.lowest_variance:
            paper_success = paper.success_text + ", lowest variance"
        else:
            paper_success = paper.success_text
        cells = [
            row["scenario"],
            row["formulation"],
            str(len(row["seeds"])),
            success,
            *by_policy,
            std,
            gates,
            lap_time,
            conv,
            paper_success,
            meets,
            paper_conv,
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Converged at: first iteration from which the seed mean of `gates_passed`, "
        f"smoothed by a centred moving average of half width "
        f"{CONVERGENCE_HALF_WINDOW}, stays within {100 * CONVERGENCE_TOL:.0f}% of its "
        f"final smoothed value. Lap time: each run's mean over the evaluation's "
        f"finished laps, then mean [min, max] over the seeds that finished one. "
        f"Spread is min-max over seeds; std is over seeds in "
        f"percentage points (* lowest in the scenario). n/s: not stated by the paper; "
        f"n/a: no artifact.",
    ]
    return "\n".join(lines) + "\n"
