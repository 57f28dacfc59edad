"""Figures and table for run folders trained separately.

    python -m experiments.compare RUN_DIR [RUN_DIR ...] --out DIR

The protocol (``python -m experiments.paper``) trains each scenario's runs as one
vmapped program into one folder. Runs made one at a time (``fars-train`` per
formulation or seed, on different days or machines) land in folders of their own; this
command pools them: per scenario (read from each folder's ``config.json``) it draws the
training curves and, where the folders hold an ``eval.json``, the per-gate success and
the paper's claim per run (``DIR/speed_and_spread.png``), and writes the results table
beside the paper's numbers (``DIR/table.md``, ``DIR/table.json``) and each evaluated
run's outcome (``DIR/runs.md``, ``DIR/runs.json``), with the same functions and colours
as the protocol's figures.

Folders may hold several runs each (a vmapped sweep; a ``--sweep scenario=...``
folder's runs are pooled under their own scenarios). The same (scenario, formulation,
seed) in two folders is an error: the pooled statistics would count it twice. Eval
files with different episode counts are pooled, and the table says "mixed".

Exit codes: 0 done; 2 bad input (a folder without ``metrics.jsonl`` or
``config.json``, an unknown scenario, a repeated run), with a message naming it.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from experiments import figures as fg
from experiments import run_outcomes
from experiments.paper import TRACK_FIELD, write_run_outcomes, write_table
from experiments.paper_numbers import SCENARIOS


class CompareError(ValueError):
    """Run folders that cannot be pooled; the message names the folder and why."""


def pool(
    run_dirs: Sequence[str | Path],
) -> tuple[dict[str, list[dict[str, Any]]], dict[str, dict[str, Any]]]:
    """Reads and pools run folders by scenario.

    Returns:
        metrics_by: scenario -> the ``metrics.jsonl`` rows of all its runs.
        eval_by: scenario -> an ``eval.json``-shaped dict whose ``runs`` are those of
            every folder that has one (``episodes``: the common count, or "mixed").

    Raises:
        CompareError: a folder lacks ``config.json`` or ``metrics.jsonl``, or a
            (scenario, formulation, seed) appears in two folders.
    """
    metrics_by: dict[str, list[dict[str, Any]]] = {}
    eval_by: dict[str, dict[str, Any]] = {}
    owner: dict[tuple[str, str, int], Path] = {}
    for run_dir in map(Path, run_dirs):
        for scenario, (rows, ev) in _folder_parts(run_dir).items():
            for key in sorted({(str(r["reward"]), int(r["seed"])) for r in rows}):
                run = (scenario, *key)
                if run in owner:
                    raise CompareError(
                        f"{scenario}/{key[0]}/seed {key[1]} is in both {owner[run]} "
                        f"and {run_dir}; pass one of them"
                    )
                owner[run] = run_dir
            metrics_by.setdefault(scenario, []).extend(rows)
            if ev is not None:
                pooled = eval_by.setdefault(
                    scenario,
                    {"scenario": scenario, "episodes": ev["episodes"], "runs": []},
                )
                if pooled["episodes"] != ev["episodes"]:
                    pooled["episodes"] = "mixed"
                pooled["runs"].extend(ev["runs"])
    return metrics_by, eval_by


def _folder_parts(
    run_dir: Path,
) -> dict[str, tuple[list[dict[str, Any]], dict[str, Any] | None]]:
    """scenario -> (metrics rows, eval.json or None) of one folder: one scenario, or
    each scenario of a ``--sweep scenario=...`` folder (`figures.read_study`)."""
    for name in ("config.json", "metrics.jsonl"):
        if not (run_dir / name).is_file():
            raise CompareError(f"{run_dir}: no {name} (not a fars-train folder?)")
    config = json.loads((run_dir / "config.json").read_text())
    if TRACK_FIELD in config.get("sweep", {}):
        metrics_by, eval_by = fg.read_study(run_dir)
        return {sc: (rows, eval_by.get(sc)) for sc, rows in metrics_by.items()}
    scenario = config.get("scenario")
    if scenario not in SCENARIOS:
        raise CompareError(
            f"{run_dir}/config.json: scenario {scenario!r}; valid choices: "
            f"{list(SCENARIOS)}"
        )
    ev = None
    if (run_dir / "eval.json").is_file():
        ev = fg.read_eval(run_dir / "eval.json")
    return {scenario: (fg.read_metrics(run_dir / "metrics.jsonl"), ev)}


def write_outputs(
    metrics_by: dict[str, list[dict[str, Any]]],
    eval_by: dict[str, dict[str, Any]],
    out: Path,
    dpi: int = 150,
) -> list[Path]:
    """Draws ``training_curves_<scenario>.png`` and, where evaluated,
    ``per_gate_<scenario>.png`` and ``speed_and_spread.png``; writes ``table.md`` /
    ``table.json`` and, where evaluated, what each run did (``runs.md`` /
    ``runs.json``, :mod:`experiments.run_outcomes`) into ``out``; returns the paths
    written."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for scenario in fg.ordered([*metrics_by, *eval_by], SCENARIOS):
        if scenario in metrics_by:
            fig = fg.training_curves({scenario: metrics_by[scenario]})
            written.append(
                fg.save_figure(fig, out / f"training_curves_{scenario}.png", dpi)
            )
        if scenario in eval_by:
            fig = fg.per_gate_success({scenario: eval_by[scenario]})
            written.append(fg.save_figure(fig, out / f"per_gate_{scenario}.png", dpi))
    write_table(out, eval_by, metrics_by)
    written += [out / "table.md", out / "table.json"]
    if eval_by:
        rows = run_outcomes.run_rows(eval_by, metrics_by)
        fig = fg.speed_and_spread(rows, fg.iteration_budgets(metrics_by))
        written.append(fg.save_figure(fig, out / "speed_and_spread.png", dpi))
        write_run_outcomes(out, rows)
        written += [out / "runs.md", out / "runs.json"]
    return written


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m experiments.compare",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("runs", nargs="+", metavar="RUN_DIR", help="fars-train folders")
    p.add_argument("--out", required=True, help="folder for the figures and table")
    a = p.parse_args(argv)
    try:
        metrics_by, eval_by = pool(a.runs)
    except (CompareError, json.JSONDecodeError) as err:
        print(f"experiments.compare: {err}", file=sys.stderr)
        return 2
    for path in write_outputs(metrics_by, eval_by, Path(a.out)):
        print(f"wrote {path}", file=sys.stderr)
    print((Path(a.out) / "table.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
